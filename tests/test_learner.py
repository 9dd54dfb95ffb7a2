import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rail_jax import learner
from rail_jax.config import Config
from rail_jax.rollout import rollout

TINY = Config(env="reacher", num_envs=8, iterations=2, value_steps=2, sampler="episodes",
              min_total_sa=0)


def _step(cfg, env, demos, with_cvar=True):
    return jax.jit(learner.make_train_step(cfg, env, demos, with_cvar))


@pytest.mark.parametrize("cfg", [
    TINY,
    Config(env="reacher", num_envs=8, segment_steps=10, value_steps=2),  # the defaults' kind
    Config(env="reacher", num_envs=8, segment_steps=10, value_steps=2, obs_norm="online",
           disc_input_norm=False),
], ids=["episodes", "segments", "segments-online"])
def test_train_step_compiles_once(reacher, reacher_demos, cfg):
    """The state a step returns has the types of the one it took (no weak type, no Python
    scalar turned array), so jit's cache holds one program after several iterations."""
    state = learner.init_state(cfg.resolved(), reacher, jax.random.PRNGKey(0))
    step = _step(cfg.resolved(), reacher, reacher_demos[0])
    for _ in range(3):
        state, m = step(state)
    assert int(state.iteration) == 3
    assert step._cache_size() == 1
    assert all(np.isfinite(float(v)) for k, v in m.items() if k.startswith(("train/kl", "train/disc")))


def test_lambda_zero_is_gail_exactly(reacher, reacher_demos):
    d = reacher_demos[0]
    # ν₀ at the first batch's VaR, so the CVaR terms act from the first iteration when λ > 0.
    cfg = dataclasses.replace(TINY, lambda_cvar=0.0, nu_init=None)
    s0 = learner.init_state(cfg, reacher, jax.random.PRNGKey(1))
    rail = _step(cfg, reacher, d)
    gail = _step(cfg, reacher, d, with_cvar=False)
    a, b = s0, s0
    for _ in range(2):
        a, _ = rail(a)
        b, _ = gail(b)
    for x, y in zip(jax.tree.leaves((a.policy, a.value, a.disc)),
                    jax.tree.leaves((b.policy, b.value, b.disc)), strict=True):
        np.testing.assert_array_equal(x, y)
    # And the CVaR terms do act when λ > 0, so the comparison above can fail.
    c, _ = rail(s0.replace(hp=s0.hp.replace(lambda_cvar=jnp.float32(5.0))))
    c, _ = rail(c)
    assert not np.allclose(ravel(c.policy), ravel(a.policy))
    assert not np.allclose(ravel(c.disc), ravel(a.disc))


def ravel(tree):
    return np.concatenate([np.ravel(x) for x in jax.tree.leaves(tree)])


def test_rollout_masks_after_termination(hopper):
    def act(obs, key):
        a = 3.0 * jax.random.normal(key, (obs.shape[0], hopper.action_size))
        return a, a, jnp.zeros_like(a)

    # the shape of test_stopping_early_gives_the_same_episodes' full loop: one compiled program
    ep = jax.jit(lambda k: rollout(hopper, act, k, 16, 1000, False))(jax.random.PRNGKey(0))
    mask, term = np.asarray(ep.mask), np.asarray(ep.terminated)
    assert term.sum() > 0, "random hopper episodes should fall within 1,000 steps"
    assert np.all(mask[1:] <= mask[:-1]), "a step follows only a step that happened"
    assert np.all(term.sum(0) <= 1) and np.all(term <= mask)
    lengths = mask.sum(0)
    for j in np.flatnonzero(term.any(0)):
        assert term[lengths[j] - 1, j], "termination is the last valid step"
    assert np.all(np.asarray(ep.obs)[~mask] == 0)
    assert np.all(np.asarray(ep.reward)[~mask] == 0)
    np.testing.assert_allclose(ep.returns, np.where(mask, ep.reward, 0).sum(0), rtol=1e-6)
    np.testing.assert_array_equal(ep.env_action, np.clip(ep.action, -1.0, 1.0))


