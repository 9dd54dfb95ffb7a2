"""experiments/catch_up.py: members left without a common checkpoint train again to the
leaders' iteration, as they would have in the whole sweep."""

import json
import shutil

import numpy as np
from experiment_scripts import load

from rail_jax import checkpoint, members, sweep
from rail_jax.config import Config
from rail_jax.demos import for_config as load_demos

catch_up = load("catch_up")


def test_lagging_members_train_to_the_leaders_iteration(tmp_path):
    cfg = Config(env="reacher", num_envs=4, segment_steps=10, iterations=4, value_steps=1, checkpoint_every=1,
                 out=str(tmp_path)).resolved()
    ms = members.grid([0.0, 0.25], [0.9], [0])
    assert sweep.run(cfg, ms, load_demos(cfg), progress=False, until=3) is None
    assert catch_up.lagging(tmp_path) == ([], 3)
    assert catch_up.main([f"work={tmp_path}"]) == 0  # nothing to do
    whole = [json.loads(x) for x in (tmp_path / "member-00" / "metrics.jsonl").open()]
    # as parts keeping each member's latest after a kill mid-save: member 00 saved only 1
    for i, gone in ((0, (2, 3)), (1, (1, 2))):
        for s in gone:
            shutil.rmtree(tmp_path / f"member-{i:02d}" / "checkpoints" / str(s))
    assert catch_up.lagging(tmp_path) == ([0], 3)
    assert catch_up.main([f"work={tmp_path}"]) == 0
    assert [checkpoint.steps(tmp_path / f"member-{i:02d}") for i in range(2)] == [[1, 2, 3], [3]]
    again = [json.loads(x) for x in (tmp_path / "member-00" / "metrics.jsonl").open()]
    assert [r["iteration"] for r in again] == [1, 2, 3]
    for k in ("train/return_mean", "train/nu", "train/disc_loss"):
        np.testing.assert_allclose([r[k] for r in again], [r[k] for r in whole], rtol=1e-4, atol=1e-6)
    segments = json.loads((tmp_path / "sweep.json").read_text())["segments"]
    assert [(s["iterations"], s.get("members")) for s in segments] == [("1-3", None), ("2-3", [0])]
    assert json.loads((tmp_path / "member-00" / "config.json").read_text())["out"] == str(tmp_path)
    assert not (tmp_path / "catch-up").exists()
    # and the sweep goes on from there
    resumed, ms2 = sweep.parse([f"resume={tmp_path}"])
    assert sweep.run(resumed, ms2, load_demos(resumed), progress=False)
    assert [checkpoint.steps(tmp_path / f"member-{i:02d}")[-1] for i in range(2)] == [4, 4]
