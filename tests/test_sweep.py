import dataclasses
import json
import shutil
from pathlib import Path

import jax
import numpy as np

from rail_jax import learner, members, runs, sweep
from rail_jax.config import Config

CFG = Config(env="reacher", num_envs=4, segment_steps=30, iterations=2, value_steps=1).resolved()


def test_sweep_equals_separate_runs(tmp_path, reacher, reacher_demos):
    """Members that differ in λ_CVaR, seed and the discriminator's step size, each against a
    run of its own configured by disc_lr= (the step size reaching D through the config, not a
    sweep's traced leaf)."""
    demos = reacher_demos[0]
    ms = [members.Member(0.0, 0.9, 0, 0.01), members.Member(0.0, 0.9, 1, 0.001),
          members.Member(0.5, 0.9, 0, 0.001), members.Member(0.5, 0.9, 1, 0.01)]
    cfg = dataclasses.replace(CFG, out=str(tmp_path))
    summary = runs.train_sweep(cfg, ms, demos, progress=False)
    assert [r["disc_lr"] for r in summary["rows"]] == [0.01, 0.001, 0.001, 0.01]
    assert (tmp_path / "summary.png").is_file()
    assert json.loads((tmp_path / "member-01" / "config.json").read_text())["disc_lr"] == 0.001
    step = jax.jit(learner.make_train_step(CFG, reacher, demos))
    for i, m in enumerate(ms):
        alone = dataclasses.replace(CFG, lambda_cvar=m.lambda_cvar, disc_lr=m.disc_lr)
        state = learner.init_state(alone, reacher, jax.random.PRNGKey(m.seed))
        for _ in range(2):
            state, metrics = step(state)
        rows = [json.loads(x) for x in (tmp_path / f"member-{i:02d}" / "metrics.jsonl").open()]
        for key in ("train/return_mean", "train/kl", "train/nu", "train/true_cost_cvar",
                    "train/disc_loss"):
            np.testing.assert_allclose(rows[-1][key], float(metrics[key]), rtol=1e-3, atol=1e-4,
                                       err_msg=f"member {i} {key}")


def test_sweep_compiles_once(reacher, reacher_demos):
    ms = members.grid([0.0, 0.25], [0.9, 0.8], [3])
    states = members.init_states(CFG, reacher, ms)
    # A compiled executable raises when fed other types than it was compiled for, so feeding it
    # its own output proves one compilation serves every iteration (jit's _cache_size() can read
    # 0 late in a long test session, when its fast-path cache has been bypassed).
    step = jax.jit(members.make_step(CFG, reacher, reacher_demos[0]))
    step = step.lower(states).compile()
    for _ in range(2):
        states, metrics = step(states)
    assert metrics["train/nu"].shape == (4,)
    np.testing.assert_allclose(states.hp.alpha, [0.9, 0.8, 0.9, 0.8])


def test_sweep_cli_errors(capsys):
    assert sweep.main(["lambda_cvar=0,x"]) == 2
    assert capsys.readouterr().err.startswith("error: lambda_cvar: expected comma-separated numbers")
    assert sweep.main(["lambda_cvar=0,-1"]) == 2
    assert "lambda_cvar: must be >= 0" in capsys.readouterr().err
    assert sweep.main(["seeds=0"]) == 2
    assert "seeds: must be >= 1" in capsys.readouterr().err
    assert sweep.main(["disc_lr=0.01,0"]) == 2
    assert "disc_lr: must be > 0" in capsys.readouterr().err


def test_sweep_grid_crosses_disc_lr_with_the_other_settings(tmp_path):
    cfg, ms = runs.parse_sweep(["env=walker2d", "lambda_cvar=0,0.25", "disc_lr=0.01,0.0001",
                                "seeds=2", f"out={tmp_path / 'new'}"])
    assert [(m.lambda_cvar, m.disc_lr, m.seed) for m in ms] == [
        (lam, lr, s) for lam in (0.0, 0.25) for lr in (0.01, 0.0001) for s in (0, 1)]
    # without disc_lr=, every member takes the task's preset
    _, ms = runs.parse_sweep(["env=walker2d", "lambda_cvar=0", f"out={tmp_path / 'new'}"])
    assert [m.disc_lr for m in ms] == [1e-4]


