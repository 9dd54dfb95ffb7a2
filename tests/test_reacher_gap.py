"""experiments/reacher_gap.py: its control sum is the env's, since the rest of the return is the
fingertip's distance that the observations carry."""

from pathlib import Path

import numpy as np
import pytest
from experiment_scripts import load

from rail_jax import policies

gap = load("reacher_gap")
RESULTS = Path(__file__).parents[1] / "experiments/results/imitation"
RUN = RESULTS / "reacher/gail"


def test_the_distance_sum_is_what_the_observations_say():
    agent = policies.load(RUN)
    r = gap.split(agent, 3, deterministic=False)
    # reward_dist at step t is −‖tip − target‖ of the observation after it: the sampled
    # observations give every step's but the last
    obs, _, _, _ = policies.sample(agent, 3, gap.jax.random.PRNGKey(0), False)
    seen = -np.linalg.norm(obs[:, 1:, -3:], axis=-1).sum(1).mean()
    assert -0.4 < r["reward_dist"] - seen < 0
    assert r["reward_ctrl"] < 0 and r["return"] == pytest.approx(r["reward_dist"] + r["reward_ctrl"])
    assert 0 < r["last_fingertip_distance"] < 0.4


def test_a_run_of_another_task_is_refused():
    with pytest.raises(gap.ConfigError, match="not reacher"):
        gap.main([f"runs={RESULTS / 'hopper/gail'}", "episodes=1"])
