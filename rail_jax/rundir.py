"""What keeps a run directory whole: refusing to clobber one, atomic rewrites, the metrics log
cut back to a checkpoint, stops on signals and on non-finite values."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import tempfile
from pathlib import Path

import numpy as np

from rail_jax.config import Config, parse_overrides
from rail_jax.options import ConfigError

# Settings a resumed run cannot change: the checkpoint's shapes, or what it was trained on.
RESUME_FIXED = ("env", "reward", "hidden", "policy_std", "num_envs", "sampler")

EXIT_NONFINITE = 3  # the run stopped at a non-finite loss, KL, ν or parameter
EXIT_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}

# the quantities whose non-finite value stops a run (the episode statistics are NaN, rightly,
# in a segment where no episode ended)
GUARDED = ("train/disc_loss", "train/value_loss", "train/kl", "train/surrogate_gain",
           "train/entropy", "train/nu", "train/h_alpha", "train/params_finite")


class RunStopped(Exception):
    """Training stopped before cfg.iterations, after saving what could be saved; `code` is the
    process exit code, str() the message for stderr."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = code


class Interrupted(KeyboardInterrupt):
    """A signal that stops a command at once; `code` is its exit code (130 SIGINT, 143 SIGTERM)."""

    def __init__(self, signum: int = signal.SIGINT):
        super().__init__()
        self.code = EXIT_SIGNAL[signum]


def exit_code(e: KeyboardInterrupt) -> int:
    return getattr(e, "code", 130)


class Signals:
    """Within it SIGINT and SIGTERM ask a loop to stop at its next safe point (`received`); a
    second one stops at once (Interrupted). With graceful=False the first one does."""

    def __init__(self, graceful: bool = True):
        self.received = None
        self.graceful = graceful

    def _handle(self, signum, frame):
        if self.received is not None or not self.graceful:
            raise Interrupted(signum)
        self.received = signum

    def __enter__(self):
        self._old = {s: signal.signal(s, self._handle) for s in EXIT_SIGNAL}
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)


def holds_run(path: Path) -> bool:
    return any((path / name).exists() for name in
               ("config.json", "metrics.jsonl", "checkpoints", "sweep.json"))


def check_out(out: Path, overwrite: bool, resume: str = "resume={out} continues it, ") -> None:
    """ConfigError unless `out` can become a new run directory: not a file, not a run already
    (unless overwrite), creatable. Writes nothing."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"out: {out} is a file, not a directory")
    if out.is_dir() and holds_run(out) and not overwrite:
        raise ConfigError(f"out: {out} already holds a run; {resume.format(out=out)}"
                          "overwrite=true replaces it")
    parent = next(p for p in (out.absolute(), *out.absolute().parents) if p.exists())
    try:  # a probe, removed at once: nothing is written before the run starts
        os.rmdir(tempfile.mkdtemp(dir=parent))
    except OSError as e:
        raise ConfigError(f"out: cannot create {out} in {parent} ({e.strerror})") from None


def resumed(argv: list[str], base: Config, run_dir: str) -> Config:
    """The config of a resumed run: `base` (the stored one) under the overrides of argv, which
    may not change RESUME_FIXED."""
    cfg = parse_overrides(argv, base)
    for key in RESUME_FIXED:
        if getattr(cfg, key) != getattr(base, key):
            raise ConfigError(f"{key}: {run_dir} was trained with {key}={getattr(base, key)}; "
                              f"a resumed run keeps it (start a new run for {getattr(cfg, key)})")
    return dataclasses.replace(cfg, out=run_dir, resume=run_dir, overwrite=False).resolved()


def check_iterations(cfg: Config, done: int) -> None:
    """ConfigError if a run resumed at iteration `done` would have nothing to do."""
    if cfg.iterations <= done:
        raise ConfigError(f"iterations: {cfg.out} has done {done} iterations; resume with "
                          f"iterations above that (iterations={cfg.iterations} asked for)")


def write_atomic(path: Path, text: str) -> None:
    """Whole or not at all: a crash mid-write leaves the old file."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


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


def non_finite(m: dict) -> str | None:
    """The first guarded metric of an iteration that is not finite (params_finite: 0); `m`'s
    values are floats, or arrays over a sweep's members."""
    for k in GUARDED:
        if k in m:
            v = np.asarray(m[k])
            if not (np.all(np.isfinite(v)) and (k != "train/params_finite" or np.all(v == 1.0))):
                return k
    return None
