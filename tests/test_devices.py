"""Sweeps and single runs spread over several devices: four CPU devices forced in a subprocess
(the rest of the suite keeps one), against the same sweep or run on one device."""

import json
import os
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


def _equal_logs(a_rows: list[dict], b_rows: list[dict]) -> None:
    for a, b, rtol in zip(a_rows, b_rows, (1e-4, 1e-2), strict=True):
        for k, v in a.items():
            if k not in ("train/wall_s", "train/steps_per_s"):
                np.testing.assert_allclose(b[k], v, rtol=rtol, atol=1e-4, err_msg=k)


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
one, pad1 = members.spread(S(jnp.zeros(6, jnp.int32), jnp.zeros((6, 3))), devices=1)
assert pad1 == 0 and len(one.x.sharding.device_set) == 1
"""


def test_spread_splits_the_members_over_the_devices_padding_with_the_last():
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4"}
    p = subprocess.run([sys.executable, "-c", SPREAD], env=env, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
