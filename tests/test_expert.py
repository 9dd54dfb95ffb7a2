"""Experts from brax's PPO: training in segments that resume, loading as an Agent, and
demonstrations sampled from them, deterministic for a fixed seed."""

import json

import jax
import numpy as np
import pytest

from rail_jax import demos, expert, policies

TINY = dict(num_envs=4, batch_size=8, num_minibatches=2, unroll_length=5, num_timesteps=2000)


@pytest.fixture(scope="module")
def ppo_expert(tmp_path_factory):
    out = tmp_path_factory.mktemp("expert")
    first = dict(expert.train("reacher", out, num_evals=2, **TINY))
    return out, first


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
    steps = sorted(int(p.name) for p in (out / "checkpoints").iterdir())
    assert steps[0] == first["env_steps"] and steps[-1] == second["env_steps"]
    rows = [json.loads(x) for x in open(out / "metrics.jsonl")]
    assert [r["env_steps"] for r in rows] == steps
    with pytest.raises(ValueError, match="holds an expert for reacher"):
        expert.train("hopper", out)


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
    d, meta = demos.load(tmp_path / "d.npz", "reacher")
    assert d.obs.shape == (3, 50, 11) and meta["env"] == "reacher"


def test_cli_errors(capsys):
    assert expert.main(["env=ant"]) == 2
    assert expert.main(["env=reacher", "num_envs=7"]) == 2  # the batch must split into envs
    assert expert.main(["seed=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("error:") for line in err)
