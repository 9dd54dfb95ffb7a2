"""Trains RAIL (or GAIL with lambda_cvar=0, or an expert with reward=env) on one task.

    python -m rail_jax.train env=hopper lambda_cvar=0.5 seed=0 num_envs=2048 iterations=500 \
        expert=PATH out=DIR          # python -m rail_jax.train --help lists every key

The run directory holds config.json (resolved), metrics.jsonl (one line per iteration) and
orbax checkpoints; resume=DIR continues a run from its last checkpoint.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

from rail_jax import checkpoint, demos, envs, learner
from rail_jax.config import Config, ConfigError, from_dict, help_text, parse_overrides, to_dict

# Settings a resumed run cannot change: the checkpoint's shapes, or what it was trained on.
RESUME_FIXED = ("env", "reward", "hidden", "policy_std", "num_envs", "sampler")
EXIT_NONFINITE = 3  # the run stopped at a non-finite loss, KL, ν or parameter
EXIT_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}


class RunStopped(Exception):
    """Training stopped before cfg.iterations, after saving what could be saved; `code` is the
    process exit code, str() the message for stderr."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = code


def holds_run(path: Path) -> bool:
    return any((path / name).exists() for name in ("config.json", "metrics.jsonl", "checkpoints"))


def load_config(argv: list[str]) -> Config:
    """The run's resolved config from `key=value` args; with resume=DIR, DIR's config underneath.
    Checks, before anything is written, that a new run's out= can hold it and that a resume's
    overrides keep what its checkpoints were trained with."""
    cfg = parse_overrides(argv)
    if cfg.resume is not None:
        path = Path(cfg.resume) / "config.json"
        try:
            base = from_dict(json.loads(path.read_text()))
        except (OSError, ValueError, TypeError) as e:
            raise ConfigError(f"resume: cannot read {path} ({e})") from None
        cfg = parse_overrides(argv, base)
        for key in RESUME_FIXED:
            if getattr(cfg, key) != getattr(base, key):
                raise ConfigError(f"{key}: {cfg.resume} was trained with {key}={getattr(base, key)}; "
                                  f"a resumed run keeps it (start a new run for {getattr(cfg, key)})")
        return dataclasses.replace(cfg, out=cfg.resume, overwrite=False).resolved()
    if cfg.out is None:
        cfg = dataclasses.replace(cfg, out=f"runs/{cfg.env}-{time.strftime('%Y%m%d-%H%M%S')}")
    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"out: {out} is a file, not a directory")
    if out.is_dir() and holds_run(out) and not cfg.overwrite:
        raise ConfigError(f"out: {out} already holds a run; resume={out} continues it, "
                          "overwrite=true replaces it")
    parent = next(p for p in (out.absolute(), *out.absolute().parents) if p.exists())
    try:  # a probe, removed at once: nothing is written before the run starts
        os.rmdir(tempfile.mkdtemp(dir=parent))
    except OSError as e:
        raise ConfigError(f"out: cannot create {out} in {parent} ({e.strerror})") from None
    return cfg.resolved()


def check_resume(cfg: Config) -> int:
    """The iteration a resumed run restarts from; ConfigError if it has nothing to do."""
    held = checkpoint.steps(cfg.out)
    if not held:
        raise ConfigError(f"resume: {cfg.out} holds no checkpoint")
    if cfg.iterations <= held[-1]:
        raise ConfigError(f"iterations: {cfg.out} has done {held[-1]} iterations; resume with "
                          f"iterations above that (iterations={cfg.iterations} asked for)")
    return held[-1]


