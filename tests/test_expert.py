"""Experts from brax's PPO: training in segments that resume, loading as an Agent, and
demonstrations sampled from them, deterministic for a fixed seed."""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rail_jax import demonstrations, demos, envs, expert, policies
from rail_jax.demonstrations import SHIPPED

TINY = dict(num_envs=4, batch_size=8, num_minibatches=2, unroll_length=5, num_timesteps=2000)


@pytest.fixture(scope="module")
def ppo_expert(tmp_path_factory):
    root, cwd = tmp_path_factory.mktemp("expert"), os.getcwd()
    os.chdir(root)  # a relative out, as users type it
    try:
        first = dict(expert.train("reacher", "run", num_evals=2, **TINY))
    finally:
        os.chdir(cwd)
    return root / "run", first


def test_training_writes_checkpoints_and_resumes(ppo_expert, tmp_path):
    out, first = ppo_expert
    assert first["env_steps"] >= TINY["num_timesteps"] and first["trainer"] == "brax_ppo"
    assert len(list((out / "checkpoints").iterdir())) == 1
    # A larger target on the same directory trains only what is left, from the last checkpoint.
    meta = json.loads((out / "expert.json").read_text())
    meta["settings"]["num_timesteps"] = 2 * first["env_steps"]
    (out / "expert.json").write_text(json.dumps(meta))
    second = expert.train("reacher", out, num_evals=2)
    assert second["env_steps"] >= 2 * first["env_steps"]
    seg = second["segments"]
    assert [(x["env_steps_from"], x["env_steps_to"]) for x in seg] == [
        (0, first["env_steps"]), (first["env_steps"], second["env_steps"])]
    assert 0 < first["seconds"] < second["seconds"] and seg[1]["card"] and seg[1]["commit"]
    steps = sorted(int(p.name) for p in (out / "checkpoints").iterdir())
    assert steps[0] == first["env_steps"] and steps[-1] == second["env_steps"]
    rows = [json.loads(x) for x in open(out / "metrics.jsonl")]
    assert [r["env_steps"] for r in rows] == steps
    with pytest.raises(ValueError, match="holds an expert for reacher"):
        expert.train("hopper", out)


def test_resume_starts_from_a_checkpoint_saved_after_the_last_logged_step(tmp_path):
    meta = {"env_steps": 38_993_920}
    ckpts = [tmp_path / f"{n:012d}" for n in (36_372_480, 39_649_280)]
    assert expert.resume_step(meta, ckpts) == 39_649_280
    assert expert.resume_step(meta, ckpts[:1]) == 38_993_920
    assert expert.resume_step(meta, []) == 38_993_920


def test_demos_from_a_ppo_expert_are_deterministic(ppo_expert, tmp_path):
    out, _ = ppo_expert
    agent = policies.load(out)
    a = policies.sample(agent, 3, jax.random.PRNGKey(5), deterministic=False)
    b = policies.sample(agent, 3, jax.random.PRNGKey(5), deterministic=False)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert a[0].shape == (3, 50, 11) and a[1].shape == (3, 50, 2)
    assert np.all(np.abs(a[1]) <= 1)
    assert demos.main([f"expert={out}", "n=3", f"out={tmp_path / 'd.npz'}"]) == 0
    d, meta = demonstrations.load(tmp_path / "d.npz", "reacher")
    assert d.obs.shape == (3, 50, 11) and meta["env"] == "reacher"


def test_cli_errors(capsys):
    assert expert.main(["env=ant"]) == 2
    assert expert.main(["env=reacher", "num_envs=7"]) == 2  # the batch must split into envs
    assert expert.main(["seed=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("error:") for line in err)


def test_recipe_regenerates_demos_once_and_deterministically(ppo_expert, tmp_path, monkeypatch):
    # Humanoid's shipped expert carries a recipe instead of its 240 trajectories.
    out, _ = ppo_expert
    shipped = tmp_path / "experts"
    (shipped / "reacher").mkdir(parents=True)
    for name in ("expert.json", "checkpoints"):
        (shipped / "reacher" / name).symlink_to(out / name)
    (shipped / "reacher" / "demos.json").write_text(json.dumps({"n": 3, "seed": 4,
                                                                 "mode": "stochastic"}))
    monkeypatch.setattr(demonstrations, "SHIPPED", shipped)
    files = []
    for cache in ("a", "b"):
        monkeypatch.setenv("RAIL_JAX_CACHE", str(tmp_path / cache))
        files.append(demonstrations.shipped_path("reacher"))
    assert files[0] != files[1] and files[0].name == files[1].name
    (a, meta), (b, _) = (demonstrations.load(f, "reacher") for f in files)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert a.obs.shape == (3, 50, 11) and meta["seed"] == 4
    # Cached: the second call samples nothing.
    def sampled(*args):
        raise RuntimeError("sampled again")

    monkeypatch.setattr(demonstrations, "write", sampled)
    assert demonstrations.shipped_path("reacher") == files[1]
    # Another recipe is another file.
    (shipped / "reacher" / "demos.json").write_text(json.dumps({"n": 3, "seed": 5,
                                                                 "mode": "stochastic"}))
    with pytest.raises(RuntimeError, match="sampled again"):
        demonstrations.shipped_path("reacher")
    (shipped / "reacher" / "demos.json").write_text("{}")
    with pytest.raises(demonstrations.DemoError, match="not a recipe"):
        demonstrations.shipped_path("reacher")


@pytest.mark.parametrize("name", [n for n in envs.TASKS if (SHIPPED / n / "config.json").is_file()])
def test_every_shipped_trainstate_expert_loads_and_acts(name):
    """A shipped expert that is a rail_jax run (Hopper's: TRPO on the true reward) restores into
    today's TrainState, which a change to the state's tree breaks (orbax restores no other
    structure), and acts in its env's action space. The brax-PPO experts' format is brax's."""
    agent = policies.load(SHIPPED / name)
    assert agent.env_name == name
    obs = jnp.zeros((2, envs.observation_size(agent.env)), jnp.float32)
    action, _, _ = agent.act_fn(True)(obs, jax.random.PRNGKey(0))
    assert action.shape == (2, agent.env.action_size) and bool(jnp.isfinite(action).all())
