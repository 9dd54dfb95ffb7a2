"""Sweeps and single runs spread over several devices: four CPU devices forced in a subprocess
(the rest of the suite keeps one), against the same sweep or run on one device."""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np

from rail_jax import policies

SCRIPT = """
import sys
from rail_jax import sweep
import jax
assert len(jax.devices()) == 4, jax.devices()
sys.exit(sweep.main(sys.argv[1:]))
"""
TRAIN = SCRIPT.replace("sweep", "train")
TINY = ["env=reacher", "num_envs=4", "segment_steps=25", "value_steps=1", "iterations=2",
        "checkpoint_every=1", "tensorboard=false"]


def _sweep(out: Path, *args, script=SCRIPT) -> subprocess.CompletedProcess:
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4"}
    return subprocess.run([sys.executable, "-c", script, *TINY, *args, f"out={out}"], env=env,
                          capture_output=True, text=True, timeout=900)


# `python -m rail_jax.MODULE ARGS` for one process of two. On the CPU jax keys a program's
# persistent-cache entry by a topology fingerprint that differs between the processes, and only
# process 0 writes entries, so process 1 would compile every program cold at every launch (about
# 20 s a launch here). Keyed by the device kinds instead (jax's own fallback where a backend
# has no fingerprint), process 1 reads the entries process 0 wrote: the same program, so no
# assertion depends on it.
TWO = """
import runpy, sys
import jax._src.cache_key as cache_key
cache_key._hash_accelerator_config = cache_key._hash_devices
sys.argv = ["rail_jax." + sys.argv[1], *sys.argv[2:]]
runpy.run_module(sys.argv[0], run_name="__main__", alter_sys=True)
"""


def _two_processes(out: Path, module: str, *args) -> list[subprocess.CompletedProcess]:
    """`python -m rail_jax.MODULE` as two processes of one program (jax.distributed on
    localhost, one CPU device each, gloo collectives)."""
    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    procs = [subprocess.Popen([sys.executable, "-c", TWO, module, *TINY, *args,
                               f"out={out}", f"coordinator=localhost:{port}", "num_processes=2",
                               f"process_id={i}"], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for i in range(2)]
    done = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=900)
        done.append(subprocess.CompletedProcess(p.args, p.returncode, stdout, stderr))
    return done


def _equal_logs(a_rows: list[dict], b_rows: list[dict], rtols=(1e-4, 1e-2)) -> None:
    """Equal up to float sums: every figure of the first iteration to 1e-4 relative, of the
    second to 1e-2, but its KL to 5e-2: that is the line search's landing point, the most
    sensitive figure (a 2.5e-5 difference in the first step's KL becomes 3.2e-2 in the
    second's for one seed of the two-process sweep, where its surrogate gain differs by
    7.5e-3 and every other figure by less than 1e-3)."""
    for a, b, rtol in zip(a_rows, b_rows, rtols, strict=True):
        for k, v in a.items():
            if k not in ("train/wall_s", "train/steps_per_s"):
                tol = 5e-2 if k == "train/kl" and rtol > 1e-4 else rtol
                np.testing.assert_allclose(b[k], v, rtol=tol, atol=1e-4, err_msg=k)


def _logs(out: Path, n: int) -> list[list[dict]]:
    return [[json.loads(x) for x in (out / f"member-{i:02d}" / "metrics.jsonl").read_text().splitlines()]
            for i in range(n)]


