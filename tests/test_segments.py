"""sampler=segments: envs that persist across iterations, against whole episodes and Python."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rail_jax import advantages, cvar, learner
from rail_jax.config import Config, ConfigError, parse_overrides
from rail_jax.rollout import init_segments, rollout, rollout_segment, running_episode


def _random_act(env, scale=3.0):
    def act(obs, key):
        a = scale * jax.random.normal(key, (obs.shape[0], env.action_size))
        return a, a, jnp.zeros_like(a)

    return act


def test_segments_of_whole_episodes_are_the_episode_batch(reacher):
    """Reacher's episodes always last 50 steps: 50-step segments are `rollout`'s batches."""
    act, b = _random_act(reacher, 1.0), 6
    seg = jax.jit(lambda k, c: rollout_segment(reacher, act, k, c, 50, 50))
    whole = jax.jit(lambda k: rollout(reacher, act, k, b, 50))
    carry = init_segments(reacher, b)
    for k in jax.random.split(jax.random.PRNGKey(7), 2):
        ep, carry = seg(k, carry)
        ref = whole(k)
        for name in ("obs", "action", "reward", "terminated"):
            np.testing.assert_allclose(getattr(ep, name), getattr(ref, name), rtol=1e-5,
                                       atol=1e-5, err_msg=name)
        valid = np.asarray(ep.valid_episodes())
        assert valid.sum() == b and valid[:b].all(), "one whole episode a column"
        np.testing.assert_allclose(np.asarray(ep.returns)[:b], ref.returns, rtol=1e-5, atol=1e-4)
        np.testing.assert_array_equal(np.asarray(ep.lengths)[:b], 50)
        np.testing.assert_allclose(ep.next_obs[-1], ref.final_obs, rtol=1e-5, atol=1e-5)
        assert np.all(np.asarray(carry.first))


def _whole_episode_config(sampler, **kw):
    # ν₀ at the first batch's VaR: the CVaR terms act from the first iteration, on its tail
    base = Config(env="reacher", num_envs=8, value_steps=2, lambda_cvar=5.0, nu_init=None)
    if sampler == "episodes":
        return dataclasses.replace(base, sampler="episodes", min_total_sa=0, **kw)
    return dataclasses.replace(base, segment_steps=50, **kw)


def test_train_steps_on_whole_episode_segments_equal_the_episode_sampler(reacher, reacher_demos):
    d = reacher_demos[0]
    states, logs = {}, {}
    for sampler in ("episodes", "segments"):
        cfg = _whole_episode_config(sampler)
        step = jax.jit(learner.make_train_step(cfg, reacher, d))
        s = learner.init_state(cfg, reacher, jax.random.PRNGKey(3))
        logs[sampler], states[sampler] = [], []
        for _ in range(2):
            s, m = step(s)
            logs[sampler].append(m)
            states[sampler].append(s)
    # Equal up to float sums: the two samplers' programs fuse differently, and CG and the line
    # search carry the rounding into the parameters, more with each TRPO step.
    for i, (tol, mtol) in enumerate(((1e-5, 1e-3), (5e-4, 1e-2))):
        a, b = states["episodes"][i], states["segments"][i]
        for x, y in zip(jax.tree.leaves((a.policy, a.value, a.nu, a.norm, a.disc_norm)),
                        jax.tree.leaves((b.policy, b.value, b.nu, b.norm, b.disc_norm)),
                        strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-3, atol=tol)
        # Adam moves a discriminator weight whose near-zero gradient rounds differently by a
        # fraction of disc_lr = 0.01 (see tests/test_quota.py)
        for x, y in zip(jax.tree.leaves(a.disc), jax.tree.leaves(b.disc), strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-3, atol=tol * 10)
        for k in logs["episodes"][i]:
            np.testing.assert_allclose(logs["episodes"][i][k], logs["segments"][i][k], rtol=mtol,
                                       atol=1e-4, err_msg=k)
    assert float(logs["segments"][-1]["train/cvar_weight_mean"]) > 0, "the CVaR term acted"


def _python_trajectories(streams, length, gamma):
    """Each column's steps in order, cut into trajectories at terminations and at `length`:
    per trajectory (column, length, return, Σ γ^t r_t, terminated), and each step's index."""
    out, index = [], []
    for j, steps in enumerate(streams):
        t, ret, disc, idx = 0, 0.0, 0.0, []
        for reward, done in steps:
            ret += reward
            disc += gamma**t * reward
            idx.append(t)
            t += 1
            if done or t == length:
                out.append((j, t, ret, disc, bool(done)))
                t, ret, disc = 0, 0.0, 0.0
        index.append(idx)
    return out, index


