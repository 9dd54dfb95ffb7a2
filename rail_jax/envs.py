"""The paper's five tasks as Brax environments on the MJX backend."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import sys

import jax
import mujoco
from brax import envs as brax_envs


@dataclasses.dataclass(frozen=True)
class Task:
    """A task of the paper's Table 1, with Gym v1's episode length."""

    brax_name: str
    episode_length: int
    iterations: int
    expert_trajectories: int
    lambda_cvar: float
    # MJX solver (iterations, line-search iterations); None keeps what brax's env sets.
    solver: tuple[int, int] | None = None
    falls: bool = True  # episodes end early when the body falls (Reacher and HalfCheetah never do)
    # the segments sampler's batch: num_envs envs, enough steps each for batch_pairs pairs.
    # Fewer envs make longer segments: fewer steps bootstrap from the critic at the cut, and the
    # GPU, latency-bound, takes longer an iteration (docs/choices.md, "Batch and sampler").
    num_envs: int = 256
    batch_pairs: int = 50_000  # openai/imitation's min_total_sa
    # the discriminator's Adam step size: openai/imitation's 0.01 unless a slower
    # discriminator measurably imitates better (docs/imitation.md)
    disc_lr: float = 0.01


# Table 1 of the paper: training iterations, expert trajectories, lambda_CVaR.
# Solvers (iterations, line-search iterations): the cheapest setting whose one-step velocity
# error against a near-converged solve is at most 0.5 % (experiments/results/solver-cpu.json and
# hopper-solver-sim.json; docs/gpu.md): Hopper 1/4, Walker2d and HalfCheetah 4/8 (1/4 errs too
# much there); Humanoid keeps brax's 1/4.
TASKS: dict[str, Task] = {
    # Reacher: 1,000 envs of one whole 50-step episode each
    "reacher": Task("reacher", 50, 200, 18, 0.25, falls=False, num_envs=1000),
    # HalfCheetah: its episodes never end early, so 49-step segments leave most of each return
    # to the critic at the cut (it does not imitate at 1,024 × 49); at 0.01 its discriminator's
    # accuracy reaches 0.99 and the return stalls (35 % of the expert's at iteration 437,
    # against 75 % and still climbing at 1e-4, one seed)
    "halfcheetah": Task("halfcheetah", 1000, 500, 25, 0.5, solver=(4, 8), falls=False,
                        disc_lr=1e-4),
    "hopper": Task("hopper", 1000, 500, 25, 0.5, solver=(1, 4)),
    # Walker2d: at 0.01 its discriminator's batch accuracy passes 0.95 and the walkers fall
    # early (54 % of the expert's return over 5 seeds at iteration 450, against 83 % at 1e-4);
    # its iteration is the physics' latency, so 1,024 envs cost about what 256 do
    "walker2d": Task("walker2d", 1000, 500, 25, 0.25, solver=(4, 8), num_envs=1024, disc_lr=1e-4),
    # Humanoid: 1,024 envs × 49 steps, so that Table 1's 1,500 iterations fit 15 minutes; at
    # 0.01 its discriminator separates the policy's pairs from the expert's within 20
    # iterations and the policy stalls near a return of 300
    "humanoid": Task("humanoid", 1000, 1500, 240, 0.75, num_envs=1024, disc_lr=1e-4),
}


def task(name: str) -> Task:
    if name not in TASKS:
        raise ValueError(f"unknown env {name!r}; valid: {', '.join(TASKS)}")
    return TASKS[name]


@functools.cache
def make(name: str):
    """The Brax environment of a task, on the MJX backend, without wrappers.

    Episodes are cut at the task's length by the rollout itself, so no
    EpisodeWrapper or AutoResetWrapper is applied. The expert and the imitator of a task
    share its solver settings. Brax's envs are pure functions of their arguments, so one object
    a task serves every caller, and what is derived from it (observation_size) is kept.
    """
    t = task(name)
    with _models_on_this_process(), _without_brax_model_warnings():
        env = brax_envs.get_environment(t.brax_name, backend="mjx")
    if t.solver is not None:
        # brax's own envs set their solver the same way, on `sys` (see brax/envs/humanoid.py).
        env.sys = env.sys.tree_replace({"opt.iterations": t.solver[0],
                                        "opt.ls_iterations": t.solver[1]})
    return env


# MuJoCo warns, on stderr, of what brax's own model files do: half_cheetah.xml sets the
# deprecated `settotalmass`, which nobody running a task can change.
_BRAX_MODEL_WARNINGS = ("compiler attribute 'settotalmass' is deprecated",)


@contextlib.contextmanager
def _without_brax_model_warnings():
    """MuJoCo's warnings while brax builds a model, but those of _BRAX_MODEL_WARNINGS."""
    previous = mujoco.get_mju_user_warning()

    def warn(message: str) -> None:
        if not message.startswith(_BRAX_MODEL_WARNINGS):
            print(f"WARNING: {message}", file=sys.stderr)

    mujoco.set_mju_user_warning(warn)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)


@contextlib.contextmanager
def _models_on_this_process():
    """brax builds an env's model with mjx.put_model(mj), which places it on jax.devices()[0]:
    over several processes (rail_jax.distributed), another process's device, which this one
    cannot read. Within this, put_model places it on this process's first device."""
    if jax.process_count() == 1:
        yield
        return
    from mujoco import mjx

    put = mjx.put_model
    mjx.put_model = functools.partial(put, device=jax.local_devices()[0])
    try:
        yield
    finally:
        mjx.put_model = put


@functools.cache
def reset_shapes(env):
    """The shapes and types of one env's reset state. A trace of the MJX reset takes seconds,
    so it is kept per env."""
    return jax.eval_shape(env.reset, jax.random.PRNGKey(0))


def observation_size(env) -> int:
    """env.observation_size, from the shapes alone. brax's property resets the env eagerly on
    every read, and on the CPU each such reset keeps its memory mappings for good, so the many
    reads of an evaluation of many checkpoints exhaust the process's mapping limit."""
    return reset_shapes(env).obs.shape[-1]
