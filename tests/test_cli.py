import json
import subprocess
import sys

import numpy as np
import pytest

from rail_jax import demos, train


def test_help_lists_every_key(capsys):
    assert train.main(["--help"]) == 0
    out = capsys.readouterr().out
    for key in ("env", "lambda_cvar", "alpha", "nu_lr", "seed", "num_envs", "iterations",
                "expert", "out", "resume"):
        assert f"  {key} " in out


@pytest.mark.parametrize("args, key", [
    (["lamda_cvar=0.5"], "lamda_cvar: unknown key; did you mean lambda_cvar"),
    (["num_env=4"], "did you mean num_envs"),
    (["num_envs=many"], "num_envs: expected int"),
    (["alpha=1.0"], "alpha: must be in (0, 1)"),
    (["alpha=0"], "alpha: must be in (0, 1)"),
    (["lambda_cvar=-0.1"], "lambda_cvar: must be >= 0"),
    (["num_envs=0"], "num_envs: must be >= 1"),
    (["env=ant"], "env: must be one of reacher, halfcheetah, hopper, walker2d, humanoid"),
    (["expert=/nonexistent/demos.npz"], "expert: /nonexistent/demos.npz: no such file"),
    (["nu_scale_by_lambda=maybe"], "nu_scale_by_lambda: expected bool"),
])
def test_bad_settings_exit_2_and_write_nothing(tmp_path, capsys, args, key):
    out = tmp_path / "run"
    assert train.main(args + [f"out={out}"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and key in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_env_without_shipped_demonstrations(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(demos, "SHIPPED", tmp_path / "experts")
    assert train.main(["env=hopper", f"out={tmp_path / 'run'}"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: expert: no demonstrations shipped for hopper; pass expert=")
    assert not (tmp_path / "run").exists()


def test_unreadable_expert_file(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"\x00garbage")
    assert train.main([f"expert={bad}", f"out={tmp_path / 'run'}"]) == 2
    assert capsys.readouterr().err.startswith(f"error: expert: {bad}: not a readable .npz")


def test_process_exit_code_and_no_traceback(tmp_path):
    p = subprocess.run([sys.executable, "-m", "rail_jax.train", "alpha=2", f"out={tmp_path}/r"],
                       capture_output=True, text=True)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines()[-1] == "error: alpha: must be in (0, 1), got 2.0"
    assert "Traceback" not in p.stderr


def test_end_to_end_and_resume(tmp_path):
    out = tmp_path / "run"
    common = ["env=reacher", "num_envs=4", "segment_steps=30", "value_steps=1", f"out={out}",
              "checkpoint_every=1"]
    assert train.main(common + ["iterations=2"]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["lambda_cvar"] == 0.25 and cfg["iterations"] == 2  # Table 1 preset, resolved
    lines = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert [x["iteration"] for x in lines] == [1, 2]
    for key in ("train/return_mean", "train/gail_cost_mean", "train/true_cost_var",
                "train/true_cost_cvar", "train/nu", "train/kl", "train/entropy",
                "train/disc_accuracy", "train/env_steps", "train/wall_s"):
        assert np.isfinite(lines[-1][key])
    assert (out / "checkpoints" / "2").is_dir()

    assert train.main([f"resume={out}", "iterations=3"]) == 0
    lines = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert [x["iteration"] for x in lines] == [1, 2, 3]
    assert lines[2]["train/env_steps"] > lines[1]["train/env_steps"]
    # wall time counts on across segments: iteration 3 adds only its own time to iteration 2's
    own = (lines[2]["train/env_steps"] - lines[1]["train/env_steps"]) / lines[2]["train/steps_per_s"]
    assert lines[2]["train/wall_s"] - lines[1]["train/wall_s"] == pytest.approx(own, abs=0.05)