def test_a_sweep_over_four_devices_equals_one_device(tmp_path):
    """Every logged figure but the timings, equal up to float sums: the members never exchange
    data (the rollout's stop test, a psum over members, decides nothing with fixed-length
    segments), but XLA compiles each device's share of the program apart and may sum in
    another order. The first iteration's figures agree to 2e-5 relative (the KL, the most
    sensitive); CG and the line search carry the rounding into the policy, so the second's
    KL and surrogate gain differ by up to 7.5e-3 relative, as in test_segments' comparison."""
    # six members: four devices take two slots each, the last two padding
    grid, n = ["lambda_cvar=0,0.25", "seeds=3"], 6
    one, four = _sweep(tmp_path / "one", *grid, "devices=1"), _sweep(tmp_path / "four", *grid)
    assert one.returncode == 0, one.stderr
    assert four.returncode == 0, four.stderr
    assert f"{n} members over 8 slots on 4 devices: 2 padding, dropped" in four.stdout
    for a_member, b_member in zip(_logs(tmp_path / "one", n), _logs(tmp_path / "four", n), strict=True):
        _equal_logs(a_member, b_member)
    assert not (tmp_path / "four" / f"member-{n:02d}").exists()
    # the same sweep as one program of two processes, three members each: equal too, and
    # written once, by process 0
    two = _two_processes(tmp_path / "two", "sweep", *grid)
    assert [p.returncode for p in two] == [0, 0], two[0].stderr + two[1].stderr
    assert "results in" in two[0].stdout and "it " not in two[1].stdout
    for a_member, b_member in zip(_logs(tmp_path / "one", n), _logs(tmp_path / "two", n), strict=True):
        _equal_logs(a_member, b_member)
    rec = json.loads((tmp_path / "two" / "member-00" / "config.json").read_text())
    assert (rec["devices"], rec["processes"]) == (2, 2)


def test_a_run_over_four_devices_equals_one_device_and_its_checkpoints_move(tmp_path):
    """8 envs split 2 a device: the batch's sums (gradients, statistics, Fisher-vector products,
    CVaR figures) become all-reduces, equal to one device's up to the order of float sums (the
    same tolerances as the sweep's). A checkpoint of the split run restores on one device (this
    process), and a one-device run resumes split over four."""
    rows = lambda d: [json.loads(x) for x in (d / "metrics.jsonl").read_text().splitlines()]  # noqa: E731
    one = _sweep(tmp_path / "one", "num_envs=8", "devices=1", script=TRAIN)
    four = _sweep(tmp_path / "four", "num_envs=8", script=TRAIN)
    assert one.returncode == 0, one.stderr
    assert four.returncode == 0, four.stderr
    _equal_logs(rows(tmp_path / "one"), rows(tmp_path / "four"))
    a, b = policies.load(tmp_path / "one"), policies.load(tmp_path / "four")
    assert len(jax.tree.leaves(b.params)[0].devices()) == 1
    for x, y in zip(jax.tree.leaves(a.params.policy), jax.tree.leaves(b.params.policy), strict=True):
        np.testing.assert_allclose(y, x, rtol=1e-2, atol=1e-4)
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4"}
    more = subprocess.run([sys.executable, "-c", TRAIN, f"resume={tmp_path / 'one'}", "iterations=3"],
                          env=env, capture_output=True, text=True, timeout=900)
    assert more.returncode == 0, more.stderr
    assert [r["iteration"] for r in rows(tmp_path / "one")] == [1, 2, 3]
    # two processes of one program, 4 envs each: equal to one device as well; its checkpoint
    # (process 0's, gathered) restores in this one process
    two = _two_processes(tmp_path / "two", "train", "num_envs=8")
    assert [p.returncode for p in two] == [0, 0], two[0].stderr + two[1].stderr
    assert "it " not in two[1].stdout and "results in" not in two[1].stdout
    _equal_logs(rows(tmp_path / "one")[:2], rows(tmp_path / "two"))
    rec = json.loads((tmp_path / "two" / "config.json").read_text())
    assert (rec["devices"], rec["processes"], rec["coordinator"] is not None) == (2, 2, True)
    c = policies.load(tmp_path / "two")
    assert c.config.coordinator is None and c.config.devices is None  # placement is not kept
    for x, y in zip(jax.tree.leaves(a.params.policy), jax.tree.leaves(c.params.policy), strict=True):
        np.testing.assert_allclose(y, x, rtol=1e-2, atol=1e-4)
    # and resumes as two processes from that checkpoint, as the one-device run did over four
    again = _two_processes(tmp_path / "two", "train", "num_envs=8", f"resume={tmp_path / 'two'}",
                           "iterations=3")
    assert [p.returncode for p in again] == [0, 0], again[0].stderr + again[1].stderr
    assert [r["iteration"] for r in rows(tmp_path / "two")] == [1, 2, 3]
    _equal_logs(rows(tmp_path / "one")[2:], rows(tmp_path / "two")[2:], rtols=(1e-2,))
    bad = _sweep(tmp_path / "odd", "num_envs=6", script=TRAIN)
    assert bad.returncode == 2 and "num_envs=6 does not split evenly over 4 devices" in bad.stderr
    assert not (tmp_path / "odd").exists()


