"""Trains RAIL (or GAIL with lambda_cvar=0, or an expert with reward=env) on one task.

    python -m rail_jax.train env=hopper lambda_cvar=0.5 seed=0 num_envs=2048 iterations=500 \
        expert=PATH out=DIR          # python -m rail_jax.train --help lists every key

The run directory holds config.json (resolved), metrics.jsonl (one line per iteration) and
orbax checkpoints; resume=DIR continues a run from its last checkpoint.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

from rail_jax import checkpoint, demos, envs, learner
from rail_jax.config import Config, ConfigError, from_dict, help_text, parse_overrides, to_dict


def load_config(argv: list[str]) -> Config:
    """The run's resolved config from `key=value` args; with resume=DIR, DIR's config underneath."""
    cfg = parse_overrides(argv)
    if cfg.resume is not None:
        path = Path(cfg.resume) / "config.json"
        try:
            base = from_dict(json.loads(path.read_text()))
        except (OSError, ValueError, TypeError) as e:
            raise ConfigError(f"resume: cannot read {path} ({e})") from None
        cfg = parse_overrides(argv, base)
        cfg = dataclasses.replace(cfg, out=cfg.resume)
    if cfg.out is None:
        cfg = dataclasses.replace(cfg, out=f"runs/{cfg.env}-{time.strftime('%Y%m%d-%H%M%S')}")
    return cfg.resolved()


def load_demos(cfg: Config):
    """The first cfg.expert_trajectories demonstrations of cfg.expert (or the shipped ones)."""
    try:
        path = Path(cfg.expert) if cfg.expert else demos.shipped_path(cfg.env)
        if cfg.expert is None and not path.is_file():
            raise ConfigError(
                f"expert: no demonstrations shipped for {cfg.env}; pass expert=PATH (make one "
                f"with python -m rail_jax.expert env={cfg.env}, then python -m rail_jax.demos "
                f"env={cfg.env} expert=runs/expert-{cfg.env})")
        d, _ = demos.load(path, cfg.env)
    except demos.DemoError as e:
        raise ConfigError(f"expert: {e}") from None
    if d.obs.shape[0] < cfg.expert_trajectories:
        raise ConfigError(f"expert_trajectories: {path} holds only {d.obs.shape[0]} "
                          f"trajectories, {cfg.expert_trajectories} asked for")
    return jax.tree.map(lambda x: x[: cfg.expert_trajectories], d)


def print_progress(it: int, total: int, m: dict) -> None:
    print(f"it {it:>5}/{total} | {m['train/steps_per_s']:>10,.0f} env steps/s | return "
          f"{m['train/return_mean']:9.2f} | CVaR0.9 cost {m['train/true_cost_cvar']:9.2f} | "
          f"nu {m['train/nu']:8.3f} | kl {m['train/kl']:.4f}", flush=True)


def run(cfg: Config, expert: learner.Demos | None = None,
        progress_fn: Callable[[int, dict], None] | None = None) -> Path:
    """Trains to cfg.iterations, writing the run directory; returns its path."""
    env = envs.make(cfg.env)
    if cfg.reward == "gail" and expert is None:
        expert = load_demos(cfg)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(to_dict(cfg), indent=2))

    state = learner.init_state(cfg, env, jax.random.PRNGKey(cfg.seed))
    mngr = checkpoint.manager(out)
    if cfg.resume is not None:
        restored = checkpoint.restore(out, state)
        state = state if restored is None else restored
    step = jax.jit(learner.make_train_step(cfg, env, expert))
    start = int(state.iteration)
    t0, t_last, steps_last = time.time(), time.time(), float(state.env_steps)
    t0 -= resume_log(out / "metrics.jsonl", start)
    with open(out / "metrics.jsonl", "a") as log:
        for it in range(start + 1, cfg.iterations + 1):
            state, m = step(state)
            m = {k: float(np.asarray(v)) for k, v in jax.device_get(m).items()}
            now = time.time()
            m["train/steps_per_s"] = (m["train/env_steps"] - steps_last) / max(now - t_last, 1e-9)
            m["train/wall_s"] = now - t0
            t_last, steps_last = now, m["train/env_steps"]
            log.write(json.dumps({"iteration": it, **m}) + "\n")
            log.flush()
            if it % cfg.checkpoint_every == 0 or it == cfg.iterations:
                checkpoint.save(mngr, it, state)
            (progress_fn or (lambda i, mm: print_progress(i, cfg.iterations, mm)))(it, m)
    mngr.close()
    return out


def resume_log(log: Path, iteration: int) -> float:
    """Cuts the metrics log back to the iterations up to `iteration` (the checkpoint resumed
    from; a command killed after its last checkpoint logged more) and returns the wall seconds
    logged there, so that a resumed run's train/wall_s counts the segments before it."""
    rows = [json.loads(x) for x in log.read_text().splitlines()] if log.is_file() else []
    rows = [r for r in rows if r["iteration"] <= iteration]
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return float(rows[-1]["train/wall_s"]) if rows else 0.0


def main(argv: list[str]) -> int:
    if any(a in ("-h", "--help") for a in argv):
        print(help_text("rail_jax.train"))
        return 0
    try:
        cfg = load_config(argv)
        # A bad expert file must fail before anything is written.
        expert = load_demos(cfg) if cfg.reward == "gail" else None
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = run(cfg, expert)
    print(f"results in {out}/ (config.json, metrics.jsonl, checkpoints/)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
