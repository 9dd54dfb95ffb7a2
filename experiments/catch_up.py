"""Trains the members of a sweep that lag behind the others up to the others' iteration.

    python experiments/catch_up.py work=runs/reproduce-hopper-40seeds

A command killed while it saved leaves some members one checkpoint ahead; when only each
member's latest checkpoint was kept (as the parts a device call returned once held), no
iteration is held by all of them and the sweep cannot resume. Members are independent runs
(one vmapped program; tests/test_sweep.py checks that a sweep equals separate runs), so the
lagging ones train as a sweep of their own, in work/catch-up, to the leaders' iteration; their
checkpoints and logs then join the work directory, and sweep.json records the segment with the
members it trained. Does nothing when all members are at the same iteration.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from rail_jax import checkpoint, sweep
from rail_jax.config import ConfigError
from rail_jax.demos import for_config as load_demos


def lagging(work: Path) -> tuple[list[int], int]:
    """The members whose last checkpoint is older than the latest any member holds, and that
    iteration."""
    n = len(json.loads((work / "sweep.json").read_text())["members"])
    last = []
    for i in range(n):
        held = checkpoint.steps(work / f"member-{i:02d}")
        if not held:
            raise ConfigError(f"{work}/member-{i:02d} holds no checkpoint")
        last.append(held[-1])
    return [i for i, s in enumerate(last) if s < max(last)], max(last)


def catch_up(work: Path, command: str) -> list[int]:
    """Trains the lagging members to the leaders' iteration; returns their indices."""
    lag, target = lagging(work)
    if not lag:
        return []
    meta = json.loads((work / "sweep.json").read_text())
    sub = work / "catch-up"
    shutil.rmtree(sub, ignore_errors=True)
    for j, i in enumerate(lag):
        shutil.copytree(work / f"member-{i:02d}", sub / f"member-{j:02d}")
    (sub / "sweep.json").write_text(json.dumps(
        {"config": {**meta["config"], "out": str(sub)},
         "members": [meta["members"][i] for i in lag], "segments": []}, indent=2))
    cfg, ms = sweep.parse([f"resume={sub}"])
    sweep.run(cfg, ms, load_demos(cfg), command=command, until=target)
    for j, i in enumerate(lag):  # config.json stays: the copy's names the catch-up folder
        for part in ("checkpoints", "metrics.jsonl"):
            dst = work / f"member-{i:02d}" / part
            shutil.rmtree(dst) if dst.is_dir() else dst.unlink()
            shutil.move(sub / f"member-{j:02d}" / part, dst)
    done = json.loads((sub / "sweep.json").read_text())["segments"]
    meta["segments"] += [{**seg, "members": lag} for seg in done]
    (work / "sweep.json").write_text(json.dumps(meta, indent=2))
    shutil.rmtree(sub)
    return lag


def main(argv: list[str]) -> int:
    args = dict(a.partition("=")[::2] for a in argv)
    if set(args) != {"work"}:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    lag = catch_up(Path(args["work"]), "python experiments/catch_up.py " + " ".join(argv))
    print(f"caught up members {lag}" if lag else "no member lags")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
