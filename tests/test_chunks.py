"""Slicing the value and policy passes over time steps changes memory, not results."""

import dataclasses

import jax
import numpy as np
import pytest

from rail_jax import chunks, demonstrations, learner, trpo
from rail_jax.config import Config


@pytest.mark.parametrize("length, envs, cap, want", [
    (1000, 4096, 1 << 20, 4), (1000, 64, 1 << 20, 1), (50, 8, 80, 5), (50, 8, 7, 50),
    (1000, 4096, 3 * 4096 * 100, 4),  # 300 steps would fit; 250 is the largest divisor that does
])
def test_count(length, envs, cap, want):
    assert chunks.count(length, envs, cap) == want


@pytest.mark.parametrize("length, envs, cap, at_least, want", [
    (1000, 32, 1 << 20, 10, 10), (1000, 4096, 1 << 20, 3, 4), (1000, 4096, 1 << 20, 7, 8),
    (50, 8, 1 << 20, 100, 50),
])
def test_count_at_least(length, envs, cap, at_least, want):
    assert chunks.count(length, envs, cap, at_least) == want


def test_skipping_slices_past_the_longest_episode_changes_nothing():
    lengths = jax.numpy.array([3, 7, 0, 5])
    mask = jax.numpy.arange(20)[:, None] < lengths[None, :]  # [T=20, B=4]
    x = jax.random.normal(jax.random.PRNGKey(0), (20, 4, 2))
    assert int(chunks.live(mask, 5)) == 2  # slices of 4 steps; the longest episode has 7
    assert int(chunks.live(mask, 20)) == 7
    assert int(chunks.live(mask & False, 5)) == 0

    def total(w, live):
        def f(d):
            obs, m = d
            return jax.numpy.sum(jax.numpy.where(m[..., None], jax.numpy.tanh(obs @ w), 0.0))
        return chunks.chunked_sum(f, (x, mask), 5, live)

    w = jax.random.normal(jax.random.PRNGKey(1), (2, 3))
    live = chunks.live(mask, 5)
    np.testing.assert_allclose(total(w, live), total(w, None), rtol=1e-6)
    np.testing.assert_allclose(jax.grad(total)(w, live), jax.grad(total)(w, None), rtol=1e-5)
    assert abs(float(total(w, live - 1) - total(w, None))) > 1e-3  # a skipped live slice shows


def test_chunked_sum_and_its_gradient_match_the_whole_sum():
    x = jax.random.normal(jax.random.PRNGKey(0), (12, 3, 2))

    def f(w, d):
        return {"a": jax.numpy.sum(jax.numpy.tanh(d @ w)), "b": jax.numpy.sum(d, axis=(0, 2))}

    w = jax.random.normal(jax.random.PRNGKey(1), (2, 4))
    whole = f(w, x)
    for c in (2, 3, 12):
        part = chunks.chunked_sum(lambda d: f(w, d), x, c)
        np.testing.assert_allclose(part["a"], whole["a"], rtol=1e-5)
        np.testing.assert_allclose(part["b"], whole["b"], rtol=1e-5, atol=1e-5)
        g = jax.grad(lambda w, c=c: chunks.chunked_sum(lambda d: f(w, d)["a"], x, c))(w)
        np.testing.assert_allclose(g, jax.grad(lambda w: f(w, x)["a"])(w), rtol=1e-5, atol=1e-6)