def test_sweep_resumes_each_member_and_members_evaluate(tmp_path, reacher_demos, monkeypatch):
    from rail_jax import checkpoint, policies

    demos = reacher_demos[0]
    ms = members.grid([0.0, 0.25], [0.9], [0])
    whole, split = tmp_path / "whole", tmp_path / "split"
    base = dataclasses.replace(CFG, iterations=4, checkpoint_every=2)
    # a command killed just after a checkpoint must find that iteration on disk in the log
    logged_at_save = []
    save = checkpoint.save
    monkeypatch.setattr(checkpoint, "save", lambda mngr, it, state: (
        logged_at_save.append((it, [json.loads(x)["iteration"] for x in
                                    (Path(mngr.directory).parent / "metrics.jsonl").open()][-1])),
        save(mngr, it, state)))
    # a commit made while the sweep trains is not the one that trained it
    monkeypatch.setattr(runs.provenance, "commit",
                        lambda: "made-meanwhile" if logged_at_save else "at-start")
    runs.train_sweep(dataclasses.replace(base, out=str(whole)), ms, demos, progress=False)
    assert logged_at_save == [(2, 2), (2, 2), (4, 4), (4, 4)]
    segment, = json.loads((whole / "sweep.json").read_text())["segments"]
    assert (segment["commit"], segment["iterations"]) == ("at-start", "1-4")
    monkeypatch.setattr(checkpoint, "save", save)
    # out of time after iteration 1: checkpoint there, no summary
    assert runs.train_sweep(dataclasses.replace(base, out=str(split)), ms, demos, progress=False,
                     max_seconds=0) is None
    # as if a command had been killed after logging past its last checkpoint
    log = split / "member-00" / "metrics.jsonl"
    log.write_text(log.read_text() + json.dumps({"iteration": 2, "train/wall_s": 1e6}) + "\n")
    cfg, ms2 = runs.parse_sweep([f"resume={split}", "iterations=4"])
    assert ms2 == ms and cfg.iterations == 4
    # until=3: iterations 2 and 3, checkpointed at 2 (checkpoint_every) and 3 (where it stops)
    assert runs.train_sweep(cfg, ms2, demos, progress=False, until=3) is None
    assert [checkpoint.steps(split / f"member-{i:02d}") for i in range(2)] == [[1, 2, 3]] * 2
    # as if killed while saving 3: member 01 is one checkpoint ahead, so both go on from 2
    shutil.rmtree(split / "member-00" / "checkpoints" / "3")
    assert runs.train_sweep(cfg, ms2, demos, progress=False) is not None
    segments = json.loads((split / "sweep.json").read_text())["segments"]
    assert [seg["iterations"] for seg in segments] == ["1-1", "2-3", "3-4"]
    for i in range(2):
        a, b = ([json.loads(x) for x in (d / f"member-{i:02d}" / "metrics.jsonl").open()]
                for d in (whole, split))
        assert [r["iteration"] for r in b] == [1, 2, 3, 4]
        walls = [r["train/wall_s"] for r in b]
        assert walls == sorted(walls) and walls[-1] < 1e6
        np.testing.assert_allclose(a[-1]["train/return_mean"], b[-1]["train/return_mean"], rtol=1e-4)
        np.testing.assert_allclose(a[-1]["train/nu"], b[-1]["train/nu"], rtol=1e-4, atol=1e-6)
    agent = policies.load(split / "member-01")
    assert agent.config.lambda_cvar == 0.25
    assert policies.returns(agent, 2, jax.random.PRNGKey(0), True).shape == (2,)
