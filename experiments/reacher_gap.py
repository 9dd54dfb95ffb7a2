"""Where a Reacher imitator's return falls short of the expert's: brax's Reacher reward is
reward_dist (−‖fingertip − target‖ a step) plus reward_ctrl (−‖action‖² a step), so each
agent's episodes are split into the two sums, with the fingertip's distance at the last step.

    python experiments/reacher_gap.py [runs=experiments/results/imitation/reacher/gail,...]
        [episodes=1000] [out=FILE]

Each run is rolled out stochastically and with its mean action, beside the shipped expert, on
the same keys; the report (stdout, and `out` as JSON) has the mean of each sum per agent.
"""

import dataclasses
import json
import sys
from pathlib import Path

import jax
import numpy as np

from rail_jax import policies, provenance
from rail_jax.demonstrations import SHIPPED
from rail_jax.options import ConfigError, at_least, help_text, option, parse, wants_help


@dataclasses.dataclass(frozen=True)
class Args:
    runs: str = option("experiments/results/imitation/reacher/gail,"
                       "experiments/results/imitation/reacher/rail",
                       "Reacher run directories, comma-separated")
    episodes: int = option(1000, "episodes of each agent and mode", check=at_least(1))
    out: str | None = option(None, "also write the report here (.json)")


def split(agent, episodes: int, deterministic: bool) -> dict:
    """Mean return, its distance and control sums, and the last step's fingertip distance."""
    obs, act, rew, lengths = policies.sample(agent, episodes, jax.random.PRNGKey(0), deterministic)
    ctrl = -(act ** 2).sum(axis=(1, 2))  # the padding's actions are zeroed by `sample`
    ret = rew.sum(1)
    last = obs[np.arange(len(obs)), lengths - 1]
    return {"return": float(ret.mean()), "reward_dist": float((ret - ctrl).mean()),
            "reward_ctrl": float(ctrl.mean()),
            "last_fingertip_distance": float(np.linalg.norm(last[:, -3:], axis=-1).mean())}


def main(argv: list[str]) -> int:
    if wants_help(argv):
        print(help_text("python experiments/reacher_gap.py", Args))
        return 0
    a = parse(Args, argv)
    agents = {"expert": policies.load(SHIPPED / "reacher")}
    for run in a.runs.split(","):
        agents[run] = policies.load(run, key="runs")
        if agents[run].env_name != "reacher":
            raise ConfigError(f"runs: {run} was trained on {agents[run].env_name}, not reacher")
    report = {**provenance.record("python experiments/reacher_gap.py " + " ".join(argv)),
              "episodes": a.episodes, "agents": {}}
    for name, agent in agents.items():
        for mode in ("stochastic", "mean"):
            r = split(agent, a.episodes, mode == "mean")
            report["agents"][f"{name} ({mode})"] = r
            print(f"{name} ({mode}): " + ", ".join(f"{k} {v:.3f}" for k, v in r.items()), flush=True)
    if a.out:
        Path(a.out).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1:]))
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
