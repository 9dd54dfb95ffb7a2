"""λ_CVaR × α × seed sweeps as one vmapped, jitted program.

    python -m rail_jax.sweep env=hopper lambda_cvar=0,0.25,0.5,0.75 seeds=4 [alpha=0.9] [key=value ...]

λ_CVaR, α and the seed are traced leaves of each member's TrainState, so `jax.vmap(train_step)`
runs every member in one compiled program; shape-setting settings (num_envs, episode length,
network sizes) are shared. Each member's directory out/member-NN/ is a run directory like
rail_jax.train's (config.json, metrics.jsonl, orbax checkpoints every checkpoint_every
iterations and at the end), so rail_jax.evaluate takes it; `resume=DIR [iterations=N]` continues
every member from its last checkpoint (out/sweep.json keeps the config and the members). The
sweep writes summary.json, summary.md and summary.png (final mean return and CVaR_0.9 of the
true cost against λ_CVaR, mean ± std over seeds).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from rail_jax import checkpoint, envs, learner, provenance
from rail_jax.config import Config, ConfigError, from_dict, help_text, parse_overrides, split_args, to_dict
from rail_jax.train import load_demos, resume_log

MEMBERS = "members"  # the vmapped axis of a sweep
# marks a work directory whose checkpoints hold only what rollouts read (experiments/eval_pack.py)
EVAL_ONLY = "eval-only.json"


@dataclasses.dataclass(frozen=True)
class Member:
    lambda_cvar: float
    alpha: float
    seed: int


def members(lambdas, alphas, seeds) -> list[Member]:
    return [Member(lam, a, s) for lam, a, s in itertools.product(lambdas, alphas, seeds)]


def init_states(cfg: Config, env, ms: list[Member]):
    keys = jnp.stack([jax.random.PRNGKey(m.seed) for m in ms])
    lams = jnp.array([m.lambda_cvar for m in ms], jnp.float32)
    alphas = jnp.array([m.alpha for m in ms], jnp.float32)
    return jax.vmap(lambda k, lam, a: learner.init_state(cfg, env, k, lam, a))(keys, lams, alphas)


def make_step(cfg: Config, env, expert=None):
    """Every member's train step at once: states stacked on a leading axis -> (states, metrics)."""
    return jax.vmap(learner.make_train_step(cfg, env, expert, axis_name=MEMBERS),
                    axis_name=MEMBERS)


