"""Trains RAIL (or GAIL with lambda_cvar=0, or an expert with reward=env) on one task.

    python -m rail_jax.train env=hopper lambda_cvar=0.5 seed=0 num_envs=2048 iterations=500 \
        expert=PATH out=DIR          # python -m rail_jax.train --help lists every key

The run directory holds config.json (resolved), metrics.jsonl (one line per iteration) and
orbax checkpoints; resume=DIR continues a run from its last checkpoint.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path

import jax

from rail_jax import checkpoint, demos, envs, learner, loop, rundir
from rail_jax.config import Config, ConfigError, from_dict, help_text, parse_overrides, to_dict
from rail_jax.options import wants_help
from rail_jax.rundir import RunStopped, write_atomic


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
        return rundir.resumed(argv, base, cfg.resume)
    if cfg.out is None:
        cfg = dataclasses.replace(cfg, out=f"runs/{cfg.env}-{time.strftime('%Y%m%d-%H%M%S')}")
    rundir.check_out(Path(cfg.out), cfg.overwrite)
    return cfg.resolved()


def check_resume(cfg: Config) -> int:
    """The iteration a resumed run restarts from; ConfigError if it has nothing to do."""
    held = checkpoint.steps(cfg.out)
    if not held:
        raise ConfigError(f"resume: {cfg.out} holds no checkpoint")
    rundir.check_iterations(cfg, held[-1])
    return held[-1]


class Progress:
    """One line an iteration: speed, elapsed time and an ETA from the iterations after the
    first of this command (which includes compiling), then the learning figures."""

    def __init__(self, total: int):
        self.total, self.first = total, None

    def __call__(self, it: int, m: dict) -> None:
        wall = m["train/wall_s"]
        if self.first is None:
            self.first = (it, wall)
        i0, w0 = self.first
        if it > i0:
            per = (wall - w0) / (it - i0)
            timing = f"{per:6.2f} s/it | ETA {_clock(per * (self.total - it))}"
        else:
            timing = "first iteration (compiles)"
        print(f"it {it:>5}/{self.total} | {_clock(wall)} | {timing} | {m['train/steps_per_s']:>9,.0f} "
              f"env steps/s | return {m['train/return_mean']:9.2f} | CVaR0.9 cost "
              f"{m['train/true_cost_cvar']:9.2f} | nu {m['train/nu']:8.3f} | kl {m['train/kl']:.4f}",
              flush=True)


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def run(cfg: Config, expert: learner.Demos | None = None,
        progress_fn: Callable[[int, dict], None] | None = None) -> Path:
    """Trains to cfg.iterations, writing the run directory; returns its path. Raises RunStopped
    (after saving a checkpoint of the last good iteration) on SIGINT/SIGTERM or a non-finite
    loss, KL, ν or parameter, and ConfigError if a resumed run's checkpoints do not restore."""
    env = envs.make(cfg.env)
    if cfg.reward == "gail" and expert is None:
        expert = demos.for_config(cfg)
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

    step = jax.jit(learner.make_train_step(cfg, env, expert))
    loop.train(cfg, [out], state, step, stacked=False, resumed=cfg.resume is not None,
               resume_command=f"python -m rail_jax.train resume={out}",
               progress_fn=progress_fn or Progress(cfg.iterations))
    return out


def main(argv: list[str]) -> int:
    if wants_help(argv):
        print(help_text("python -m rail_jax.train"))
        return 0
    try:
        cfg = load_config(argv)
        if cfg.resume is not None:
            check_resume(cfg)
        # A bad expert file must fail before anything is written.
        expert = demos.for_config(cfg) if cfg.reward == "gail" else None
        out = run(cfg, expert)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except RunStopped as e:
        print(str(e), file=sys.stderr)
        return e.code
    except KeyboardInterrupt as e:
        print("interrupted twice: stopped at once; continue from the newest checkpoint with: "
              f"python -m rail_jax.train resume={cfg.out}", file=sys.stderr)
        return rundir.exit_code(e)
    print(f"results in {out}/ (config.json, metrics.jsonl, checkpoints/)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
