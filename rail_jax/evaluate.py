"""Tail-risk evaluation of trained policies (paper §5) with bootstrap confidence intervals.

    python -m rail_jax.evaluate run=DIR [episodes=50] [mode=stochastic|mean] [expert=DIR]
        [gail=DIR] [seed=0] [out=FILE]

Rolls out `episodes` episodes of the run's policy (and of the expert, by default the shipped
expert of the env, and of a GAIL run if given), scores them on the true return, and reports
mean and std of the return, VaR_0.9 and CVaR_0.9 of the trajectory cost (−return), relative
VaR/CVaR against the expert (eqs. 12–13) and, with gail=DIR, GR-VaR and GR-CVaR of the run over
it (eqs. 14–15). Every figure has a 95% bootstrap interval (resampling each agent's episodes).
All agents roll out on the same random numbers; the run and GAIL are resampled as pairs.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import jax

from rail_jax import compile_cache, policies
from rail_jax.demonstrations import SHIPPED
from rail_jax.options import ConfigError, at_least, help_text, option, parse, wants_help
from rail_jax.report import report, table
from rail_jax.rundir import Signals, exit_code, write_atomic


@dataclasses.dataclass(frozen=True)
class Args:
    run: str | None = option(None, "the run directory to evaluate", required=True)
    episodes: int = option(50, "episodes of each agent", check=at_least(2))
    mode: str = option("stochastic", "stochastic: sample actions; mean: the mean action",
                       choices=("stochastic", "mean"))
    expert: str | None = option(None, "the expert's run directory; none: the task's shipped one")
    gail: str | None = option(None, "a GAIL run to compare with (GR-VaR, GR-CVaR)")
    seed: int = option(0, "seed of the rollouts' keys (shared by all agents)", check=at_least(0))
    out: str | None = option(None, "the report (.json); none: RUN/evaluation-MODE-EPISODES.json")


def main(argv: list[str]) -> int:
    if wants_help(argv):
        print(help_text("python -m rail_jax.evaluate", Args))
        return 0
    compile_cache.enable()
    try:
        with Signals(graceful=False):
            a = parse(Args, argv)
            run = policies.load(a.run, key="run")
            dirs = {"run": a.run, "expert": a.expert or str(SHIPPED / run.env_name), "gail": a.gail}
            loaded = {"run": run}
            for name in ("expert", "gail"):
                if dirs[name] is not None:
                    loaded[name] = policies.load(dirs[name], key=name)
                    if loaded[name].env_name != run.env_name:
                        raise ConfigError(f"{name}: trained on {loaded[name].env_name}, "
                                          f"not {run.env_name}")
            print(f"rolling out {a.episodes} episodes of each of {', '.join(loaded)}", flush=True)
            returns = {name: policies.returns(agent, a.episodes, jax.random.PRNGKey(a.seed),
                                              a.mode == "mean")
                       for name, agent in loaded.items()}
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        print("interrupted: nothing written", file=sys.stderr)
        return exit_code(e)
    alpha = run.config.alpha if run.config else 0.9
    rep = report(returns, alpha=alpha, seed=a.seed, paired=("gail", "run"))
    rep["config"] = {"env": run.env_name, "episodes": a.episodes, "mode": a.mode, "alpha": alpha,
                     "seed": a.seed, "dirs": {k: v for k, v in dirs.items() if v is not None}}
    out = Path(a.out or Path(a.run) / f"evaluation-{a.mode}-{a.episodes}.json")
    write_atomic(out, json.dumps(rep, indent=2))
    print(table(rep))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