def test_the_tanh_squash_feeds_the_env_tanh_of_the_sample_and_d_the_sample(hopper):
    def act(obs, key):
        a = 3.0 * jax.random.normal(key, (obs.shape[0], hopper.action_size))
        return a, a, jnp.zeros_like(a)

    ep = jax.jit(lambda k: rollout(hopper, act, k, 8, 30, squash=jnp.tanh))(jax.random.PRNGKey(0))
    np.testing.assert_allclose(ep.env_action, np.tanh(np.asarray(ep.action)), rtol=1e-6)
    assert np.abs(np.asarray(ep.action)).max() > 1.0
    tanh, clip = Config(env="hopper", action_squash="tanh"), Config(env="hopper")
    assert learner.disc_action(tanh, ep) is ep.action
    assert learner.disc_action(clip, ep) is ep.env_action


def test_disc_cvar_none_leaves_the_discriminator_to_gail(reacher, reacher_demos):
    d = reacher_demos[0]
    # ν below every R ≤ 0, so every trajectory carries a policy weight whatever D learns
    cfg = dataclasses.replace(TINY, lambda_cvar=5.0, disc_cvar_grad="none", nu_init=-1e3)
    s0 = learner.init_state(cfg, reacher, jax.random.PRNGKey(2))
    a, _ = _step(cfg, reacher, d)(s0)
    b, _ = _step(cfg, reacher, d, with_cvar=False)(s0)
    np.testing.assert_array_equal(ravel(a.disc), ravel(b.disc))
    assert not np.allclose(ravel(a.policy), ravel(b.policy))


def test_stopping_early_gives_the_same_episodes(hopper):
    def act(obs, key):
        a = 3.0 * jax.random.normal(key, (obs.shape[0], hopper.action_size))
        return a, a, jnp.zeros_like(a)

    def run(stop_early):
        return jax.jit(lambda k: rollout(hopper, act, k, 16, 1000, stop_early))(jax.random.PRNGKey(4))

    full, short = run(False), run(True)
    mask = np.asarray(full.mask)
    assert mask.sum(0).max() < 1000, "every random episode should end, so the loop can stop"
    # The two loops compile differently, so floats agree to rounding, not bit for bit.
    for name in ("terminated", "mask"):
        np.testing.assert_array_equal(getattr(short, name), getattr(full, name), err_msg=name)
    for name in ("obs", "reward", "final_obs"):
        np.testing.assert_allclose(getattr(short, name), getattr(full, name), rtol=1e-4, atol=1e-4,
                                   err_msg=name)
    for name in ("action", "env_action", "mean"):
        np.testing.assert_allclose(np.asarray(getattr(short, name))[mask],
                                   np.asarray(getattr(full, name))[mask], rtol=1e-4, atol=1e-4,
                                   err_msg=name)


def test_sweep_members_stop_together(hopper):
    """Members vmapped with the sweep's axis name get each one's own episodes, and their loop
    keeps one step counter for all (a batched counter makes vmap copy every buffer each step)."""
    def act(obs, key):
        a = 3.0 * jax.random.normal(key, (obs.shape[0], hopper.action_size))
        return a, a, jnp.zeros_like(a)

    keys = jax.random.split(jax.random.PRNGKey(5), 2)
    # 16 envs: each member alone is test_stopping_early_gives_the_same_episodes' short loop
    together = jax.vmap(lambda k: rollout(hopper, act, k, 16, 1000, True, "m"), axis_name="m")
    both = jax.jit(together)(keys)
    for i in range(2):
        alone = jax.jit(lambda k: rollout(hopper, act, k, 16, 1000, True))(keys[i])
        np.testing.assert_array_equal(both.mask[i], alone.mask)
        np.testing.assert_allclose(both.reward[i], alone.reward, rtol=1e-4, atol=1e-4)
    loop = next(e for e in jax.make_jaxpr(together)(keys).eqns if e.primitive.name == "while")
    assert loop.outvars[0].aval.shape == ()
