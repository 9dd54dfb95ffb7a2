"""Demonstrations sampled from an expert, to an .npz file (rail_jax.demonstrations' layout).

    python -m rail_jax.demos env=reacher expert=RUN_DIR n=18 out=FILE [seed=0] [mode=stochastic] \
        [overwrite=true]
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from rail_jax import compile_cache, demonstrations, envs, policies
from rail_jax.options import ConfigError, at_least, help_text, option, parse, wants_help
from rail_jax.rundir import Signals, exit_code


@dataclasses.dataclass(frozen=True)
class Args:
    expert: str | None = option(None, "the expert's run directory", required=True)
    out: str | None = option(None, "the .npz file to write (shipped demonstrations are not "
                             "overwritten unless named, with overwrite=true)", required=True)
    n: int | None = option(None, "trajectories to sample; none: the task's Table 1 count",
                           check=at_least(1))
    env: str | None = option(None, "the expert's task, checked against its run",
                             choices=tuple(envs.TASKS))
    seed: int = option(0, "seed of the sampling keys", check=at_least(0))
    mode: str = option("stochastic", "stochastic: sample actions; mean: the mean action",
                       choices=("stochastic", "mean"))
    overwrite: bool = option(False, "replace an existing out= file")


def main(argv: list[str]) -> int:
    if wants_help(argv):
        print(help_text("python -m rail_jax.demos", Args))
        return 0
    compile_cache.enable()
    try:
        with Signals(graceful=False):
            a = parse(Args, argv)
            out = Path(a.out)
            if out.exists() and not a.overwrite:
                raise ConfigError(f"out: {out} exists; overwrite=true replaces it")
            agent = policies.load(a.expert)
            if a.env not in (None, agent.env_name):
                raise ConfigError(f"env: the expert was trained on {agent.env_name}, not {a.env}")
            n = a.n or envs.task(agent.env_name).expert_trajectories
            returns = demonstrations.write(agent, n, a.seed, a.mode, out, str(a.expert))
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        print(f"interrupted: {a.out} not written", file=sys.stderr)
        return exit_code(e)
    print(f"wrote {n} trajectories to {out}: return {returns.mean():.2f} ± {returns.std():.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