def test_sliced_passes_match_the_whole_batch(reacher, reacher_demos):
    # The value update and the policy's surrogate, its gradient, the KL and the Fisher-vector
    # product agree to float rounding. (Whole TRPO steps differ by several percent: 10 float32
    # CG iterations amplify 1e-7 differences in g and Fv, so steps are not compared.)
    cfg = Config(env="reacher", num_envs=8, value_steps=2, sampler="episodes", min_total_sa=0)
    sliced = dataclasses.replace(cfg, chunk_samples=8 * 10)  # 5 slices of 10 steps
    whole, part = (learner.make_phases(c, reacher, reacher_demos[0]) for c in (cfg, sliced))
    s, ep = jax.jit(whole.rollout)(learner.init_state(cfg, reacher, jax.random.PRNGKey(3)))
    s, cost, rewards, _ = whole.discriminator(s, ep)
    (va, adv, _), (vb, _, _) = whole.value(s, ep, rewards), part.value(s, ep, rewards)
    for x, y in zip(jax.tree.leaves(va.value), jax.tree.leaves(vb.value), strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
    # The discriminator with its CVaR term active (ν₀ at the first batch's VaR: a tail exists).
    for mode in ("exact", "paper"):
        c = dataclasses.replace(cfg, nu_init=None, lambda_cvar=0.5, disc_cvar_grad=mode)
        d1, d5 = (learner.make_phases(dataclasses.replace(c, chunk_samples=k), reacher,
                                      reacher_demos[0]) for k in (1 << 20, 80))
        s1, ep1 = jax.jit(d1.rollout)(learner.init_state(c, reacher, jax.random.PRNGKey(3)))
        # ν₀ is one of the R's; off the tie, rounding cannot move that R across ν.
        s1 = s1.replace(nu=s1.nu - 0.01)
        (da, _, _, ma), (db, _, _, mb) = d1.discriminator(s1, ep1), d5.discriminator(s1, ep1)
        # Adam divides by √v, so a weight whose gradient is near zero and rounds differently
        # moves by a visible fraction of disc_lr = 0.01 (seen: 2.5e-5 on 1 of 10,000 weights);
        # a slicing error would move many weights by about disc_lr.
        for x, y in zip(jax.tree.leaves(da.disc), jax.tree.leaves(db.disc), strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-4)
        np.testing.assert_allclose(ma["train/disc_loss"], mb["train/disc_loss"], rtol=1e-5)
        off = d1.discriminator(s1.replace(hp=s1.hp.replace(lambda_cvar=jax.numpy.float32(0))),
                               ep1)[0]
        assert not np.allclose(jax.tree.leaves(off.disc)[0], jax.tree.leaves(da.disc)[0])
    nets = learner.make_nets(cfg, reacher)
    a, b = (learner.policy_objectives(cfg, nets, va, ep, adv, k) for k in (1, 5))
    theta = a[3] + 0.01 * jax.random.normal(jax.random.PRNGKey(4), a[3].shape)
    v = jax.random.normal(jax.random.PRNGKey(5), theta.shape)
    for f, g in zip(a[:3], b[:3], strict=True):
        np.testing.assert_allclose(f(theta), g(theta), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(jax.grad(f)(theta), jax.grad(g)(theta), rtol=1e-4, atol=1e-7)
    fa, fb = (trpo.fisher_vector_product(o[1], a[3], 0.1)(v) for o in (a, b))
    # float32 sums over 5 slices and over one round off relative to the vector's largest
    # entries (about 12 here), so small entries get an absolute slack scaled to those
    np.testing.assert_allclose(fa, fb, rtol=1e-4, atol=1e-6 * float(jax.numpy.abs(fb).max()))
    assert float(jax.numpy.abs(fa - 0.1 * v).max()) > 1e-3  # the KL term is not negligible


def test_slicing_bounds_the_policy_phase_memory(reacher, reacher_demos):
    def temp_bytes(chunk_samples):
        cfg = Config(env="reacher", num_envs=512, chunk_samples=chunk_samples,
                     sampler="episodes", min_total_sa=0)
        p = learner.make_phases(cfg, reacher, reacher_demos[0])
        st = jax.eval_shape(lambda: learner.init_state(cfg, reacher, jax.random.PRNGKey(0)))
        st, ep = jax.eval_shape(p.rollout, st)
        _, cost, rewards, _ = jax.eval_shape(p.discriminator, st, ep)
        _, adv, _ = jax.eval_shape(p.value, st, ep, rewards)
        return jax.jit(p.policy).lower(st, ep, cost, adv).compile().memory_analysis() \
            .temp_size_in_bytes

    assert temp_bytes(512 * 5) < temp_bytes(512 * 50) / 4


def test_hopper_passes_skip_the_padding_and_match_the_whole_batch(hopper):
    # A fresh policy falls within tens of Hopper's 1000 steps, so most slices are skipped.
    cfg = Config(env="hopper", num_envs=8, value_steps=2, time_slices=1, sampler="episodes",
                 min_total_sa=0)
    d, _ = demonstrations.load(demonstrations.shipped_path("hopper"), "hopper")
    whole, part = (learner.make_phases(c, hopper, d)
                   for c in (cfg, dataclasses.replace(cfg, time_slices=None)))
    s, ep = jax.jit(whole.rollout)(learner.init_state(cfg, hopper, jax.random.PRNGKey(3)))
    assert int(chunks.live(ep.mask, 10)) < 5
    (sa, _, ra, ma), (sb, _, _, mb) = whole.discriminator(s, ep), part.discriminator(s, ep)
    np.testing.assert_allclose(ma["train/disc_loss"], mb["train/disc_loss"], rtol=1e-5)
    for x, y in zip(jax.tree.leaves(sa.disc), jax.tree.leaves(sb.disc), strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
    (va, adv, _), (vb, _, _) = whole.value(sa, ep, ra), part.value(sa, ep, ra)
    for x, y in zip(jax.tree.leaves(va.value), jax.tree.leaves(vb.value), strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
    nets = learner.make_nets(cfg, hopper)
    a = learner.policy_objectives(cfg, nets, va, ep, adv, 1)
    b = learner.policy_objectives(cfg, nets, va, ep, adv, 10, chunks.live(ep.mask, 10))
    theta = a[3] + 0.01 * jax.random.normal(jax.random.PRNGKey(4), a[3].shape)
    for f, g in zip(a[:3], b[:3], strict=True):
        np.testing.assert_allclose(f(theta), g(theta), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(jax.grad(f)(theta), jax.grad(g)(theta), rtol=1e-4, atol=1e-7)
