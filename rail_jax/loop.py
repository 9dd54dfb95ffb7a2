"""The one host loop of training, for a single run and for a sweep's members alike: step,
log, guard, checkpoint, stop on a signal. A single run is one directory and an unstacked state;
a sweep is one directory a member and states stacked on a leading axis (possibly padded past
the directories' count, for an even split over devices: the padding is neither logged nor
saved)."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rail_jax import checkpoint, distributed, rundir
from rail_jax.config import Config
from rail_jax.members import member
from rail_jax.rundir import EXIT_NONFINITE, EXIT_SIGNAL, RunStopped, non_finite


def train(cfg: Config, dirs: list[Path], states, step, *, stacked: bool, resumed: bool,
          resume_command: str, progress_fn: Callable[[int, dict], None],
          end: int | None = None, max_seconds: float | None = None) -> int:
    """Steps `states` from their iteration to `end` (default cfg.iterations), stopping early at
    the first iteration past `max_seconds`; returns the last iteration done, checkpointed.

    Every iteration appends a row to each directory's metrics.jsonl (flushed before any
    checkpoint, so a kill leaves every checkpointed iteration logged), with cfg.tensorboard the
    same scalars to its tensorboard/ event files, and calls
    progress_fn(iteration, metrics): floats for a single run, arrays over members for a sweep.
    Raises RunStopped after saving a checkpoint of the last good iteration: on SIGINT/SIGTERM
    (exit 130/143; a second signal stops at once), or when a guarded value of any member is not
    finite (EXIT_NONFINITE; that iteration is logged but not saved).

    Over several processes (rail_jax.distributed) every process steps and takes the same
    decisions, and process 0 alone writes the directories and calls progress_fn."""
    start = int(np.asarray(distributed.to_host(states.iteration)).reshape(-1)[0])
    end = cfg.iterations if end is None else min(end, cfg.iterations)
    writes = distributed.is_writer()
    t_call = time.time()
    t0 = t_call - (max(rundir.resume_log(d / "metrics.jsonl", start) for d in dirs) if writes else 0.0)
    steps_last = np.asarray(distributed.to_host(states.env_steps), np.float64)
    t_last, steps_last = t_call, steps_last[:len(dirs)] if stacked else steps_last
    # after any restore: a manager caches its steps
    mngrs = [checkpoint.manager(d) for d in dirs] if writes else []
    logs = [open(d / "metrics.jsonl", "a") for d in dirs] if writes else []
    boards = [_board(d) for d in dirs] if cfg.tensorboard and writes else []
    saved = start if resumed else None  # the newest iteration checkpointed

    def save(i, s):
        # one transfer of the whole state: one per member and leaf is slower, for a large
        # sweep by many seconds a checkpoint
        host = distributed.to_host(s)
        for k, mngr in enumerate(mngrs):
            checkpoint.save(mngr, i, member(host, k) if stacked else host)

    it = start
    try:
        with rundir.Signals() as signals:
            for it in range(start + 1, end + 1):
                good = states
                states, m = step(states)
                m = {k: np.asarray(v, np.float64) for k, v in distributed.to_host(m).items()}
                if stacked:  # the members of dirs, less any padding of the device split
                    m = {k: v[:len(dirs)] for k, v in m.items()}
                now = time.time()
                m["train/steps_per_s"] = (m["train/env_steps"] - steps_last) / max(now - t_last, 1e-9)
                m["train/wall_s"] = np.full_like(m["train/env_steps"], now - t0)
                t_last, steps_last = now, m["train/env_steps"]
                for i, log in enumerate(logs):
                    row = {k: float(v[i] if stacked else v) for k, v in m.items()}
                    log.write(json.dumps({"iteration": it, **row}) + "\n")
                    log.flush()
                    if boards:
                        for k, v in row.items():
                            if np.isfinite(v):  # NaN: no episode ended in the batch
                                boards[i].add_scalar(k, v, it)
                bad = non_finite(m)
                if bad is not None:
                    if saved != it - 1:
                        save(it - 1, good)
                    where = (f" in member(s) {[i for i, v in enumerate(m[bad]) if non_finite({bad: v})]}"
                             if stacked else "")
                    raise RunStopped(EXIT_NONFINITE, f"error: {bad} is not finite at iteration "
                                     f"{it}{where}; stopped without saving it (the newest "
                                     f"checkpoint is iteration {it - 1}); metrics.jsonl has the "
                                     f"iterations before")
                late = max_seconds is not None and now - t_call > max_seconds
                # a signal or the time limit seen by any process stops all
                received = distributed.agree(int(signals.received or 0) * 2 + late)
                signum, late = received // 2, bool(received % 2)
                stop = it == end or late
                if it % cfg.checkpoint_every == 0 or stop or signum:
                    save(it, states)
                    saved = it
                if writes:
                    progress_fn(it, {k: v if stacked else float(v) for k, v in m.items()})
                if signum and it < cfg.iterations:
                    raise RunStopped(EXIT_SIGNAL.get(signum, 130),
                                     f"interrupted at iteration {it}; continue with: "
                                     f"{resume_command}")
                if stop:
                    break
    finally:
        for log in logs:
            log.close()
        for board in boards:
            board.close()
        for mngr in mngrs:
            mngr.close()
    return it


def _board(run_dir: Path):
    """A TensorBoard event writer for run_dir/tensorboard (tensorboardX, which brax requires)."""
    from tensorboardX import SummaryWriter

    return SummaryWriter(str(run_dir / "tensorboard"), flush_secs=10)