def write_atomic(path: Path, text: str) -> None:
    """Whole or not at all: a crash mid-write leaves the old file."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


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


# the quantities whose non-finite value stops a run (the episode statistics are NaN, rightly,
# in a segment where no episode ended)
GUARDED = ("train/disc_loss", "train/value_loss", "train/kl", "train/surrogate_gain",
           "train/entropy", "train/nu", "train/h_alpha", "train/params_finite")


def non_finite(m: dict) -> str | None:
    """The first guarded metric of an iteration that is not finite (params_finite: 0)."""
    for k in GUARDED:
        if k in m and not (np.isfinite(m[k]) and (k != "train/params_finite" or m[k] == 1.0)):
            return k
    return None


class _Signals:
    """SIGINT and SIGTERM ask the loop to stop after the current iteration; a second one stops
    at once (KeyboardInterrupt, which main turns into a plain exit)."""

    def __init__(self):
        self.received = None

    def _handle(self, signum, frame):
        if self.received is not None:
            raise KeyboardInterrupt
        self.received = signum

    def __enter__(self):
        self._old = {s: signal.signal(s, self._handle) for s in EXIT_SIGNAL}
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)


def run(cfg: Config, expert: learner.Demos | None = None,
        progress_fn: Callable[[int, dict], None] | None = None) -> Path:
    """Trains to cfg.iterations, writing the run directory; returns its path. Raises RunStopped
    (after saving a checkpoint of the last good iteration) on SIGINT/SIGTERM or a non-finite
    loss, KL, ν or parameter, and ConfigError if a resumed run's checkpoints do not restore."""
    env = envs.make(cfg.env)
    if cfg.reward == "gail" and expert is None:
        expert = load_demos(cfg)
    out = Path(cfg.out)
    state = learner.init_state(cfg, env, jax.random.PRNGKey(cfg.seed))
    if cfg.resume is not None:
        try:
            restored, at = checkpoint.restore_newest(out, state, warn=lambda w: print(w, file=sys.stderr))
        except ValueError as e:
            raise ConfigError(f"resume: {e}") from None
        if restored is None:
            raise ConfigError(f"resume: {out} holds no checkpoint")
        state = restored
        checkpoint.delete_after(out, at)  # skipped damaged ones; this run saves those anew
    elif cfg.overwrite and out.is_dir():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "config.json", json.dumps(to_dict(cfg), indent=2))

    mngr = checkpoint.manager(out)
    step = jax.jit(learner.make_train_step(cfg, env, expert))
    start = int(state.iteration)
    t0, t_last, steps_last = time.time(), time.time(), float(state.env_steps)
    t0 -= resume_log(out / "metrics.jsonl", start)
    saved = start if cfg.resume is not None else None  # the newest iteration checkpointed
    try:
        with _Signals() as signals, open(out / "metrics.jsonl", "a") as log:
            for it in range(start + 1, cfg.iterations + 1):
                good = state
                state, m = step(state)
                m = {k: float(np.asarray(v)) for k, v in jax.device_get(m).items()}
                now = time.time()
                m["train/steps_per_s"] = (m["train/env_steps"] - steps_last) / max(now - t_last, 1e-9)
                m["train/wall_s"] = now - t0
                t_last, steps_last = now, m["train/env_steps"]
                log.write(json.dumps({"iteration": it, **m}) + "\n")
                log.flush()
                bad = non_finite(m)
                if bad is not None:
                    if saved != it - 1:
                        checkpoint.save(mngr, it - 1, good)
                    raise RunStopped(EXIT_NONFINITE, f"error: {bad} is not finite at iteration {it}; "
                                     f"stopped without saving it (the newest checkpoint is iteration "
                                     f"{it - 1}); {out}/metrics.jsonl has the iterations before")
                if it % cfg.checkpoint_every == 0 or it == cfg.iterations or signals.received:
                    checkpoint.save(mngr, it, state)
                    saved = it
                (progress_fn or (lambda i, mm: print_progress(i, cfg.iterations, mm)))(it, m)
                if signals.received and it < cfg.iterations:
                    raise RunStopped(EXIT_SIGNAL[signals.received],
                                     f"interrupted at iteration {it}; continue with: "
                                     f"python -m rail_jax.train resume={out}")
    finally:
        mngr.close()
    return out


def resume_log(log: Path, iteration: int) -> float:
    """Cuts the metrics log back to the iterations up to `iteration` (the checkpoint resumed
    from; a command killed after its last checkpoint logged more) and returns the wall seconds
    logged there, so that a resumed run's train/wall_s counts the segments before it."""
    rows = []
    for line in log.read_text().splitlines() if log.is_file() else []:
        try:
            rows.append(json.loads(line))
        except ValueError:  # a line cut short by a kill
            break
    rows = [r for r in rows if r["iteration"] <= iteration]
    write_atomic(log, "".join(json.dumps(r) + "\n" for r in rows))
    return float(rows[-1]["train/wall_s"]) if rows else 0.0


def main(argv: list[str]) -> int:
    if any(a in ("-h", "--help") for a in argv):
        print(help_text("rail_jax.train"))
        return 0
    try:
        cfg = load_config(argv)
        if cfg.resume is not None:
            check_resume(cfg)
        # A bad expert file must fail before anything is written.
        expert = load_demos(cfg) if cfg.reward == "gail" else None
        out = run(cfg, expert)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except RunStopped as e:
        print(str(e), file=sys.stderr)
        return e.code
    except KeyboardInterrupt:
        print("interrupted twice: stopped at once; continue from the newest checkpoint with: "
              f"python -m rail_jax.train resume={cfg.out}", file=sys.stderr)
        return 130
    print(f"results in {out}/ (config.json, metrics.jsonl, checkpoints/)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
