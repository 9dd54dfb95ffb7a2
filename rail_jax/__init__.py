"""rail_jax: Risk-Averse Imitation Learning (Santara et al.) on Brax/MJX, end to end in JAX."""

import os
import warnings
from importlib import metadata

__version__ = "0.1.0"

_SCHEDULER_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler"


def xla_flags(flags: str, jaxlib_version: str) -> str:
    """XLA_FLAGS with XLA:CPU's concurrency-optimized scheduler off under jaxlib < 0.11.

    jaxlib 0.10's CPU LAPACK kernels (the batched Cholesky that MJX's solver calls) split a batch
    over XLA's intra-op thread pool and block their worker until every piece is done. When two
    of them run side by side, on a 2-core machine they hold both workers and wait on each other
    for ever: MJX HalfCheetah at 2,048 envs hung within a minute, every time. That scheduler is
    what puts them side by side; with it off, the same rollouts finish. jaxlib 0.11 runs those
    kernels inline. A flag the user set stays as set.
    """
    major, minor = (int(p) for p in jaxlib_version.split(".")[:2])
    if (major, minor) >= (0, 11) or _SCHEDULER_FLAG in flags:
        return flags
    return f"{flags} {_SCHEDULER_FLAG}=false".strip()


# before jax starts its backends, which read XLA_FLAGS once
os.environ["XLA_FLAGS"] = xla_flags(os.environ.get("XLA_FLAGS", ""), metadata.version("jaxlib"))


def _import_mjx_quietly() -> None:
    """MJX prints "Failed to import warp" twice on stdout wherever its optional Warp backend
    (NVIDIA's, which no task here uses) is not installed; imported once here with stdout
    muted, the message no longer starts every command's output."""
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):
        try:
            import mujoco.mjx.warp  # noqa: F401
        except ImportError:  # a build of mujoco without MJX: the env modules will say so
            pass


_import_mjx_quietly()
# brax warns on every env it builds that its own pipelines are unmaintained; every env here
# runs on MJX, which the warning points to
warnings.filterwarnings("ignore", message="Brax System, piplines and environments",
                        category=UserWarning)
