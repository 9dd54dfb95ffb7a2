import json
import zipfile

import numpy as np
import pytest

from rail_jax import demonstrations, envs


def _write(path, **over):
    arrays = dict(obs_B_T_Do=np.zeros((3, 50, 11), np.float32), a_B_T_Da=np.zeros((3, 50, 2)),
                  r_B_T=np.zeros((3, 50)), len_B=np.array([50, 20, 1]))
    arrays.update(over)
    arrays = {k: v for k, v in arrays.items() if v is not None}
    with open(path, "wb") as f:
        np.savez_compressed(f, **arrays)
    return path


def test_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    obs, act, rew = rng.normal(size=(4, 50, 11)), rng.normal(size=(4, 50, 2)), rng.normal(size=(4, 50))
    meta = {"env": "reacher", "seed": 3}
    demonstrations.save(tmp_path / "d.npz", obs, act, rew, [50, 10, 3, 1], meta)
    d, m = demonstrations.load(tmp_path / "d.npz", "reacher")
    np.testing.assert_allclose(d.obs, obs, rtol=1e-6)
    np.testing.assert_allclose(d.act, act, rtol=1e-6)
    np.testing.assert_array_equal(d.length, [50, 10, 3, 1])
    assert m == meta


def test_digest_sees_the_numbers_not_the_metadata(tmp_path):
    rng = np.random.default_rng(1)
    obs, act, rew = rng.normal(size=(3, 20, 11)), rng.normal(size=(3, 20, 2)), rng.normal(size=(3, 20))
    demonstrations.save(tmp_path / "a.npz", obs, act, rew, [20, 5, 1], {"expert": "/one/checkout"})
    demonstrations.save(tmp_path / "b.npz", obs, act, rew, [20, 5, 1], {"expert": "/another/checkout"})
    obs[2, 4, 7] = np.nextafter(np.float32(obs[2, 4, 7]), np.float32(np.inf))
    demonstrations.save(tmp_path / "c.npz", obs, act, rew, [20, 5, 1], {"expert": "/one/checkout"})
    a, b, c = (tmp_path / f"{n}.npz" for n in "abc")
    assert a.read_bytes() != b.read_bytes()
    assert demonstrations.digest(a) == demonstrations.digest(b) != demonstrations.digest(c)


@pytest.mark.parametrize("over, problem", [
    (dict(obs_B_T_Do=np.zeros((3, 50, 7))), "do not match reacher"),
    (dict(a_B_T_Da=np.zeros((3, 50, 5))), "do not match reacher"),
    (dict(len_B=np.array([50, 60, 1])), "lengths must be"),
    (dict(len_B=np.array([50, 0, 1])), "lengths must be"),
    (dict(r_B_T=np.zeros((3, 49))), "inconsistent shapes"),
    (dict(r_B_T=np.full((3, 50), np.nan)), "NaN or inf"),
    (dict(obs_B_T_Do=np.full((3, 50, 11), np.inf)), "NaN or inf"),
    (dict(len_B=None), "missing key(s) len_B"),
    (dict(a_B_T_Da=np.zeros((3, 50))), "ranks"),
])
def test_bad_files_are_clear_errors(tmp_path, over, problem):
    path = _write(tmp_path / "bad.npz", **over)
    with pytest.raises(demonstrations.DemoError) as e:
        demonstrations.load(path, "reacher")
    assert str(path) in str(e.value) and problem in str(e.value)


def test_unreadable_files(tmp_path):
    good = _write(tmp_path / "good.npz")
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[:200])
    text = tmp_path / "text.npz"
    text.write_text("not an archive")
    for path, problem in ((truncated, "not a readable .npz"), (text, "not a readable .npz"),
                          (tmp_path / "absent.npz", "no such file")):
        with pytest.raises(demonstrations.DemoError, match=problem):
            demonstrations.load(path, "reacher")
    assert zipfile.is_zipfile(good)


