"""No run loses data: run directories are not clobbered, resumes validate before they write,
interrupts end cleanly, a damaged checkpoint costs one checkpoint, non-finite values stop a run."""

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from rail_jax import checkpoint, demonstrations, demos, envs, learner, rundir, sweep, train
from rail_jax.config import from_dict

TINY = ["env=reacher", "num_envs=4", "segment_steps=25", "value_steps=1", "checkpoint_every=1"]


def digest(path: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(p for p in path.rglob("*") if p.is_file()):
        h.update(str(f.relative_to(path)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def done_run(tmp_path_factory):
    """A Reacher run of 3 iterations, checkpointed at each."""
    out = tmp_path_factory.mktemp("runs") / "done"
    assert train.main(TINY + ["iterations=3", f"out={out}"]) == 0
    return out


def _copy(src: Path, dst: Path) -> Path:
    subprocess.run(["cp", "-a", str(src), str(dst)], check=True)
    return dst


def _error(capsys):
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


def test_out_of_an_existing_run_is_refused_and_left_alone(done_run, tmp_path, capsys):
    run = _copy(done_run, tmp_path / "run")
    before = digest(run)
    assert train.main(TINY + ["iterations=1", "seed=1", f"out={run}"]) == 2
    err = _error(capsys)
    assert err.startswith(f"error: out: {run} already holds a run; resume={run} continues it, "
                          "overwrite=true replaces it")
    assert digest(run) == before


def test_overwrite_replaces_the_run_whole(done_run, tmp_path):
    run = _copy(done_run, tmp_path / "run")
    assert train.main(TINY + ["iterations=1", "seed=1", "overwrite=true", f"out={run}"]) == 0
    assert checkpoint.steps(run) == [1], "no checkpoint of the old run is left beside the new"
    assert len((run / "metrics.jsonl").read_text().splitlines()) == 1
    assert json.loads((run / "config.json").read_text())["seed"] == 1


@pytest.mark.parametrize("where", ["file", "proc"])
def test_an_out_that_cannot_be_a_run_directory(tmp_path, capsys, where):
    out = tmp_path / "a-file" if where == "file" else Path("/proc/rail-jax-test")
    if where == "file":
        out.write_text("x")
    assert train.main(TINY + ["iterations=1", f"out={out}"]) == 2
    err = _error(capsys)
    assert err.startswith("error: out: ") and str(out) in err
    assert where == "proc" or out.read_text() == "x"


@pytest.mark.parametrize("args, message", [
    (["env=hopper"], "env: {run} was trained with env=reacher; a resumed run keeps it"),
    (["num_envs=8"], "num_envs: {run} was trained with num_envs=4"),
    (["iterations=3"], "iterations: {run} has done 3 iterations; resume with iterations above"),
    (["iterations=2"], "iterations: {run} has done 3 iterations"),
])
def test_a_resume_that_cannot_go_on_writes_nothing(done_run, tmp_path, capsys, args, message):
    run = _copy(done_run, tmp_path / "run")
    before = digest(run)
    assert train.main([f"resume={run}", *args]) == 2
    err = _error(capsys)
    assert err.startswith("error: " + message.format(run=run)), err
    assert len(err.strip().splitlines()) == 1
    assert digest(run) == before
    assert from_dict(json.loads((run / "config.json").read_text())).iterations == 3


def _state(run: Path, step=None):
    cfg = from_dict(json.loads((run / "config.json").read_text()))
    env = envs.make(cfg.env)
    like = jax.eval_shape(lambda: learner.init_state(cfg, env, jax.random.PRNGKey(0)))
    return checkpoint.restore(run, like, step)


def test_a_damaged_newest_checkpoint_falls_back_to_the_one_before(done_run, tmp_path, capsys):
    run = _copy(done_run, tmp_path / "run")
    for f in (run / "checkpoints" / "3").rglob("*"):
        if f.is_file():
            f.write_bytes(f.read_bytes()[: len(f.read_bytes()) // 2])
    assert train.main([f"resume={run}", "iterations=4"]) == 0
    err = _error(capsys)
    assert f"warning: checkpoint 3 of {run} does not restore" in err
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1, 2, 3, 4]
    # from checkpoint 2, the same iterations 3 and 4 as a run resumed from it undamaged
    ref = _copy(done_run, tmp_path / "ref")
    checkpoint.delete_after(ref, 2)
    assert train.main([f"resume={ref}", "iterations=4"]) == 0
    for x, y in zip(jax.tree.leaves(_state(run)), jax.tree.leaves(_state(ref)), strict=True):
        np.testing.assert_array_equal(x, y)


def test_no_checkpoint_that_restores_is_an_error(done_run, tmp_path, capsys):
    run = _copy(done_run, tmp_path / "run")
    for f in (run / "checkpoints").rglob("*"):
        if f.is_file() and f.stat().st_size > 0:
            f.write_bytes(b"\0")
    assert train.main([f"resume={run}", "iterations=4"]) == 2
    assert "error: resume: " in _error(capsys)


def test_non_finite_values_stop_the_run_at_the_last_finite_checkpoint(tmp_path, capsys):
    """A value learning rate of 1e30 sends the critic's parameters past float32 at once."""
    run = tmp_path / "run"
    code = train.main(TINY + ["iterations=5", "checkpoint_every=50", "value_lr=1e30",
                              f"out={run}"])
    assert code == rundir.EXIT_NONFINITE
    err = _error(capsys).strip().splitlines()[-1]
    assert err.startswith("error: train/") and " is not finite at iteration " in err, err
    stopped = int(err.split(" is not finite at iteration ")[1].split(";")[0])
    assert stopped <= 3
    # the iteration before is saved, finite; the bad one is not
    assert checkpoint.steps(run) == [stopped - 1]
    state = _state(run)
    assert all(np.isfinite(x).all() for x in jax.tree.leaves((state.policy, state.value)))


def _wait_for(path: Path, lines: int, p: subprocess.Popen):
    deadline = time.time() + 300
    while not (path.is_file() and path.read_text().count("\n") >= lines) and time.time() < deadline:
        assert p.poll() is None, p.communicate()
        time.sleep(0.5)


# train and sweep share the loop and its signal handling: each signal once, each tool once
@pytest.mark.parametrize("tool, sig, code", [("train", signal.SIGINT, 130),
                                             ("sweep", signal.SIGTERM, 143)])
def test_a_signal_stops_after_the_iteration_with_a_checkpoint(tmp_path, sig, code, tool):
    run = tmp_path / "run"
    grid = ["lambda_cvar=0,0.25"] if tool == "sweep" else []
    p = subprocess.Popen([sys.executable, "-m", f"rail_jax.{tool}", *TINY, *grid, "iterations=1000",
                          "checkpoint_every=1000", f"out={run}"], stderr=subprocess.PIPE,
                         stdout=subprocess.DEVNULL, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    member = run / "member-00" if tool == "sweep" else run
    log = member / "metrics.jsonl"
    _wait_for(log, 2, p)
    p.send_signal(sig)
    _, err = p.communicate(timeout=300)
    assert p.returncode == code, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("interrupted at iteration ") and last.endswith(
        f"; continue with: python -m rail_jax.{tool} resume={run}")
    n = int(last.split()[3].rstrip(";"))
    assert checkpoint.steps(member) == [n]
    assert len(log.read_text().splitlines()) == n
    import importlib

    assert importlib.import_module(f"rail_jax.{tool}").main([f"resume={run}", f"iterations={n + 1}"]) == 0


def test_evaluate_stops_on_a_signal_without_a_traceback_or_a_report(done_run, tmp_path):
    out = tmp_path / "report.json"
    p = subprocess.Popen([sys.executable, "-m", "rail_jax.evaluate", f"run={done_run}",
                          "episodes=200000", f"out={out}"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    assert p.stdout.readline().startswith("rolling out 200000 episodes")
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 143 and "Traceback" not in err, err
    assert err.strip().splitlines()[-1] == "interrupted: nothing written"
    assert not out.exists()


def test_sweep_refuses_an_existing_run_and_a_resume_with_nothing_to_do(tmp_path, capsys):

    run = tmp_path / "sweep"
    assert sweep.main(TINY + ["lambda_cvar=0,0.25", "iterations=2", f"out={run}"]) == 0
    before = digest(run)
    assert sweep.main(TINY + ["lambda_cvar=0", "iterations=1", f"out={run}"]) == 2
    assert _error(capsys).startswith(f"error: out: {run} already holds a run; resume={run} "
                                     "continues it, overwrite=true replaces it")
    assert sweep.main([f"resume={run}"]) == 2
    assert _error(capsys).startswith(f"error: iterations: {run} has done 2 iterations")
    assert sweep.main([f"resume={run}", "env=hopper"]) == 2
    assert "env: " in _error(capsys)
    assert sweep.main([f"resume={run}", "seeds=3"]) == 2
    assert _error(capsys).startswith("error: seeds: a resumed sweep keeps its members")
    assert digest(run) == before
    assert sweep.main(TINY + ["lambda_cvar=0", "iterations=1", "overwrite=true", f"out={run}"]) == 0
    assert sorted(p.name for p in run.glob("member-*")) == ["member-00"]


def test_demos_never_overwrite_a_file_unasked(tmp_path, capsys):

    shipped = demonstrations.SHIPPED / "reacher" / "demos.npz"
    before = hashlib.sha256(shipped.read_bytes()).hexdigest()
    expert = str(demonstrations.SHIPPED / "reacher")
    assert demos.main([f"expert={expert}", "n=2"]) == 2
    assert _error(capsys).startswith("error: out: required")
    existing = tmp_path / "d.npz"
    existing.write_bytes(b"keep")
    assert demos.main([f"expert={expert}", "n=2", f"out={existing}"]) == 2
    assert _error(capsys).startswith(f"error: out: {existing} exists; overwrite=true replaces it")
    assert existing.read_bytes() == b"keep"
    assert hashlib.sha256(shipped.read_bytes()).hexdigest() == before


@pytest.mark.parametrize("tool, args, message", [
    ("demos", ["expert=x", "n=abc", "out=/tmp/never.npz"], "n: expected an integer, got 'abc'"),
    ("bench", ["env=reacher", "num_envs=abc"], "num_envs: expected comma-separated integers, got 'abc'"),
    ("expert", ["env=reacher", "num_timesteps=abc"], "num_timesteps: expected an integer"),
    ("evaluate", ["run=/nonexistent"], "run: cannot read /nonexistent/config.json"),
])
def test_tool_errors_name_their_key(capsys, tool, args, message):
    import importlib

    assert importlib.import_module(f"rail_jax.{tool}").main(args) == 2
    err = _error(capsys)
    assert err.startswith("error: " + message), err


def _events(run: Path) -> dict:
    """{(tag, step): value} of a run's TensorBoard files, read as TFRecords of Event protos."""
    import struct

    from tensorboardX.proto import event_pb2

    out = {}
    for f in sorted((run / "tensorboard").glob("events.out.tfevents.*")):
        data = f.read_bytes()
        at = 0
        while at < len(data):
            (n,) = struct.unpack("<Q", data[at:at + 8])
            event = event_pb2.Event.FromString(data[at + 12:at + 12 + n])
            at += 12 + n + 4
            for v in event.summary.value:
                out[(v.tag, event.step)] = v.simple_value
    return out


def test_tensorboard_events_hold_the_logged_metrics(done_run):
    events = _events(done_run)
    rows = [json.loads(x) for x in (done_run / "metrics.jsonl").read_text().splitlines()]
    for r in rows:
        for k, v in r.items():
            if k != "iteration" and np.isfinite(v):
                assert events[(k, r["iteration"])] == pytest.approx(v, rel=1e-6), k
            elif k != "iteration":
                assert (k, r["iteration"]) not in events
    assert {s for _, s in events} == {1, 2, 3}
