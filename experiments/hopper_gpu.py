"""GPU check of the trainer on Hopper: raw simulation vs training throughput, same env and batch.

    python experiments/hopper_gpu.py out=OUT_DIR [num_envs=2048] [expert_seconds=200] \
        [iterations=20] [work=DIR]

1. raw simulation: B envs, 1000 steps of uniform random actions in one jitted lax.scan (timed
   after a warm-up call on inputs of the same types);
2. a quick Hopper expert: TRPO on the true reward for `expert_seconds`, and 25 demonstrations;
3. `python -m rail_jax.train env=hopper num_envs=B iterations=N expert=...`, the real CLI;
   training throughput is taken over iterations 3..N (compilation excluded).
Run directories go to `work` (default OUT_DIR); OUT_DIR gets hopper-train-vs-sim.json, the
demonstrations and both runs' metrics.
"""

from __future__ import annotations

import os

# The CLI steps run as child processes: without this the parent holds 75% of the GPU's memory
# and they start out of memory (seen on an H100).
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")

import dataclasses
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from rail_jax import checkpoint, demonstrations, envs, options, provenance, runs
from rail_jax.config import Config
from rail_jax.options import ConfigError, above, at_least, option
from rail_jax.speed import sim_steps_per_s


@dataclasses.dataclass(frozen=True)
class Args:
    out: str | None = option(None, "the results folder", required=True)
    num_envs: int = option(2048, "parallel envs of every part", check=at_least(1))
    expert_seconds: float = option(200.0, "seconds of TRPO on the true reward for the expert",
                                   check=above(0))
    iterations: int = option(20, "GAIL iterations timed (the first two excluded)",
                             check=at_least(3))
    work: str | None = option(None, "where the run directories go; none: out")


def main(out: str, num_envs: int = 2048, expert_seconds: float = 200, iterations: int = 20,
         work: str | None = None):
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    work = Path(work) if work else out
    env, length = envs.make("hopper"), envs.task("hopper").episode_length
    sim = sim_steps_per_s(env, num_envs, length, repeats=3)
    print(f"raw simulation: {sim:,.0f} steps/s at {num_envs} envs", flush=True)

    t0, expert_dir = time.time(), work / "expert"
    cfg = Config(env="hopper", reward="env", num_envs=num_envs, iterations=10_000,
                 sampler="episodes", min_total_sa=0, out=str(expert_dir),
                 checkpoint_every=5).resolved()

    class Done(Exception):
        pass

    show = runs.Progress(cfg.iterations)

    def stop_after(it, m):
        show(it, m)
        if time.time() - t0 > expert_seconds and it % cfg.checkpoint_every == 0:
            raise Done

    try:
        runs.train_one(cfg, progress_fn=stop_after)
    except Done:
        pass
    expert_iters = checkpoint.manager(expert_dir).latest_step()  # demos come from this one
    demo_path = out / "hopper-demos.npz"
    subprocess.run([sys.executable, "-m", "rail_jax.demos", f"expert={expert_dir}", "n=25",
                    f"out={demo_path}"], check=True)
    _, meta = demonstrations.load(demo_path, "hopper")

    run_dir = work / "gail"
    cmd = [sys.executable, "-m", "rail_jax.train", "env=hopper", f"num_envs={num_envs}",
           f"iterations={iterations}", f"expert={demo_path}", f"out={run_dir}"]
    subprocess.run(cmd, check=True)
    rows = [json.loads(x) for x in open(run_dir / "metrics.jsonl")]
    wall = np.array([r["train/wall_s"] for r in rows])
    valid = np.array([r["train/env_steps"] for r in rows])
    steady = rows[2:]  # iterations 3..N: compilation excluded
    dt = wall[-1] - wall[1]
    train_sps = (valid[-1] - valid[1]) / dt
    full_batch_s = num_envs * length / sim  # one iteration's worth of full-length simulation
    result = {
        "env": "hopper", "num_envs": num_envs, "episode_length": length,
        "sim_steps_per_s": sim,
        "train_steps_per_s": train_sps,
        "train_over_sim": train_sps / sim,
        "mean_episode_length": float(np.mean([r["train/episode_length"] for r in steady])),
        "full_batch_sim_seconds": full_batch_s,
        "seconds_per_iteration": float(np.mean(np.diff(wall)[1:])),
        "iterations_timed": len(steady),
        "expert": {"iterations": expert_iters, "seconds": expert_seconds,
                   "demo_return_mean": meta["expert_return_mean"],
                   "demo_return_std": meta["expert_return_std"]},
        "gail_return_first_last": [rows[0]["train/return_mean"], rows[-1]["train/return_mean"]],
        **provenance.record(" ".join(["python -m rail_jax.train"] + cmd[3:])),
        "notes": "train_steps_per_s counts the env steps trained on (those before each episode's "
                 "end) per second of whole iterations; the rollout stops once all episodes have "
                 "ended, so it simulates fewer than num_envs x 1000 steps. full_batch_sim_seconds "
                 "is what simulating num_envs x 1000 raw steps takes, for comparison with "
                 "seconds_per_iteration.",
    }
    (out / "hopper-train-vs-sim.json").write_text(json.dumps(result, indent=2))
    if work != out:
        shutil.copy(expert_dir / "metrics.jsonl", out / "expert-metrics.jsonl")
        shutil.copy(run_dir / "metrics.jsonl", out / "gail-metrics.jsonl")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    if options.wants_help(sys.argv[1:]):
        print(options.help_text("python experiments/hopper_gpu.py", Args))
        sys.exit(0)
    try:
        a = options.parse(Args, sys.argv[1:])
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    main(a.out, a.num_envs, a.expert_seconds, a.iterations, a.work)
