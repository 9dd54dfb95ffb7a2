"""experiments/results/experts.json: each shipped expert's true return over 50 stochastic and 50
mean-action rollouts (mean, std, and VaR_0.9 / CVaR_0.9 of the trajectory cost −return), how
long it trained (env steps, wall seconds, card, commit, command) and the reference it must reach.

    python rail_jax/experts_report.py [envs=reacher,hopper,...] [episodes=50] [many=2048]
        [seed=0] [out=experiments/results/experts.json]

Whether an expert meets its reference is judged on `many` rollouts of each mode: from 50, the
standard error of Reacher's mean return (about 0.2) is four times the gap being judged.

An env's entry is replaced, the others kept, so experts trained in different sessions gather in
one file.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import jax
import numpy as np

from rail_jax import envs, metrics, policies, provenance
from rail_jax.demonstrations import SHIPPED
from rail_jax.options import at_least, help_text, option, parse, wants_help

# What brax's PPO reaches on the same env (MJX, our solver, episode length, action_repeat=1)
# with its published settings (rail_jax.ppo.PUBLISHED): the quality bar of an expert.
REFERENCE = {
    "reacher": {"return": -3.89, "env_steps": 53_657_600, "of_env_steps": 50_000_000,
                "best_return": -3.72, "final_return": -10.05,
                "source": "rail_jax.expert (brax PPO, published settings), the full run on an "
                          "H200 (experiments/results/reacher-ppo-gpu.json): the mean of its 27 "
                          "evals from 18.4M to 39.7M steps, where it held, before it collapsed at "
                          "40.6M to end at -10.05; the stricter of the run's figures that a "
                          "maximum over noisy evals does not bias upwards"},
    "halfcheetah": {"return": 3873.5, "env_steps": 50_462_720, "of_env_steps": 50_000_000,
                    "best_return": 3977.4, "plateau_return": 3864.6,
                    "source": "rail_jax.expert (brax PPO, published settings), one run resumed over "
                              "five commands (two on an H200, three on an H100): its final "
                              "evaluation at 50.5M steps, the stricter of it and the mean of its "
                              "7 evaluations from 44.6M on (3,865)"},
    "hopper": {"return": 3309.4, "env_steps": 102_727_680, "of_env_steps": 100_000_000,
               "best_return": 3336.5, "plateau_return": 3205.6,
               "source": "rail_jax.expert (brax PPO, published settings), the full run in one "
                         "command on an H100 (experiments/results/hopper-ppo-gpu.json): its final "
                         "evaluation at 102.7M steps, the stricter of it and the mean of its last "
                         "7 evaluations, from 70.3M on (3,206)"},
    "walker2d": {"return": 3472.0, "env_steps": 100_352_000, "of_env_steps": 100_000_000,
                 "best_return": 3646.8, "plateau_return": 3541.8,
                 "source": "rail_jax.expert (brax PPO, published settings), one run resumed over "
                           "three commands on an H100 (rail_jax/experts/walker2d/): its final "
                           "evaluation at 100.4M steps, the stricter of it and the mean of its last "
                           "3 evaluations, from 89.3M on (3,542; the return was still rising "
                           "until then)"},
    "humanoid": {"return": 8464.4, "env_steps": 55_050_240, "of_env_steps": 50_000_000,
                 "best_return": 8470.5, "plateau_return": 8429.8,
                 "source": "rail_jax.expert (brax PPO, published settings), the full run in one "
                           "command on an H100 (rail_jax/experts/humanoid/): its final "
                           "evaluation at 55.1M steps, the stricter of it and the mean of its last "
                           "3 evaluations, from 50.5M on (8,430; the return was still rising "
                           "until then)"},
}


def rollout_stats(returns: np.ndarray, alpha: float = 0.9) -> dict:
    var, cvar = metrics.var_cvar(-returns, alpha)
    return {"mean_return": float(returns.mean()), "std_return": float(returns.std()),
            "var_cost": float(var), "cvar_cost": float(cvar), "episodes": len(returns)}


def training(expert_dir: Path) -> dict:
    """Env steps, wall seconds and provenance of the expert's training."""
    if (expert_dir / "expert.json").is_file():  # rail_jax.expert (brax PPO)
        m = json.loads((expert_dir / "expert.json").read_text())
        return {"trainer": m["trainer"], "env_steps": m["env_steps"], "seconds": m["seconds"],
                "settings": m["settings"], "segments": m.get("segments", [])}
    last = json.loads((expert_dir / "metrics.jsonl").read_text().splitlines()[-1])
    # origin.json: one segment's provenance, or a list of them for a training resumed in parts
    origin = json.loads((expert_dir / "origin.json").read_text())
    return {"trainer": "rail_jax.train reward=env (TRPO)", "env_steps": last["train/env_steps"],
            "seconds": last["train/wall_s"],
            "segments": origin if isinstance(origin, list) else [origin]}


def entry(env_name: str, episodes: int, many: int, seed: int) -> dict:
    expert_dir = SHIPPED / env_name
    agent = policies.load(expert_dir)
    key = jax.random.PRNGKey(seed)
    modes = ("stochastic", "mean")
    stats = {mode: rollout_stats(policies.returns(agent, episodes, key, mode == "mean"))
             for mode in modes}
    large = {mode: np.asarray(policies.returns(agent, many, jax.random.fold_in(key, 1),
                                               mode == "mean")) for mode in modes}
    large = {"episodes": many, **{mode: {"mean_return": float(r.mean()),
                                         "standard_error": float(r.std() / np.sqrt(many))}
                                  for mode, r in large.items()}}
    ref = REFERENCE.get(env_name)
    return {**stats, "many": large, "training": training(expert_dir), "reference": ref,
            "meets_reference": None if ref is None else
            max(large[m]["mean_return"] for m in modes) >= ref["return"],
            "evaluated": provenance.record("python rail_jax/experts_report.py")}


@dataclasses.dataclass(frozen=True)
class Args:
    envs: str | None = option(None, "tasks, comma-separated; none: every shipped expert")
    episodes: int = option(50, "episodes of each mode", check=at_least(2))
    many: int = option(2048, "rollouts of the large sample", check=at_least(1))
    seed: int = option(0, "seed of the rollouts", check=at_least(0))
    out: str = option("experiments/results/experts.json", "the report")


def main(argv: list[str]) -> int:
    if wants_help(argv):
        print(help_text("python rail_jax/experts_report.py", Args))
        return 0
    try:
        a = dataclasses.asdict(parse(Args, argv))
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    names = a["envs"].split(",") if a["envs"] else [
        n for n in envs.TASKS if (SHIPPED / n).is_dir()]
    out = Path(a["out"])
    result = json.loads(out.read_text()) if out.is_file() else {}
    for name in names:
        result[name] = entry(name, int(a["episodes"]), int(a["many"]), int(a["seed"]))
        s, m = result[name]["stochastic"], result[name]["mean"]
        print(f"{name}: stochastic {s['mean_return']:.2f} ± {s['std_return']:.2f}, "
              f"mean action {m['mean_return']:.2f} ± {m['std_return']:.2f}, "
              f"{a['many']} rollouts {result[name]['many']}, "
              f"meets reference: {result[name]['meets_reference']}")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(dict(sorted(result.items())), indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
