"""experiments/eval_pack.py: a pack evaluates exactly as the work directory it came from, holds
none of what training needs beyond the policy, and cannot be trained from; packs of a window's
checkpoints made apart (experiments/pack_work.sh) unpack into one that evaluates the same."""

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest
from experiment_scripts import load

from rail_jax import checkpoint, members, policies, sweep
from rail_jax.config import Config, ConfigError
from rail_jax.demos import SHIPPED
from rail_jax.demos import for_config as load_demos

eval_pack, reproduce = load("eval_pack"), load("reproduce")


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    work = tmp_path_factory.mktemp("trained") / "work"
    cfg = Config(env="reacher", num_envs=4, segment_steps=10, iterations=3, value_steps=1, checkpoint_every=1,
                 out=str(work)).resolved()
    assert sweep.run(cfg, members.grid([0.0, 0.25], [0.9], [0]), load_demos(cfg), progress=False)
    return work


def _returns(work):
    cfg, ms = sweep.parse([f"resume={work}"])
    got, = reproduce.returns(cfg, ms, work, [4], SHIPPED / "reacher", last=2)
    return got


def test_pack_rolls_out_as_the_original_and_refuses_training(work, tmp_path):
    out = tmp_path / "pack"
    assert eval_pack.main([f"work={work}", "steps=2,3", f"out={out}"]) == 0
    with pytest.raises(ConfigError, match="exists"):
        eval_pack.main([f"work={work}", "steps=2,3", f"out={out}"])
    with pytest.raises(ConfigError, match=r"no checkpoint of iterations \[4\]"):
        eval_pack.main([f"work={work}", "steps=3,4", f"out={tmp_path / 'other'}"])
    assert eval_pack.main([f"work={work}", f"out={tmp_path / 'other'}"]) == 2  # usage
    assert json.loads((out / sweep.EVAL_ONLY).read_text())["steps"] == [2, 3]

    for i in range(2):
        member, packed = work / f"member-{i:02d}", out / f"member-{i:02d}"
        assert checkpoint.steps(packed) == [2, 3]
        for s in (2, 3):
            a, b = policies.load(member, s).params, policies.load(packed, s).params
            for f in ("policy", "norm", "nu", "hp"):
                jax.tree.map(np.testing.assert_array_equal, getattr(a, f), getattr(b, f))
            for f in eval_pack.ZEROED:
                assert all(not np.any(x) for x in jax.tree.leaves(getattr(b, f)))
                assert any(np.any(x) for x in jax.tree.leaves(getattr(a, f)))

    # the evaluation's returns, over both checkpoints of each member, are the original's
    want, got = _returns(work), _returns(out)
    for agent in ("gail", "rail"):
        np.testing.assert_array_equal(want[agent][0], got[agent][0])

    # a pack at its last iteration resumes to nothing (the evaluation's path); training refuses
    cfg_p, ms_p = sweep.parse([f"resume={out}"])
    assert sweep.run(cfg_p, ms_p, load_demos(cfg_p), progress=False)
    more, ms_more = sweep.parse([f"resume={out}", "iterations=4"])
    with pytest.raises(ConfigError, match="evaluation pack"):
        sweep.run(more, ms_more, load_demos(more), progress=False)


def test_packs_made_apart_unpack_into_one(work, tmp_path):
    """A window's first checkpoint packed on its own (on the CPU, from the parts a device call
    carries) and the rest packed after the window's call unpack, in that order, into a
    directory that evaluates as the original, with the later pack's logs."""
    script = Path(__file__).parents[1] / "experiments" / "pack_work.sh"
    env = {**os.environ, "PYTHON": sys.executable}
    for steps, prefix in (("2", "0-first"), ("3", "rest")):
        subprocess.run(["bash", str(script), "work", steps, str(tmp_path / prefix)], cwd=work.parent,
                       env=env, check=True)
    there = tmp_path / "there"
    there.mkdir()
    for prefix in ("0-first", "rest"):
        subprocess.run(f"cat {tmp_path / prefix}.tgz.* | tar xz", shell=True, cwd=there, check=True)
    merged = there / "work"
    for i in range(2):
        m = f"member-{i:02d}"
        assert checkpoint.steps(merged / m) == [2, 3]
        assert (merged / m / "metrics.jsonl").read_text() == (work / m / "metrics.jsonl").read_text()
    assert (merged / "sweep.json").read_text() == (work / "sweep.json").read_text()
    want, got = _returns(work), _returns(merged)
    for agent in ("gail", "rail"):
        np.testing.assert_array_equal(want[agent][0], got[agent][0])
