"""Small real learning runs on Reacher (CPU, a few minutes each)."""

import numpy as np
import pytest

from rail_jax import runs
from rail_jax.config import Config

pytestmark = pytest.mark.learning


def _history(cfg, expert=None):
    seen = []
    runs.train_one(cfg, expert, progress_fn=lambda it, m: seen.append(dict(m)))
    return {k: np.array([m[k] for m in seen]) for k in seen[0]}


def test_trpo_on_true_reward_improves(tmp_path):
    cfg = Config(env="reacher", reward="env", num_envs=64, segment_steps=50, iterations=60,
                 out=str(tmp_path))
    r = _history(cfg.resolved())["train/return_mean"]
    assert r[-5:].mean() > r[:5].mean() + 15, r


def test_gail_closes_most_of_the_gap_to_the_expert(tmp_path, reacher_demos):
    """The defaults (segments, subsampled demonstrations, expert-data statistics), at a batch
    a CPU trains quickly: 64 envs of one 50-step episode each."""
    demos, meta = reacher_demos
    cfg = Config(env="reacher", lambda_cvar=0.0, num_envs=64, segment_steps=50, iterations=200,
                 out=str(tmp_path))
    r = _history(cfg.resolved(), demos)["train/return_mean"]
    random_policy, expert, final = r[:5].mean(), meta["expert_return_mean"], r[-10:].mean()
    assert (final - random_policy) / (expert - random_policy) > 0.6, (random_policy, final, expert)


def test_rail_at_table1_lambda_learns_with_its_cvar_term_active(tmp_path, reacher_demos):
    """Segments of 25 steps: every episode spans two iterations' batches, so R, ν's step and
    the weights work on trajectories completed across a cut."""
    demos, meta = reacher_demos
    cfg = Config(env="reacher", num_envs=64, segment_steps=25, iterations=400,
                 out=str(tmp_path)).resolved()
    assert cfg.lambda_cvar == 0.25
    h = _history(cfg, demos)
    r, w = h["train/return_mean"], h["train/cvar_weight_mean"]
    assert np.isnan(r[0::2]).all(), "no episode ends in the first half of each"
    r, w = r[1::2], w[1::2]
    random_policy, expert, final = r[:5].mean(), meta["expert_return_mean"], r[-10:].mean()
    assert (final - random_policy) / (expert - random_policy) > 0.5, (random_policy, final, expert)
    assert (w > 0).sum() >= 10, w  # not GAIL in disguise: the CVaR weights did act


def test_rail_learns_from_quota_batches_of_back_to_back_episodes(tmp_path, reacher_demos):
    """min_total_sa: 32 envs running two episodes each, 64 episodes an iteration as above."""
    demos, meta = reacher_demos
    cfg = Config(env="reacher", sampler="episodes", num_envs=32, min_total_sa=32 * 100,
                 iterations=200, out=str(tmp_path)).resolved()
    h = _history(cfg, demos)
    r, w = h["train/return_mean"], h["train/cvar_weight_mean"]
    assert np.all(h["train/env_steps"][0] == 3200)
    random_policy, expert, final = r[:5].mean(), meta["expert_return_mean"], r[-10:].mean()
    assert (final - random_policy) / (expert - random_policy) > 0.5, (random_policy, final, expert)
    assert (w > 0).sum() >= 10, w
