"""Expert subsampling and the statistics the normalizers start from, against openai/imitation."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from rail_jax import expert_data, learner
from rail_jax.config import Config


def _demos(rng, n=7, t=45, do=3, da=2):
    length = rng.integers(1, t + 1, size=n).astype(np.int32)
    length[0] = t
    obs = rng.normal(size=(n, t, do)).astype(np.float32)
    act = rng.normal(size=(n, t, da)).astype(np.float32)
    valid = np.arange(t)[None, :] < length[:, None]
    return learner.Demos(jnp.asarray(obs * valid[..., None]), jnp.asarray(act * valid[..., None]),
                         jnp.asarray(length))


def test_subsample_picks_the_pairs_openai_imitation_picks():
    d = _demos(np.random.default_rng(0))
    k = 20
    # openai/imitation's load_dataset: offsets from RandomState(0), then each trajectory's
    # obs[start::k] up to its length, stacked in trajectory order
    start = np.random.RandomState(0).randint(0, k, size=d.obs.shape[0])
    obs, act, length = (np.asarray(x) for x in d)
    ref_obs = np.concatenate([obs[i, start[i]:length[i]:k] for i in range(len(length))])
    ref_act = np.concatenate([act[i, start[i]:length[i]:k] for i in range(len(length))])
    s = expert_data.subsample(d, k)
    f_obs, f_act, valid = (np.asarray(x) for x in expert_data.flat(s))
    np.testing.assert_array_equal(f_obs[valid], ref_obs)
    np.testing.assert_array_equal(f_act[valid], ref_act)
    assert s.obs.shape[1] == -(-obs.shape[1] // k)
    assert np.all(f_obs[~valid] == 0)
    assert expert_data.subsample(d, 1) is d


def test_unsquash_inverts_the_experts_tanh_and_keeps_the_box_edges_finite():
    rng = np.random.default_rng(2)
    u = rng.normal(0.0, 1.5, size=(3, 7, 2)).astype(np.float32)
    act = np.tanh(u)
    act[0, 0] = [1.0, -1.0]  # tanh of float32 rounds to ±1 past |u| ≈ 9
    d = learner.Demos(jnp.zeros((3, 7, 4)), jnp.asarray(act), jnp.array([7, 5, 2]))
    back = np.asarray(expert_data.unsquash(d, "tanh").act)
    np.testing.assert_allclose(back.reshape(-1)[2:], u.reshape(-1)[2:], rtol=2e-3, atol=2e-4)
    edge = np.arctanh(np.float32(1 - 1e-6))
    np.testing.assert_allclose(back[0, 0], [edge, -edge], rtol=1e-6)
    assert np.all(np.isfinite(back))
    assert expert_data.unsquash(d, "clip") is d


def test_statistics_are_the_valid_rows_mean_and_std():
    rng = np.random.default_rng(1)
    x = rng.normal(3.0, 2.0, size=(50, 4)).astype(np.float32)
    valid = rng.random(50) < 0.6
    st = expert_data.statistics(jnp.asarray(x), jnp.asarray(valid))
    np.testing.assert_allclose(st.mean, x[valid].mean(0), rtol=1e-5)
    np.testing.assert_allclose(st.std, x[valid].std(0), rtol=1e-4)


def test_the_normalizers_start_from_the_expert_data(reacher, reacher_demos):
    d = reacher_demos[0]
    cfg = Config(env="reacher", num_envs=4, segment_steps=10, value_steps=1, action_squash="tanh")
    e_obs, e_act, valid = (np.asarray(x) for x in expert_data.flat(
        expert_data.unsquash(expert_data.subsample(d, 20), cfg.action_squash)))
    step = jax.jit(learner.make_train_step(cfg, reacher, d))
    s0 = learner.init_state(cfg, reacher, jax.random.PRNGKey(0))
    s1, _ = step(s0)
    s2, _ = step(s1)
    # the policy's: the subsampled demonstrations', fixed
    for s in (s1, s2):
        np.testing.assert_allclose(s.norm.mean, e_obs[valid].mean(0), rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(s.norm.std, e_obs[valid].std(0), rtol=1e-3, atol=1e-5)
    # the discriminator's: the expert pairs, then each batch's policy and expert pairs
    ex = np.concatenate([e_obs, e_act], -1)[valid]
    ep_obs, ep_act = _first_batch(cfg, reacher, d, s0)
    seen = np.concatenate([ex, np.concatenate([ep_obs, ep_act], -1), ex])
    np.testing.assert_allclose(s1.disc_norm.mean, seen.mean(0), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(s1.disc_norm.std, seen.std(0), rtol=1e-3, atol=1e-5)
    # online: the policy's own observations instead
    online = dataclasses.replace(cfg, obs_norm="online")
    o1, _ = jax.jit(learner.make_train_step(online, reacher, d))(s0)
    np.testing.assert_allclose(o1.norm.mean, _first_batch(online, reacher, d, s0)[0].mean(0),
                               rtol=1e-4, atol=1e-5)


def _first_batch(cfg, env, d, s0):
    p = learner.make_phases(cfg, env, d)
    _, ep = jax.jit(p.rollout)(s0)
    flat = lambda x: np.asarray(x).reshape(-1, x.shape[-1])  # noqa: E731
    return flat(ep.obs), flat(learner.disc_action(cfg, ep))
