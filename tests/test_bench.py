"""The benchmark's pieces on a tiny batch: the record it writes, and brax's PPO through the shim."""

import json
import logging

import jax
import numpy as np

from rail_jax import bench, ppo, speed


def test_device_put_replicated_gives_one_copy_per_device():
    x = {"a": np.arange(3.0), "b": np.float32(2)}
    y = ppo.device_put_replicated(x, jax.local_devices())
    n = len(jax.local_devices())
    assert y["a"].shape == (n, 3) and y["b"].shape == (n,)
    np.testing.assert_array_equal(np.asarray(y["a"])[0], x["a"])


def test_a_pmapped_step_fed_the_shim_then_itself_compiles_once():
    """brax's epochs take device_put_replicated's arrays first and their own outputs after; with
    a mesh unlike pmap's, the second epoch compiled again and was timed as brax's speed."""
    records = []
    handler = logging.Handler()
    handler.emit = lambda r: records.append(r.getMessage())
    step = jax.pmap(lambda a: a + 1, axis_name="i")
    x = ppo.device_put_replicated(np.arange(3.0), jax.local_devices())
    logger = logging.getLogger("jax")
    logger.addHandler(handler)
    # a hit in the suite's persistent compilation cache (conftest) logs no compilation
    cache = jax.config.jax_enable_compilation_cache
    jax.config.update("jax_enable_compilation_cache", False)
    try:
        with jax.log_compiles():
            for _ in range(3):
                x = step(x)
    finally:
        logger.removeHandler(handler)
        jax.config.update("jax_enable_compilation_cache", cache)
    assert sum(m.startswith("Finished XLA compilation of jit(_fun)") for m in records) == 1


def test_brax_ppo_trains_through_the_shim():
    sps = speed.ppo_steps_per_s("reacher", num_envs=4, batch_size=8, num_minibatches=2,
                                unroll_length=5)
    assert np.isfinite(sps) and sps > 0


def test_bench_cli_writes_and_merges_records(tmp_path):
    out = tmp_path / "bench-reacher.json"
    args = ["env=reacher", "iterations=1", "sweep_members=2", "ppo=false", f"out={out}"]
    assert bench.main(args + ["num_envs=2"]) == 0
    assert bench.main(args + ["num_envs=4", "phases=false", "sweep_members=0"]) == 0
    runs = json.loads(out.read_text())["runs"]
    assert [r["num_envs"] for r in runs] == [2, 4]
    first, second = runs
    for key in ("sim_steps_per_s", "train_steps_per_s", "sweep_steps_per_s"):
        assert first[key] > 0
    assert first["sweep_members"] == 2
    assert np.isclose(first["train_over_sim"], first["train_steps_per_s"] / first["sim_steps_per_s"])
    assert set(first["phase_seconds"]) == {"rollout", "discriminator", "value", "policy", "other"}
    assert all(t > 0 for t in first["phase_seconds"].values())
    assert first["peak_memory_bytes"] > 0 and first["train_over_ppo"] is None
    assert "phase_seconds" not in second and "sweep_members" not in second
    assert first["command"].startswith("python -m rail_jax.bench env=reacher")


def test_measure_reports_each_part_as_it_ends():
    seen = []
    rec = speed.measure("reacher", 2, iterations=1, sweep_members=2, with_ppo=False,
                        with_phases=False, report=lambda r: seen.append(dict(r)))
    assert [sorted(k for k in ("sim_steps_per_s", "train_steps_per_s", "sweep_steps_per_s")
                   if r.get(k)) for r in seen] == [
        ["sim_steps_per_s"], ["sim_steps_per_s", "train_steps_per_s"],
        ["sim_steps_per_s", "sweep_steps_per_s", "train_steps_per_s"]]
    assert seen[0]["train_over_sim"] is None and seen[-1] == rec
    assert np.isclose(rec["sweep_speedup"], rec["sweep_steps_per_s"] / rec["train_steps_per_s"])


def test_bench_cli_rejects_bad_values(capsys):
    assert bench.main(["env=reacher", "num_envs=0"]) == 2
    assert bench.main(["env=reacher", "ppo=maybe"]) == 2
    assert bench.main(["env=ant"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("error:") for line in err)