@pytest.mark.parametrize("steps,segments", [(7, 9), (13, 5)])
def test_trajectories_split_over_segments_add_up_as_whole_ones(hopper, steps, segments):
    length, b, gamma = 20, 5, 0.9
    seg = jax.jit(lambda k, c: rollout_segment(hopper, _random_act(hopper), k, c, steps, length))
    carry = init_segments(hopper, b)
    streams = [[] for _ in range(b)]
    step_index = [[] for _ in range(b)]
    seen = []
    for k in jax.random.split(jax.random.PRNGKey(11), segments):
        ep, carry = seg(k, carry)
        # the learner's bookkeeping, with the true reward as the step cost
        r_all = cvar.discounted_cost(ep.reward, ep.mask, gamma, ep.step, ep.episode) + ep.prefix_cost
        carry = carry._replace(cost=running_episode(ep, r_all))
        rew, term, ends = (np.asarray(x) for x in (ep.reward, ep.terminated, ep.ends))
        assert np.all(term <= ends), "a termination ends its episode"
        for j in range(b):
            streams[j] += list(zip(rew[:, j], term[:, j], strict=True))
            step_index[j] += list(np.asarray(ep.step)[:, j])
        valid = np.asarray(ep.valid_episodes())
        ids = np.flatnonzero(valid)
        col = ids % b
        # completed trajectories in the order of their end within each column
        for i, c in sorted(zip(ids, col, strict=True), key=lambda x: (x[1], x[0])):
            seen.append((int(c), int(ep.lengths[i]), float(ep.returns[i]), float(r_all[i])))
    ref, index = _python_trajectories(streams, length, gamma)
    assert any(r[4] for r in ref) and any(not r[4] for r in ref), "both ends occur"
    assert any(r[1] > steps for r in ref), "some trajectory spans segments"
    ref = sorted(ref, key=lambda r: r[0])  # stable: each column's in order
    seen = sorted(seen, key=lambda r: r[0])
    assert len(seen) == len(ref)
    for (c, n, ret, disc), (rc, rn, rret, rdisc, _) in zip(seen, ref, strict=True):
        assert (c, n) == (rc, rn)
        np.testing.assert_allclose([ret, disc], [rret, rdisc], rtol=1e-4, atol=1e-4)
    for j in range(b):
        np.testing.assert_array_equal(step_index[j], index[j])


def test_auto_reset_keeps_terminations_and_time_limits_apart(hopper):
    """After an end the env starts afresh at step 0; a time-limit end is not a termination and
    keeps the state it reached (for the bootstrap)."""
    length, b = 15, 6
    seg = jax.jit(lambda k, c: rollout_segment(hopper, _random_act(hopper), k, c, 40, length))
    ep, _ = seg(jax.random.PRNGKey(2), init_segments(hopper, b))
    step, term, ends = (np.asarray(x) for x in (ep.step, ep.terminated, ep.ends))
    truncated = ends & ~term
    assert term.any() and truncated.any()
    assert np.all(step[truncated] == length - 1), "time limits end at the episode length"
    assert np.all(step[term] < length)
    after = np.zeros_like(ends)
    after[1:] = ends[:-1]
    np.testing.assert_array_equal(step[after], 0)
    assert np.all(step[1:][~ends[:-1]] == step[:-1][~ends[:-1]] + 1)
    # a fresh start is a reset state: the next observation of a cut is not where it restarts
    rows, cols = np.nonzero(truncated[:-1])
    assert not np.allclose(np.asarray(ep.next_obs)[rows, cols], np.asarray(ep.obs)[rows + 1, cols])


def _python_gae(rewards, values, next_values, terminated, ends, gamma, lam):
    t_len, b = rewards.shape
    adv = np.zeros_like(rewards)
    for j in range(b):
        later = 0.0
        for t in reversed(range(t_len)):
            nv = 0.0 if terminated[t, j] else next_values[t, j]
            carry = 0.0 if ends[t, j] or t == t_len - 1 else later
            adv[t, j] = rewards[t, j] + gamma * nv - values[t, j] + gamma * lam * carry
            later = adv[t, j]
    return adv


