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


def test_ppo_part_times_the_first_evaluation_at_each_return_and_continues(monkeypatch, tmp_path):
    calls = []
    evals = iter([(1_000, 10.0), (2_000, 95.0), (3_000, 80.0), (4_000, 120.0), (5_000, 130.0)])

    def fake_train(task, seed, progress_fn, policy_params_fn, num_evals, num_timesteps, **kw):
        calls.append(dict(task=task, num_evals=num_evals, num_timesteps=num_timesteps))
        done = 0
        for step, ret in evals:  # brax's steps count from this command's start
            done = step - (calls[0]["num_timesteps"] - num_timesteps)
            progress_fn(done, {"eval/episode_reward": ret})

    monkeypatch.setattr(imitation.expert.ppo, "train", fake_train)
    # stopped by its clock at the first evaluation: the goal not yet reached
    r = imitation.ppo_part("hopper", target=110.0, goal_return=90.0, max_seconds=0, work=tmp_path)
    assert calls[0]["num_evals"] > 1  # brax's default evaluates only at the end
    assert (r["goal_wall_s"], r["wall_s"], r["commands"]) == (None, None, 1)
    # the same command continues, from the steps done, and stops once both returns are reached
    r = imitation.ppo_part("hopper", target=110.0, goal_return=90.0, max_seconds=None,
                           work=tmp_path)
    assert calls[1]["num_timesteps"] == calls[0]["num_timesteps"] - 1_000
    assert (r["goal_steps"], r["steps"], r["commands"]) == (2_000, 4_000, 2)
    assert [p[0] for p in r["curve"]] == [1_000, 2_000, 3_000, 4_000]
    assert r["goal_wall_s"] <= r["wall_s"] and r["cards"]
    # reached already: a third command trains nothing
    assert imitation.ppo_part("hopper", 110.0, 90.0, None, tmp_path)["curve"] == r["curve"]
    assert len(calls) == 2