def test_shipped_reacher_demos_match_env(reacher, reacher_demos):
    d, meta = reacher_demos
    assert d.obs.shape[1:] == (50, envs.observation_size(reacher))
    assert d.act.shape[1:] == (50, reacher.action_size)
    assert meta["env"] == "reacher" and meta["obs_size"] == 11 and meta["act_size"] == 2
    assert json.dumps(meta)


@pytest.mark.parametrize("name", sorted(p.parent.name for p in demonstrations.SHIPPED.glob("*/demos.npz")))
def test_every_shipped_npz_matches_its_env(name):
    # strict: sizes, lengths, NaN
    d, meta = demonstrations.load(demonstrations.SHIPPED / name / "demos.npz", name)
    env, task = envs.make(name), envs.task(name)
    assert d.obs.shape[1:] == (task.episode_length, envs.observation_size(env))
    assert d.act.shape[1:] == (task.episode_length, env.action_size)
    assert d.obs.shape[0] >= task.expert_trajectories
    assert meta["env"] == name


@pytest.mark.parametrize("name", sorted(p.parent.name for p in demonstrations.SHIPPED.glob("*/demos.json")))
def test_every_shipped_recipe_can_regenerate_for_its_env(name):
    """A recipe ships instead of demos.npz; sampling its n episodes (Humanoid: 240 × 1000 steps)
    is too slow for CPU tests, so check what it needs: a valid recipe of at least Table 1's
    number and an expert whose parameters act in the env."""
    import jax

    from rail_jax import policies

    expert_dir = demonstrations.SHIPPED / name
    recipe = json.loads((expert_dir / "demos.json").read_text())
    assert recipe["n"] >= envs.task(name).expert_trajectories and recipe["mode"] in ("stochastic", "mean")
    assert not (expert_dir / "demos.npz").exists()  # shipped_path prefers an npz over the recipe
    assert len(list((expert_dir / "checkpoints").glob("*"))) == 1  # the fingerprint hashes the last
    agent = policies.load(expert_dir)
    env = envs.make(name)
    obs = jax.jit(env.reset)(jax.random.PRNGKey(0)).obs[None]
    act, _, _ = agent.act_fn(False)(obs, jax.random.PRNGKey(1))
    assert act.shape == (1, env.action_size) and np.isfinite(act).all()


def test_a_built_wheel_carries_every_shipped_expert_file_and_trains_installed(tmp_path):
    """The experts are package data: an installed (not editable) rail_jax finds them."""
    import os
    import shutil
    import subprocess
    import sys
    import zipfile
    from pathlib import Path

    root, src = Path(__file__).parents[1], tmp_path / "src"
    # from a copy: a build/ folder left in the checkout would carry files the config leaves out
    shutil.copytree(root / "rail_jax", src / "rail_jax", ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(root / name, src / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(src), "--no-deps",
                    "--no-build-isolation", "-q", "-w", str(tmp_path)], check=True)
    (wheel,) = tmp_path.glob("rail_jax-*.whl")
    inside = set(zipfile.ZipFile(wheel).namelist())
    shipped = {str(p.relative_to(root)) for p in demonstrations.SHIPPED.rglob("*") if p.is_file()}
    assert shipped and shipped <= inside, sorted(shipped - inside)[:5]
    # installed from the wheel (its dependencies are this environment's) and run from another
    # folder: the installed package, not this checkout, trains from its own shipped experts
    site, elsewhere = tmp_path / "site", tmp_path / "elsewhere"
    elsewhere.mkdir()
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-index",
                    "--target", str(site), str(wheel)], check=True)
    env = {**os.environ, "PYTHONPATH": str(site)}
    where = subprocess.run([sys.executable, "-c", "import rail_jax; print(rail_jax.__file__)"],
                           cwd=elsewhere, env=env, capture_output=True, text=True, check=True)
    assert where.stdout.startswith(str(site)), where.stdout
    run = subprocess.run([sys.executable, "-m", "rail_jax.train", "env=reacher", "iterations=2",
                          "num_envs=4", "segment_steps=25", "value_steps=1", "out=run"],
                         cwd=elsewhere, env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    rows = (elsewhere / "run" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(r)["iteration"] for r in rows] == [1, 2]