def test_gae_over_segments_against_a_python_loop():
    rng = np.random.default_rng(0)
    shape = (30, 7)
    rewards, values, next_values = (rng.normal(size=shape).astype(np.float32) for _ in range(3))
    ends = rng.random(shape) < 0.15
    terminated = ends & (rng.random(shape) < 0.5)
    adv, targets = advantages.gae_segments(rewards, values, next_values, terminated, ends,
                                           0.99, 0.95)
    ref = _python_gae(rewards, values, next_values, terminated, ends, 0.99, 0.95)
    np.testing.assert_allclose(adv, ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(targets, ref + values, rtol=1e-5, atol=1e-5)
    assert terminated.any() and (ends & ~terminated).any()


@pytest.mark.parametrize("sampler", ["episodes", "segments"])
def test_lambda_zero_is_gail_step_for_step(reacher, reacher_demos, sampler):
    d = reacher_demos[0]
    # ν₀ below every R, so that λ > 0 acts from the first trajectory that ends
    cfg = dataclasses.replace(_whole_episode_config(sampler, lambda_cvar=0.0, nu_init=-1e3),
                              **({"segment_steps": 30} if sampler == "segments" else {}))
    s0 = learner.init_state(cfg, reacher, jax.random.PRNGKey(1))
    rail = jax.jit(learner.make_train_step(cfg, reacher, d))
    gail = jax.jit(learner.make_train_step(cfg, reacher, d, with_cvar=False))
    a, b, c = s0, s0, s0.replace(hp=s0.hp.replace(lambda_cvar=jnp.float32(5.0)))
    flat = lambda t: np.concatenate([np.ravel(x) for x in jax.tree.leaves(t)])  # noqa: E731
    # everything but ν, which the paper's step moves at λ = 0 too (it then acts on nothing)
    learned = lambda s: flat(s.replace(nu=jnp.float32(0.0)))  # noqa: E731
    # two steps: the first segments' episodes end in the second (30 + 30 > 50 steps)
    for _ in range(2):
        a, _ = rail(a)
        b, _ = gail(b)
        c, _ = rail(c)
        if sampler == "episodes":
            np.testing.assert_array_equal(learned(a), learned(b))
        else:
            # The CVaR sums over episode ids change how XLA fuses the discriminator's pass, so
            # its gradient rounds differently (1e-8 at the first step), and Adam's division by
            # the root of tiny second moments and TRPO's conjugate gradient grow that: equal
            # to float error. (A third step would compare chaos: the policy's rounding, 3e-5
            # at the second, moves a fast-spinning Reacher's simulator state by 0.5 %.)
            np.testing.assert_allclose(learned(a), learned(b), rtol=1e-3, atol=1e-4)
    # the CVaR terms act when λ > 0, by far more than that, so the comparison above can fail
    assert np.abs(flat(c.policy) - flat(a.policy)).max() > 1e-3


def test_no_trajectory_ended_leaves_nu_and_reports_no_episode_statistics(reacher, reacher_demos):
    cfg = Config(env="reacher", num_envs=4, segment_steps=20, value_steps=1, nu_init=0.5)
    s = learner.init_state(cfg, reacher, jax.random.PRNGKey(0))
    s, m = jax.jit(learner.make_train_step(cfg, reacher, reacher_demos[0]))(s)
    assert float(m["train/episodes"]) == 0
    assert np.isnan(float(m["train/return_mean"]))
    assert float(s.nu) == 0.5
    assert np.isfinite(float(m["train/disc_loss"])) and np.isfinite(float(m["train/kl"]))


def test_segments_refuse_the_whole_trajectory_discriminator_gradient():
    with pytest.raises(ConfigError, match="disc_cvar_grad"):
        parse_overrides(["disc_cvar_grad=paper"])
    assert parse_overrides(["disc_cvar_grad=paper", "sampler=episodes"]).sampler == "episodes"


def test_segment_defaults_fill_the_reference_batch():
    for env in ("reacher", "hopper", "humanoid"):
        cfg = Config(env=env).resolved()
        assert cfg.num_envs * cfg.segment_steps >= 50_000
    assert Config(env="hopper", num_envs=100).resolved().segment_steps == 500


def test_segment_train_step_compiles_once(reacher, reacher_demos):
    """The carried env states keep their types across iterations (brax's step returns some
    weak-typed leaves): a compiled step fed its own output raises if they change."""
    cfg = Config(env="reacher", num_envs=4, segment_steps=20, value_steps=1)
    state = learner.init_state(cfg, reacher, jax.random.PRNGKey(0))
    step = jax.jit(learner.make_train_step(cfg, reacher, reacher_demos[0])).lower(state).compile()
    for _ in range(3):
        state, m = step(state)
    assert int(state.iteration) == 3 and float(m["train/episodes"]) == 4


def test_a_run_directory_from_before_the_samplers_reads_as_it_ran():
    """config.json of an earlier run lacks the keys added since; they mean what runs did then
    (whole episodes, one an env, every demonstration pair, online statistics, clipped actions)."""
    from rail_jax.config import from_dict, to_dict

    old = to_dict(Config(env="reacher").resolved())
    for key in ("sampler", "segment_steps", "expert_subsample", "obs_norm", "disc_input_norm",
                "min_total_sa", "action_squash"):
        old.pop(key)
    cfg = from_dict(old)
    assert (cfg.sampler, cfg.min_total_sa, cfg.expert_subsample, cfg.obs_norm,
            cfg.disc_input_norm, cfg.action_squash) == ("episodes", 0, 1, "online", False, "clip")
    new = from_dict(to_dict(Config(env="reacher", action_squash="tanh")))
    assert (new.sampler, new.action_squash) == ("segments", "tanh")
