"""experiments/weighted_episodes.py: the per-episode table against eq. A.2 recomputed in NumPy,
and its summary on a table whose answers are known."""

import json

import jax
import numpy as np
import pytest
from experiment_scripts import load

from rail_jax import checkpoint, learner
from rail_jax.config import Config, to_dict

weighted_episodes = load("weighted_episodes")


def _run_dir(tmp_path, reacher, nu, **overrides):
    cfg = Config(env="reacher", num_envs=4, segment_steps=10, lambda_cvar=0.25, **overrides)
    state = learner.init_state(cfg, reacher, jax.random.PRNGKey(1))
    state = state.replace(nu=jax.numpy.float32(nu))
    (tmp_path / "config.json").write_text(json.dumps(to_dict(cfg)))
    checkpoint.save(checkpoint.manager(tmp_path), 0, state)
    return tmp_path


def test_table_weights_follow_eq_a2(tmp_path, reacher):
    nu = -1e4  # below every R, so every episode is weighted (R of an untrained D: about −34)
    t = weighted_episodes.episode_table(_run_dir(tmp_path, reacher, nu), 6,
                                        jax.random.PRNGKey(0))
    assert t["R"].shape == (6,) and np.all(t["R"] <= 0) and np.all(t["length"] == 50)
    assert t["nu"] == nu and t["lambda_cvar"] == 0.25
    np.testing.assert_allclose(t["w"], 0.25 / (1 - np.float32(0.9)) * np.maximum(t["R"] - nu, 0),
                               rtol=1e-5)
    s = weighted_episodes.summarize(t)
    assert s["spearman_R_length"] is None  # every Reacher episode runs to the horizon
    t["w"] = np.zeros_like(t["w"])
    assert weighted_episodes.summarize(t)["weighted"] is None


def test_table_refuses_a_run_without_discriminator(tmp_path, reacher):
    with pytest.raises(Exception, match="no discriminator"):
        weighted_episodes.episode_table(_run_dir(tmp_path, reacher, 0.0, reward="env"), 2,
                                        jax.random.PRNGKey(0))


def test_summary_on_a_known_table():
    # 10 episodes, horizon 100; episode i returns i, so true cost −i: VaR_0.9 is the 9th
    # smallest cost, −1, and the tail (cost ≥ VaR) episodes 0 and 1. Weighted: episodes 0 and 2.
    ret = np.arange(10.0)
    length = np.array([10, 20, 100, 100, 100, 100, 100, 100, 100, 100])
    r = -length / 10.0  # R rises as episodes get shorter
    w = np.array([1.0, 0, 3.0, 0, 0, 0, 0, 0, 0, 0])
    t = dict(R=r, w=w, mean_step_cost=r / length, length=length, ret=ret, nu=-2.0, alpha=0.9,
             lambda_cvar=0.1, horizon=100, iteration=7)
    s = weighted_episodes.summarize(t)
    assert s["weighted"]["episodes"] == 2 and s["weighted"]["ended_early"] == 0.5
    assert s["weighted"]["mean_length"] == 55 and s["weighted"]["mean_weight"] == 2.0
    assert s["unweighted"]["ended_early"] == 0.125 and s["unweighted"]["mean_weight"] == 0.0
    assert s["true_tail"]["episodes"] == 2 and s["true_tail"]["mean_return"] == 0.5
    assert s["tail_share_weighted"] == 0.5 and s["weighted_share_in_tail"] == 0.5
    assert s["spearman_R_length"] == pytest.approx(-1.0)
    # ties (eight episodes of length 100) take their mean rank, as scipy.stats.spearmanr does
    ranks_r = np.array([9, 8] + [3.5] * 8)
    assert s["spearman_R_return"] == pytest.approx(np.corrcoef(ranks_r, np.arange(10))[0, 1])
