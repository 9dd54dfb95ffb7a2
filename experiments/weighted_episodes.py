"""Which episodes RAIL's policy CVaR weight (paper eq. A.2) falls on, for a trained run.

    python experiments/weighted_episodes.py run=DIR [episodes=256] [seed=0] [out=FILE]

Rolls out the run's policy (stochastic, as in training) at its last checkpoint and scores every
episode with the run's own discriminator and ν: its trajectory cost R (eq. 6) and weight
w = λ/(1−α)·(R − ν)⁺. It then reports how R and w go with episode length and with the true
return, and how far the episodes that carry a weight are the ones in the true cost's tail.
This tests the README's explanation of RAIL's heavier tail on Hopper: R = Σ_t γ^t log D_π
rises towards 0 as an episode gets shorter, so R ≥ ν would single out the episodes that end
early, whatever their per-step cost.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import jax
import numpy as np

from rail_jax import checkpoint, cvar, envs, gail, learner, metrics, provenance
from rail_jax.config import ConfigError, from_dict
from rail_jax.options import at_least, help_text, option, parse, wants_help
from rail_jax.rollout import rollout


def episode_table(run_dir: Path, n: int, key: jax.Array) -> dict:
    """Per episode of the run's last policy: R, w, the mean step cost, length and true return."""
    cfg = from_dict(json.loads((run_dir / "config.json").read_text())).resolved()
    if cfg.reward != "gail":
        raise ConfigError(f"weighted_episodes: {run_dir} was trained on reward={cfg.reward}, "
                          "so it has no discriminator")
    env = envs.make(cfg.env)
    state = checkpoint.restore(run_dir, learner.init_state(cfg, env, jax.random.PRNGKey(0)))
    if state is None:
        raise ConfigError(f"weighted_episodes: {run_dir} holds no checkpoint")
    nets = learner.make_nets(cfg, env)
    horizon = envs.task(cfg.env).episode_length

    @jax.jit
    def score(k):
        ep = rollout(env, learner.make_act_fn(nets, state), k, n, horizon, True)
        c = gail.step_cost(learner.disc_logits(cfg, nets, state, state.disc, ep.obs,
                                                learner.disc_action(cfg, ep)))
        r = cvar.discounted_cost(c, ep.mask, cfg.gamma)
        w = cvar.policy_weights(r, state.nu, state.hp.alpha, state.hp.lambda_cvar)
        length = ep.lengths
        mean_c = (c * ep.mask).sum(0) / length
        return dict(R=r, w=w, mean_step_cost=mean_c, length=length, ret=ep.returns)

    table = {k: np.asarray(v) for k, v in score(key).items()}
    table.update(nu=float(state.nu), alpha=float(state.hp.alpha),
                 lambda_cvar=float(state.hp.lambda_cvar), horizon=horizon,
                 iteration=int(state.iteration))
    return table


def _rank_corr(x: np.ndarray, y: np.ndarray) -> float | None:
    """Spearman's ρ, ties given their mean rank (many lengths tie at the horizon); None where
    either side is constant."""
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return None

    def ranks(v):
        order = np.argsort(v, kind="stable")
        r = np.empty(len(v))
        r[order] = np.arange(len(v))
        for u in np.unique(v):  # average the ranks of ties
            r[v == u] = r[v == u].mean()
        return r

    return float(np.corrcoef(ranks(x), ranks(y))[0, 1])


def summarize(t: dict) -> dict:
    """How the weighted episodes differ from the rest, and from the true cost's tail."""
    weighted = t["w"] > 0
    true_cost = -t["ret"]
    var_true, _ = metrics.var_cvar(true_cost, t["alpha"])
    tail = true_cost >= var_true

    def group(sel):
        if not sel.any():
            return None
        return {"episodes": int(sel.sum()), "mean_length": float(t["length"][sel].mean()),
                "ended_early": float((t["length"][sel] < t["horizon"]).mean()),
                "mean_return": float(t["ret"][sel].mean()),
                "mean_R": float(t["R"][sel].mean()),
                "mean_step_cost": float(t["mean_step_cost"][sel].mean()),
                "mean_weight": float(t["w"][sel].mean())}

    return {
        "episodes": len(t["R"]), "iteration": t["iteration"], "nu": t["nu"],
        "lambda_cvar": t["lambda_cvar"], "alpha": t["alpha"], "horizon": t["horizon"],
        "spearman_R_length": _rank_corr(t["R"], t["length"]),
        "spearman_R_return": _rank_corr(t["R"], t["ret"]),
        "spearman_R_mean_step_cost": _rank_corr(t["R"], t["mean_step_cost"]),
        "weighted": group(weighted), "unweighted": group(~weighted),
        "true_tail": group(tail),
        # overlap of "carries a weight" with "is in the true cost's α-tail"
        "tail_share_weighted": float(weighted[tail].mean()),
        "weighted_share_in_tail": float(tail[weighted].mean()) if weighted.any() else None,
    }


@dataclasses.dataclass(frozen=True)
class Args:
    run: str | None = option(None, "a RAIL run directory", required=True)
    episodes: int = option(256, "episodes to sample", check=at_least(2))
    seed: int = option(0, "seed of the rollouts", check=at_least(0))
    out: str | None = option(None, "the report (.json); none: printed only")


def main(argv: list[str]) -> int:
    if wants_help(argv):
        print(help_text("python experiments/weighted_episodes.py", Args))
        return 0
    try:
        a = dataclasses.asdict(parse(Args, argv))
        run_dir = Path(a["run"]).absolute()
        t = episode_table(run_dir, a["episodes"], jax.random.PRNGKey(a["seed"]))
    except (ConfigError, OSError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    s = summarize(t)
    s["run"] = str(a["run"])
    s["provenance"] = provenance.record("python experiments/weighted_episodes.py " + " ".join(argv))
    text = json.dumps(s, indent=2)
    if a["out"]:
        Path(a["out"]).parent.mkdir(parents=True, exist_ok=True)
        Path(a["out"]).write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
