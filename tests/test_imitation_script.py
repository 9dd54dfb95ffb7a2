"""experiments/imitation.py (issue 73's results) at toy scale: each part keeps what it made, so
a later command evaluates what an earlier one trained."""

import json

import numpy as np
import pytest
from experiment_scripts import load

from rail_jax import policies

imitation = load("imitation")


def test_members_keep_their_policies_and_a_later_command_evaluates_them(tmp_path, capsys):
    # reproduce's toy sweep (GAIL and RAIL, seed 0), so the two tests share one program
    argv = ["env=reacher", "seeds=1", "episodes=4", "num_envs=4", "segment_steps=50",
            "iterations=2", f"out={tmp_path}"]
    # stopped by its clock after iteration 1, the sweep stays in work=; the same command again
    # continues it to the end, with the first command's curve
    work = [f"work={tmp_path / 'work'}", "max_seconds=0", "parts=members"]
    assert imitation.main(argv + work) == 0
    cut = json.loads((tmp_path / "reacher.json").read_text())
    assert [m["iterations"] for m in cut["members"]] == [1, 1]
    assert imitation.main(["env=reacher", "seeds=2", *argv[2:], *work]) == 2
    assert "holds another sweep" in capsys.readouterr().err
    assert imitation.main(argv + work) == 0
    first = json.loads((tmp_path / "reacher.json").read_text())
    assert [m["curve"][0] for m in first["members"]] == [m["curve"][0] for m in cut["members"]]
    assert [(m["algorithm"], m["seed"], m["mean_return"]) for m in first["members"]] == [
        ("gail", 0, None), ("rail", 0, None)]
    assert [m["iterations"] for m in first["members"]] == [2, 2]
    # the shipped expert's return over its 2,048 evaluation episodes, not the demonstrations'
    assert first["expert_return"] == pytest.approx(-3.887, abs=1e-3)
    assert "2048" in first["expert_return_of"]
    for alg in ("gail", "rail"):
        assert policies.load(tmp_path / "reacher" / alg).config.lambda_cvar == (
            0.0 if alg == "gail" else 0.25)
    assert imitation.main(["env=reacher", "parts=evaluate", "episodes=4", f"out={tmp_path}"]) == 0
    later = json.loads((tmp_path / "reacher.json").read_text())
    for a, b in zip(first["members"], later["members"], strict=True):
        assert np.isfinite(b["mean_return"]) and b["ci95"] > 0
        assert b["curve"] == a["curve"]
    assert later["command"] == first["command"]
    assert [c["command"].split()[-2:] for c in later["later_commands"]] == [
        ["episodes=4", f"out={tmp_path}"]]
    assert (tmp_path / "reacher.png").stat().st_size > 0


def test_evaluate_alone_needs_the_members_results(tmp_path, capsys):
    assert imitation.main(["env=reacher", "parts=evaluate", f"out={tmp_path}"]) == 2
    assert "parts=members trains its members" in capsys.readouterr().err
    assert not (tmp_path / "reacher.json").exists()


def test_ppo_part_times_the_first_evaluation_at_each_return(monkeypatch):
    seen = {}

    def fake_train(task, progress_fn, **overrides):
        seen.update(overrides, task=task)
        for step, ret in [(0, 10.0), (100, 95.0), (200, 80.0), (300, 120.0)]:
            progress_fn(step, {"eval/episode_reward": ret})

    monkeypatch.setattr(imitation.ppo, "train", fake_train)
    r = imitation.ppo_part("hopper", target=110.0, goal_return=90.0, max_seconds=10)
    # several evaluations, or the only one is at the end; the steps bounded by max_seconds
    assert seen["task"] == "hopper" and seen["num_evals"] > 1
    assert seen["num_timesteps"] == 4_000_000
    assert (r["goal_steps"], r["steps"]) == (100, 300)
    assert r["goal_wall_s"] <= r["wall_s"] and [p[0] for p in r["curve"]] == [0, 100, 200, 300]
    seen.clear()
    never = imitation.ppo_part("hopper", target=1e9, goal_return=1e9, max_seconds=None)
    assert never["wall_s"] is None and never["goal_wall_s"] is None
    assert "num_timesteps" not in seen  # the published budget
