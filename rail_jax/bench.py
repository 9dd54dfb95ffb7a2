"""Throughput benchmark: raw simulation, RAIL training, brax's PPO and a vmapped sweep, in one
process, on the same env and batch (rail_jax.speed says what each figure measures).

    python -m rail_jax.bench env=hopper num_envs=256,1024,4096 [iterations=3] [sweep_members=16]
        [max_sweep_envs=16384] [ppo=true] [phases=true] [scaling=true]
        [out=experiments/results/bench-hopper.json]

Each batch size's record is written to `out` after each part (replacing one of the same batch
size and card), so a run cut short keeps what it measured and one file can gather several
commands.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from rail_jax import envs, provenance
from rail_jax.options import at_least, help_text, option, parse, wants_help
from rail_jax.rundir import Signals, exit_code, write_atomic
from rail_jax.speed import measure


@dataclasses.dataclass(frozen=True)
class Args:
    env: str | None = option(None, "the task", choices=tuple(envs.TASKS), required=True)
    num_envs: tuple[int, ...] = option((256, 1024, 4096), "batch sizes to measure",
                                       check=at_least(1))
    iterations: int = option(3, "timed iterations of each measurement (after a warm-up)",
                             check=at_least(1))
    sweep_members: int = option(16, "members of the sweep measured (0: none)", check=at_least(0))
    max_sweep_envs: int = option(16384, "cap on members × num_envs", check=at_least(1))
    ppo: bool = option(True, "also measure brax's PPO trainer")
    phases: bool = option(True, "also time the phases of a train step")
    scaling: bool = option(True, "with several devices visible, also time one run and the "
                           "sweep on 1, 2, 4, ... of them")
    out: str | None = option(None, "the results file; none: experiments/results/bench-ENV.json")


def main(argv: list[str]) -> int:
    if wants_help(argv):
        print(help_text("python -m rail_jax.bench", Args))
        return 0
    try:
        a = parse(Args, argv)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(a.out or f"experiments/results/bench-{a.env}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = provenance.record("python -m rail_jax.bench " + " ".join(argv))
    try:
        with Signals(graceful=False):
            for b in a.num_envs:
                print(f"num_envs={b}", flush=True)
                measure(a.env, b, a.iterations, a.sweep_members, a.max_sweep_envs, a.ppo, a.phases,
                        a.scaling, report=lambda rec: _add_run(out, a.env, {**rec, **meta}))
    except KeyboardInterrupt as e:
        print(f"interrupted: {out} keeps the records measured so far", file=sys.stderr)
        return exit_code(e)
    print(out.read_text())
    print(f"wrote {out}")
    return 0


def _add_run(path: Path, env_name: str, rec: dict) -> None:
    """Adds a record to the env's results file, replacing one of the same batch size and card, so
    a benchmark can span several commands."""
    result = json.loads(path.read_text()) if path.is_file() else {"env": env_name, "runs": []}
    if result.get("env") != env_name:
        raise ValueError(f"out: {path} holds results for {result.get('env')}, not {env_name}")
    runs = [r for r in result["runs"]
            if (r["num_envs"], r.get("card")) != (rec["num_envs"], rec["card"])]
    result["runs"] = sorted(runs + [rec], key=lambda r: (r.get("card", ""), r["num_envs"]))
    write_atomic(path, json.dumps(result, indent=2))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