def run(cfg: Config, ms: list[Member], expert=None, progress=True,
        max_seconds: float | None = None, command: str | None = None,
        until: int | None = None) -> dict | None:
    """Trains all members for cfg.iterations; returns (and writes) the summary. With
    `max_seconds`, stops at the first iteration past that many seconds of this call, and with
    `until` at that iteration at the latest; either saves a checkpoint there and returns None
    if cfg.iterations is not reached (resume goes on). sweep.json lists each call's iterations
    with its card, commit (at its start) and `command`."""
    env = envs.make(cfg.env)
    if cfg.reward == "gail" and expert is None:
        expert = load_demos(cfg)
    out = Path(cfg.out)
    dirs = [out / f"member-{i:02d}" for i in range(len(ms))]
    for d, m in zip(dirs, ms, strict=True):
        d.mkdir(parents=True, exist_ok=True)
        member_cfg = dataclasses.replace(cfg, lambda_cvar=m.lambda_cvar, alpha=m.alpha, seed=m.seed)
        (d / "config.json").write_text(json.dumps(to_dict(member_cfg), indent=2))
    meta_path = out / "sweep.json"
    segments = json.loads(meta_path.read_text()).get("segments", []) if cfg.resume else []
    meta = {"config": to_dict(cfg), "members": [dataclasses.asdict(m) for m in ms],
            "segments": segments}
    meta_path.write_text(json.dumps(meta, indent=2))
    step = jax.jit(make_step(cfg, env, expert))
    states = init_states(cfg, env, ms)
    if cfg.resume is not None:
        states = _restore(states, dirs)
    mngrs = [checkpoint.manager(d) for d in dirs]  # after _restore: a manager caches its steps
    start = int(states.iteration[0])
    end = cfg.iterations if until is None else min(until, cfg.iterations)
    if start < end and (out / EVAL_ONLY).is_file():
        raise ConfigError(f"{out} is an evaluation pack (its discriminators and critics are "
                          f"zeroed); train from the work directory it was packed from")
    t_call = time.time()
    t0 = t_call - max(resume_log(d / "metrics.jsonl", start) for d in dirs)
    logs = [open(d / "metrics.jsonl", "a") for d in dirs]
    # the commit that trains, read now: a result written later must not name a commit made
    # while it ran
    started = provenance.record(command or " ".join(sys.argv))
    it = start
    for it in range(start + 1, end + 1):
        states, metrics = step(states)
        stop = it == end or max_seconds is not None and time.time() - t_call > max_seconds
        metrics = {k: np.asarray(v) for k, v in jax.device_get(metrics).items()}
        wall = time.time() - t0
        # logged and flushed before the checkpoint, so that a command killed at any point
        # leaves every checkpointed iteration in the log (buffered rows once went missing)
        for i, log in enumerate(logs):
            row = {k: float(v[i]) for k, v in metrics.items()}
            log.write(json.dumps({"iteration": it, **row, "train/wall_s": wall}) + "\n")
            log.flush()
        if it % cfg.checkpoint_every == 0 or stop:
            # one transfer of the stacked state, not one per member and leaf: 80 Hopper members'
            # saves took 17-26 s on an H200, and on this CPU 6.5 s against 4.1 s from the host
            host = jax.device_get(states)
            for i, mngr in enumerate(mngrs):
                checkpoint.save(mngr, it, _member(host, i))
        if progress:
            steps = metrics["train/env_steps"].sum()
            print(f"it {it:>5}/{cfg.iterations} | {len(ms)} members | {steps / wall:>10,.0f} env steps/s "
                  f"| return {metrics['train/return_mean'].mean():9.2f}", flush=True)
        if stop:
            break
    for log in logs:
        log.close()
    for mngr in mngrs:
        mngr.close()
    if it > start:
        segments.append({**started, "iterations": f"{start + 1}-{it}"})
        meta_path.write_text(json.dumps(meta, indent=2))
    if it < cfg.iterations:
        return None
    final = [json.loads((d / "metrics.jsonl").read_text().splitlines()[-1]) for d in dirs]
    return write_summary(out, ms, {k: np.array([f[k] for f in final]) for k in final[0]})


def _member(states, i: int):
    return jax.tree.map(lambda x: x[i], states)


def _restore(states, dirs: list[Path]):
    """Every member's checkpoint of the last iteration that all of them hold, stacked. A
    command killed while it saved leaves some members one checkpoint ahead (on an H200, 54 of
    80 Hopper members lacked the last one); those newer ones are deleted, since the resumed
    run trains those iterations again and would save them anew."""
    held = [checkpoint.steps(d) for d in dirs]
    if not all(held):
        raise ConfigError(f"resume: {dirs[[bool(h) for h in held].index(False)]} holds no checkpoint")
    common = set.intersection(*map(set, held))
    if not common:
        raise ConfigError(f"resume: no iteration is checkpointed in every member of {dirs[0].parent}; "
                          "experiments/catch_up.py trains the lagging ones to the others'")
    step = max(common)
    for d in dirs:
        checkpoint.delete_after(d, step)
    restored = [checkpoint.restore(d, _member(states, i), step) for i, d in enumerate(dirs)]
    return jax.tree.map(lambda *x: jnp.stack(x), *restored)