SPREAD = """
from typing import NamedTuple
import jax, jax.numpy as jnp, numpy as np
from rail_jax import members

class S(NamedTuple):
    iteration: jax.Array
    x: jax.Array

s, pad = members.spread(S(jnp.zeros(6, jnp.int32), jnp.arange(18.0).reshape(6, 3)))
assert pad == 2 and s.x.shape == (8, 3), (pad, s.x.shape)
assert len(s.x.sharding.device_set) == 4
assert [len(sh.data) for sh in s.x.addressable_shards] == [2, 2, 2, 2]
np.testing.assert_array_equal(np.asarray(s.x)[6:], np.asarray(s.x)[[5, 5]])
# eight members, two a device: no padding (the six's program, whose members the sweep test
# finds equal to their one-device twins)
even, pad8 = members.spread(S(jnp.zeros(8, jnp.int32), jnp.arange(24.0).reshape(8, 3)))
assert pad8 == 0 and even.x.shape == (8, 3) and len(even.x.sharding.device_set) == 4
assert [len(sh.data) for sh in even.x.addressable_shards] == [2, 2, 2, 2]
np.testing.assert_array_equal(np.asarray(even.x), np.arange(24.0).reshape(8, 3))
one, pad1 = members.spread(S(jnp.zeros(6, jnp.int32), jnp.zeros((6, 3))), devices=1)
assert pad1 == 0 and len(one.x.sharding.device_set) == 1
"""


def test_spread_splits_the_members_over_the_devices_padding_with_the_last():
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4"}
    p = subprocess.run([sys.executable, "-c", SPREAD], env=env, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr


SCALING = """
import jax, json
from rail_jax import envs, speed
from rail_jax.config import Config
assert len(jax.devices()) == 2
cfg = Config(env="reacher", num_envs=2, segment_steps=5, value_steps=1, lambda_cvar=0.25).resolved()
env = envs.make("reacher")
rows = speed.scaling(cfg, env, speed.stand_in_demos(cfg, env), 1, 3, 2 * 5)
print(json.dumps(rows))
"""


def test_the_bench_scaling_record_times_a_run_and_a_sweep_on_each_device_count():
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    p = subprocess.run([sys.executable, "-c", SCALING], env=env, capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr
    rows = json.loads(p.stdout.strip().splitlines()[-1])
    assert [r["devices"] for r in rows] == [1, 2]
    assert [r["sweep_padding"] for r in rows] == [0, 1]  # 3 members over 2 devices
    for r in rows:
        assert r["run_steps_per_s"] > 0 and r["sweep_steps_per_s"] > 0
        assert np.isclose(r["sweep_member_iterations_per_s"], r["sweep_steps_per_s"] / 10)
    assert rows[0]["run_speedup"] == 1.0 and rows[0]["sweep_speedup"] == 1.0
    assert np.isclose(rows[1]["run_speedup"], rows[1]["run_steps_per_s"] / rows[0]["run_steps_per_s"])


def test_device_counts_double_up_to_the_visible_count():
    from rail_jax.speed import device_counts

    assert device_counts(1) == [1]
    assert device_counts(4) == [1, 2, 4]
    assert device_counts(6) == [1, 2, 4, 6]
    assert device_counts(8) == [1, 2, 4, 8]
