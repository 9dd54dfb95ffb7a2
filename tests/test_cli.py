import dataclasses
import importlib
import json
import subprocess
import sys

import numpy as np
import pytest

from rail_jax import demonstrations, options, runs, train
from rail_jax.config import Config
from rail_jax.options import ConfigError, at_least, option, within

COMMANDS = ["train", "sweep", "evaluate", "bench", "expert", "demos", "plot"]


@pytest.mark.parametrize("tool", COMMANDS)
def test_every_command_answers_help_with_every_key(capsys, tool):
    """Each key with its default (or "required") and a description, allowed values listed."""
    module = importlib.import_module(f"rail_jax.{tool}")
    classes = ([Config] if tool == "train" else [module.Grid, Config] if tool == "sweep"
               else [module.Args])
    assert module.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: python -m rail_jax.{tool} ")
    lines = out.splitlines()
    for cls in classes:
        for f in dataclasses.fields(cls):
            i = next(i for i, line in enumerate(lines) if line.startswith(f"  {f.name}  ("))
            assert "required" in lines[i] or "default" in lines[i]
            assert lines[i + 1].startswith("      ") and lines[i + 1].strip(), f.name
            if f.metadata.get("choices"):
                block = " ".join(lines[i + 1:i + 4])
                assert "one of: " in block, f.name


@dataclasses.dataclass(frozen=True)
class _Args:
    name: str | None = option(None, "a required name", required=True)
    count: int = option(2, "a count", check=at_least(1))
    sizes: tuple[int, ...] = option((1, 2), "sizes")
    rate: float | None = option(None, "a rate", check=within(0, 1))
    flag: bool = option(False, "a flag")
    mode: str = option("a", "a mode", choices=("a", "b"))


@pytest.mark.parametrize("argv, expected", [
    (["name=x"], _Args("x")),
    (["name=x", "count=5", "sizes=4,8,16", "rate=0.5", "flag=true", "mode=b"],
     _Args("x", 5, (4, 8, 16), 0.5, True, "b")),
    (["name=x", "rate=none", "flag=0"], _Args("x")),
])
def test_options_parse(argv, expected):
    assert options.parse(_Args, argv) == expected


@pytest.mark.parametrize("argv, message", [
    ([], "name: required (a required name)"),
    (["name=x", "count=0"], "count: must be >= 1, got 0"),
    (["name=x", "count=two"], "count: expected an integer, got 'two'"),
    (["name=x", "sizes=4,x"], "sizes: expected comma-separated integers, got '4,x'"),
    (["name=x", "rate=1"], "rate: must be in (0, 1), got 1.0"),
    (["name=x", "flag=yes"], "flag: expected true or false, got 'yes'"),
    (["name=x", "mode=c"], "mode: must be one of a, b, got 'c'"),
    (["name=x", "cont=3"], "cont: unknown key; did you mean count?"),
    (["name"], "name: expected key=value"),
])
def test_options_errors_name_their_key(argv, message):
    with pytest.raises(ConfigError) as e:
        options.parse(_Args, argv)
    assert str(e.value).startswith(message), str(e.value)


def test_options_split_takes_a_commands_own_keys():
    assert options.split(["name=x", "env=hopper", "count=3", "seed=1"], _Args) == (
        ["name=x", "count=3"], ["env=hopper", "seed=1"])


@pytest.mark.parametrize("args, key", [
    (["lamda_cvar=0.5"], "lamda_cvar: unknown key; did you mean lambda_cvar"),
    (["num_env=4"], "did you mean num_envs"),
    (["num_envs=many"], "num_envs: expected an integer"),
    (["alpha=1.0"], "alpha: must be in (0, 1)"),
    (["alpha=0"], "alpha: must be in (0, 1)"),
    (["lambda_cvar=-0.1"], "lambda_cvar: must be >= 0"),
    (["num_envs=0"], "num_envs: must be >= 1"),
    (["kl_wall=0.5"], "kl_wall: must be >= 1"),
    (["accept_ratio=1"], "accept_ratio: must be in [0, 1)"),
    (["env=ant"], "env: must be one of reacher, halfcheetah, hopper, walker2d, humanoid"),
    (["expert=/nonexistent/demos.npz"], "expert: /nonexistent/demos.npz: no such file"),
    (["nu_scale_by_lambda=maybe"], "nu_scale_by_lambda: expected true or false"),
    (["num_processes=2", "process_id=0"], "num_processes: a run over several processes needs "
     "coordinator=HOST:PORT"),
    (["coordinator=localhost:1234"], "coordinator: with HOST:PORT, give num_processes= and "
     "process_id="),
    (["coordinator=localhost:1234", "num_processes=2", "process_id=2"], "process_id: 2 is not "
     "below num_processes=2"),
])
def test_bad_settings_exit_2_and_write_nothing(tmp_path, capsys, args, key):
    out = tmp_path / "run"
    assert train.main(args + [f"out={out}"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and key in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_env_without_shipped_demonstrations(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(demonstrations, "SHIPPED", tmp_path / "experts")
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


def test_disc_lr_takes_the_tasks_preset_unless_given():
    from rail_jax.config import parse_overrides

    assert Config(env="humanoid").resolved().disc_lr == 1e-4
    assert Config(env="halfcheetah").resolved().disc_lr == 1e-4
    assert Config(env="hopper").resolved().disc_lr == 0.01  # openai/imitation's
    assert parse_overrides(["env=humanoid", "disc_lr=0.01"]).resolved().disc_lr == 0.01


def test_progress_averages_speed_after_the_first_iteration(capsys):
    """The first line shows its own rate (compile included); later ones the mean over the
    iterations since, not one iteration's swing (a checkpoint's transfer slows the next)."""
    show = runs.Progress(total=10)
    m = lambda wall, steps, sps: {"train/wall_s": wall, "train/env_steps": steps,  # noqa: E731
                                  "train/steps_per_s": sps, "train/return_mean": 1.0,
                                  "train/true_cost_cvar": -2.0, "train/nu": 0.5, "train/kl": 0.01}
    show(1, m(60.0, 1000.0, 17.0))
    show(2, m(61.0, 2000.0, 1000.0))
    show(3, m(64.0, 3000.0, 333.0))  # a slow iteration: 3 s
    first, second, third = capsys.readouterr().out.splitlines()
    assert "first iteration (compiles)" in first and "17 env steps/s" in first
    assert "1.00 s/it" in second and "ETA 0:00:08" in second and "1,000 env steps/s" in second
    assert "2.00 s/it" in third and "ETA 0:00:14" in third and " 500 env steps/s" in third
    assert third.startswith("it     3/10 | 0:01:04 |")
