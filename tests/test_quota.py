"""min_total_sa: episodes back to back in each env until the batch holds that many pairs."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from rail_jax import advantages, cvar, learner, metrics
from rail_jax.config import Config
from rail_jax.rollout import rollout, rollout_quota


def _random_act(env):
    def act(obs, key):
        a = 3.0 * jax.random.normal(key, (obs.shape[0], env.action_size))
        return a, a, jnp.zeros_like(a)

    return act


def test_rollout_quota_holds_whole_episodes_back_to_back(hopper):
    length, quota, b = 20, 50, 6
    act = _random_act(hopper)
    ep = jax.jit(lambda k: rollout_quota(hopper, act, k, b, length, quota))(jax.random.PRNGKey(3))
    first = jax.jit(lambda k: rollout(hopper, act, k, b, length, True))(jax.random.PRNGKey(3))
    mask, episode, step = np.asarray(ep.mask), np.asarray(ep.episode), np.asarray(ep.step)
    ends, term, cut = np.asarray(ep.ends), np.asarray(ep.terminated), np.asarray(ep.cut)
    assert mask.shape[0] == 80  # 50 + 20 - 1 steps at most, in whole episode lengths
    assert np.all(mask[1:] <= mask[:-1]), "each env's steps are contiguous from step 0"
    assert np.all(term <= ends) and np.all(ends <= mask)
    n_cut = 0
    for j in range(b):
        n = mask[:, j].sum()
        assert n >= quota, "every env reaches its quota"
        e_ends = np.flatnonzero(ends[:n, j])
        assert e_ends[-1] == n - 1, "the last episode is whole"
        starts = np.concatenate([[0], e_ends[:-1] + 1])
        assert starts[-1] < quota, "no episode starts once the quota is reached"
        for k, (s, e) in enumerate(zip(starts, e_ends, strict=True)):
            np.testing.assert_array_equal(step[s:e + 1, j], np.arange(e - s + 1))
            assert np.all(episode[s:e + 1, j] == k * b + j)
            assert e - s + 1 <= length
            # a time-limit end is a cut, with the state after it kept; a termination is not
            assert (cut[e, j] >= 0) == (not term[e, j]) and (e - s + 1 == length or term[e, j])
            if cut[e, j] >= 0:
                assert cut[e, j] == n_cut_of(cut[:e, j])
                n_cut += 1
        assert np.all(cut[:, j][~ends[:, j]] == -1)
        # the first episode is rollout's
        n0 = np.asarray(first.mask)[:, j].sum()
        assert n0 == e_ends[0] + 1
        np.testing.assert_allclose(np.asarray(ep.obs)[:n0, j], np.asarray(first.obs)[:n0, j],
                                   rtol=1e-5, atol=1e-5)
        if cut[e_ends[0], j] >= 0:
            np.testing.assert_allclose(np.asarray(ep.cut_obs)[0, j], np.asarray(first.final_obs)[j],
                                       rtol=1e-5, atol=1e-5)
    assert n_cut > 0 and term.sum() > 0, "both ends occur, so both checks can fail"
    valid = np.asarray(ep.valid_episodes())
    assert valid.sum() == ends.sum()
    np.testing.assert_allclose(np.asarray(ep.returns)[valid].sum(), np.asarray(ep.reward)[mask].sum(),
                               rtol=1e-5)
    np.testing.assert_array_equal(np.sort(np.asarray(ep.lengths)[valid]),
                                  np.sort(_episode_lengths(ends)))


def n_cut_of(cut_before):
    return int((cut_before >= 0).sum())


def _episode_lengths(ends):
    out = []
    for j in range(ends.shape[1]):
        e = np.flatnonzero(ends[:, j])
        out.extend(np.diff(np.concatenate([[-1], e])))
    return np.array(out)


def test_gae_from_next_keeps_back_to_back_episodes_apart():
    rng = np.random.default_rng(1)
    t_len, b, gamma, lam = 25, 5, 0.99, 0.9
    ends = rng.random((t_len, b)) < 0.2
    n = rng.integers(10, t_len + 1, size=b)
    mask = np.arange(t_len)[:, None] < n[None, :]
    ends[n - 1, np.arange(b)] = True
    ends &= mask
    term = ends & (rng.random((t_len, b)) < 0.5)
    r, v = rng.normal(size=(t_len, b)), rng.normal(size=(t_len, b))
    after = rng.normal(size=(t_len, b))  # V of the state after a time-limit end
    nxt = np.where(ends, np.where(term, 0.0, after), np.concatenate([v[1:], np.zeros((1, b))]))
    adv, _ = advantages.gae_from_next(r, v, nxt, ends, mask, gamma, lam)
    ref = np.zeros((t_len, b))
    for j in range(b):
        last = 0.0
        for t in reversed(range(n[j])):
            if ends[t, j]:
                boot, last = (0.0 if term[t, j] else after[t, j]), 0.0
            else:
                boot = v[t + 1, j]
            last = r[t, j] + gamma * boot - v[t, j] + gamma * lam * last
            ref[t, j] = last
    np.testing.assert_allclose(adv, ref, rtol=1e-5, atol=1e-5)


def test_masked_var_cvar_is_that_of_the_valid_sample():
    rng = np.random.default_rng(2)
    costs = rng.normal(size=200)
    valid = rng.random(200) < 0.4
    var, cv = metrics.var_cvar(jnp.asarray(costs), 0.9, jnp.asarray(valid))
    ref_var, ref_cv = metrics.var_cvar(costs[valid], 0.9)
    np.testing.assert_allclose([var, cv], [ref_var, ref_cv], rtol=1e-6)
    np.testing.assert_allclose(cvar.h_alpha(jnp.asarray(costs), 0.3, 0.9, jnp.asarray(valid)),
                               cvar.h_alpha(jnp.asarray(costs[valid]), 0.3, 0.9), rtol=1e-6)


def test_quota_of_whole_episodes_trains_as_the_episode_batch(reacher, reacher_demos):
    """Reacher's episodes all last 50 steps, so min_total_sa = 50 an env is one episode an env:
    the same batch in a longer buffer, and the same iteration up to float sums."""
    cfg = Config(env="reacher", num_envs=8, iterations=2, value_steps=2, lambda_cvar=5.0,
                 nu_init=None, sampler="episodes", min_total_sa=0)
    quota = dataclasses.replace(cfg, min_total_sa=8 * 50)
    s0 = learner.init_state(cfg, reacher, jax.random.PRNGKey(5))
    a, b = s0, s0
    # Equal up to float sums: the programs fuse differently, and CG and the line search carry
    # the rounding into the parameters, more with each TRPO step (the CVaR weights at λ = 5
    # magnify it), so the first iteration is held tighter than the second. Adam divides by √v,
    # so a discriminator weight whose gradient is near zero and rounds differently moves by a
    # visible fraction of disc_lr = 0.01 (seen: 1.7e-3 on 2 of 1,300); a sampling error would
    # move many weights by about disc_lr.
    for tol, disc_tol in ((1e-5, 1e-5), (5e-4, 5e-3)):
        a, ma = jax.jit(learner.make_train_step(cfg, reacher, reacher_demos[0]))(a)
        b, mb = jax.jit(learner.make_train_step(quota, reacher, reacher_demos[0]))(b)
        for x, y in zip(jax.tree.leaves((a.policy, a.value, a.nu)),
                        jax.tree.leaves((b.policy, b.value, b.nu)), strict=True):
            np.testing.assert_allclose(y, x, rtol=1e-3, atol=tol)
        for x, y in zip(jax.tree.leaves(a.disc), jax.tree.leaves(b.disc), strict=True):
            np.testing.assert_allclose(y, x, rtol=1e-3, atol=disc_tol)
    assert float(ma["train/cvar_weight_mean"]) > 0, "the CVaR terms act, so they are compared"
    for k in ma:
        np.testing.assert_allclose(mb[k], ma[k], rtol=1e-2, atol=1e-5, err_msg=k)


# one config for both Hopper quota tests, so that they share the compiled train step
QUOTA = Config(env="hopper", reward="env", num_envs=4, value_steps=1, min_total_sa=4 * 40,
               sampler="episodes")


def test_quota_batches_hold_the_pairs_asked_for(hopper):
    """Hopper's random episodes end early: several a column, at least min_total_sa pairs, and
    the per-episode statistics count each of them once."""
    state = learner.init_state(QUOTA, hopper, jax.random.PRNGKey(0))
    state, m = jax.jit(learner.make_train_step(QUOTA, hopper))(state)
    assert float(m["train/env_steps"]) >= 160
    assert float(m["train/episode_length"]) < 40, "several episodes an env"
    assert np.isfinite([float(v) for v in m.values()]).all()


def test_sweep_members_of_a_quota_batch_train_as_alone(hopper):
    """Under a sweep's vmap the members' loops stop together and their resets share one test;
    each member's iteration is still its own."""
    from rail_jax import members
    cfg = QUOTA
    ms = members.grid([0.0], [0.9], [0, 1])
    _, together = jax.jit(members.make_step(cfg, hopper))(members.init_states(cfg, hopper, ms))
    step = jax.jit(learner.make_train_step(cfg, hopper))
    for i, m in enumerate(ms):
        _, alone = step(learner.init_state(cfg, hopper, jax.random.PRNGKey(m.seed)))
        for k in ("train/return_mean", "train/episode_length", "train/env_steps", "train/kl"):
            # vmapped arithmetic rounds differently; CG amplifies it in the step's KL (0.3 %)
            np.testing.assert_allclose(together[k][i], alone[k], rtol=1e-2, atol=1e-6,
                                       err_msg=f"member {i} {k}")
    assert together["train/episode_length"][0] != together["train/episode_length"][1]