def write_summary(out: Path, ms: list[Member], final: dict) -> dict:
    rows = []
    for lam, alpha in dict.fromkeys((m.lambda_cvar, m.alpha) for m in ms):
        idx = [i for i, m in enumerate(ms) if (m.lambda_cvar, m.alpha) == (lam, alpha)]
        ret, cv = final["train/return_mean"][idx], final["train/true_cost_cvar"][idx]
        rows.append(dict(lambda_cvar=lam, alpha=alpha, seeds=[ms[i].seed for i in idx],
                         return_mean=float(ret.mean()), return_std=float(ret.std()),
                         cvar_mean=float(cv.mean()), cvar_std=float(cv.std())))
    summary = {"members": [dataclasses.asdict(m) for m in ms], "rows": rows}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    lines = ["| λ_CVaR | α | seeds | final mean return | final CVaR_α of true cost |",
             "| --- | --- | --- | --- | --- |"]
    lines += [f"| {r['lambda_cvar']} | {r['alpha']} | {len(r['seeds'])} | {r['return_mean']:.2f} ± "
              f"{r['return_std']:.2f} | {r['cvar_mean']:.2f} ± {r['cvar_std']:.2f} |" for r in rows]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    _plot(out / "summary.png", rows)
    return summary


def _plot(path: Path, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
    for alpha in dict.fromkeys(r["alpha"] for r in rows):
        sel = [r for r in rows if r["alpha"] == alpha]
        lam = [r["lambda_cvar"] for r in sel]
        for ax, key in zip(axes, ("return", "cvar"), strict=True):
            ax.errorbar(lam, [r[f"{key}_mean"] for r in sel], yerr=[r[f"{key}_std"] for r in sel],
                        marker="o", capsize=3, label=f"α={alpha}")
    axes[0].set(xlabel="λ_CVaR", ylabel="final mean true return")
    axes[1].set(xlabel="λ_CVaR", ylabel="final CVaR_α of true cost")
    axes[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _floats(key: str, text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise ConfigError(f"{key}: expected comma-separated floats, got {text!r}") from None


def _resumed(run_dir: str, argv: list[str]) -> tuple[Config, list[Member]]:
    path = Path(run_dir) / "sweep.json"
    try:
        saved = json.loads(path.read_text())
        base, ms = from_dict(saved["config"]), [Member(**m) for m in saved["members"]]
    except (OSError, ValueError, TypeError, KeyError) as e:
        raise ConfigError(f"resume: cannot read {path} ({e})") from None
    cfg = dataclasses.replace(parse_overrides(argv, base), out=run_dir, resume=run_dir)
    return cfg.resolved(), ms


def parse(argv: list[str]) -> tuple[Config, list[Member]]:
    sweep, rest = split_args(argv, {"lambda_cvar": None, "alpha": None, "seeds": "1"})
    cfg = parse_overrides(rest)
    if cfg.resume is not None:
        return _resumed(cfg.resume, rest)
    cfg = cfg.resolved()
    lambdas = _floats("lambda_cvar", sweep["lambda_cvar"]) if sweep["lambda_cvar"] else [cfg.lambda_cvar]
    alphas = _floats("alpha", sweep["alpha"]) if sweep["alpha"] else [cfg.alpha]
    if not sweep["seeds"].isdigit() or int(sweep["seeds"]) < 1:
        raise ConfigError(f"seeds: must be an integer >= 1, got {sweep['seeds']!r}")
    seeds = [cfg.seed + i for i in range(int(sweep["seeds"]))]
    for lam in lambdas:  # the same range checks as a single run
        parse_overrides([f"lambda_cvar={lam}"])
    for a in alphas:
        parse_overrides([f"alpha={a}"])
    if cfg.out is None:
        cfg = dataclasses.replace(cfg, out=f"runs/sweep-{cfg.env}-{time.strftime('%Y%m%d-%H%M%S')}")
    return cfg, members(lambdas, alphas, seeds)


def main(argv: list[str]) -> int:
    if any(a in ("-h", "--help") for a in argv):
        print(help_text("rail_jax.sweep").replace("[key=value ...]", "lambda_cvar=L1,L2 alpha=A1,.. "
                                                  "seeds=N [key=value ...]"))
        return 0
    try:
        cfg, ms = parse(argv)
        expert = load_demos(cfg) if cfg.reward == "gail" else None
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    run(cfg, ms, expert, command="python -m rail_jax.sweep " + " ".join(argv))
    print(f"results in {cfg.out}/ (member-NN/, summary.json, summary.md, summary.png)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
