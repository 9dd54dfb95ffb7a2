"""Trust Region Policy Optimization (Schulman et al. 2015) on flat parameter vectors, in jax.lax.

The policy step of paper Algorithm 1: a natural-gradient step on the surrogate, scaled to the
max-KL boundary of the KL's quadratic model, then a backtracking line search that keeps the old
parameters unless a candidate both improves the surrogate enough and stays inside a KL wall.

The wall and "enough" are openai/imitation's `ngstep` (policyopt/optim.py) by default (the
config's kl_wall and accept_ratio): a candidate may reach 2·max_kl (its "hard KL wall") and
must gain at least 0.1 of the gain the surrogate's gradient predicts for it (`btlinesearch`'s
accept_ratio). The quadratic model underestimates the KL of a step that shrinks the policy's
std, so a wall at max_kl itself (kl_wall=1, the constraint as TRPO's paper states it) rejects
the full step whenever the std falls fast and takes half of it, a quarter of the KL.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp


class StepInfo(NamedTuple):
    accepted: jax.Array  # bool: a candidate passed the line search
    kl: jax.Array  # mean KL(old || new) of the parameters returned
    improvement: jax.Array  # surrogate(new) − surrogate(old)
    backtracks: jax.Array  # candidates tried


def fisher_vector_product(kl_fn: Callable, theta: jax.Array, damping: float):
    """v ↦ (∇²KL(θ) + damping·I) v, forward-over-reverse.

    jax.linearize evaluates ∇KL once at θ and returns its linear tangent map, so each CG
    iteration costs one JVP rather than a fresh double backward pass.
    """
    _, hvp = jax.linearize(jax.grad(kl_fn), theta)
    return lambda v: hvp(v) + damping * v


def conjugate_gradient(matvec: Callable, b: jax.Array, iters: int) -> jax.Array:
    """Approximately solves A x = b for SPD A with a fixed number of CG iterations."""

    def body(_, carry):
        x, r, p, rr = carry
        ap = matvec(p)
        pap = jnp.vdot(p, ap)
        # Once the residual has vanished p = 0 and pAp = 0: freeze instead of dividing by 0.
        alpha = jnp.where(pap > 0, rr / jnp.where(pap > 0, pap, 1.0), 0.0)
        x = x + alpha * p
        r = r - alpha * ap
        rr_new = jnp.vdot(r, r)
        beta = jnp.where(rr > 0, rr_new / jnp.where(rr > 0, rr, 1.0), 0.0)
        return x, r, r + beta * p, rr_new

    x0 = jnp.zeros_like(b)
    x, *_ = jax.lax.fori_loop(0, iters, body, (x0, b, b, jnp.vdot(b, b)))
    return x


def line_search(surrogate: Callable, kl_fn: Callable, theta, full_step, max_kl: float,
                max_backtracks: int, shrink: float = 0.5, accept_ratio: float = 0.0,
                expected: jax.Array | float = 0.0):
    """Tries θ + t·full_step for t = shrink^k, k = 0, 1, …; returns the first candidate that
    improves the surrogate by more than 0 and by at least accept_ratio · t · `expected` (the
    full step's first-order gain) with mean KL ≤ max_kl, or θ itself (explicitly) if none does."""
    base = surrogate(theta)

    def evaluate(k):
        t = shrink ** k.astype(theta.dtype)
        cand = theta + t * full_step
        kl, gain = kl_fn(cand), surrogate(cand) - base
        ok = (jnp.isfinite(gain) & jnp.isfinite(kl) & (gain > 0)
              & (gain >= accept_ratio * t * expected) & (kl <= max_kl))
        return cand, ok, kl, gain

    def cond(carry):
        k, ok = carry[0], carry[2]
        return (~ok) & (k < max_backtracks)

    def body(carry):
        k = carry[0]
        cand, ok, kl, gain = evaluate(k)
        return k + 1, cand, ok, kl, gain

    zero = jnp.zeros((), theta.dtype)
    init = (jnp.int32(0), theta, jnp.bool_(False), zero, zero)
    tried, cand, ok, kl, gain = jax.lax.while_loop(cond, body, init)
    new = jnp.where(ok, cand, theta)
    return new, StepInfo(ok, jnp.where(ok, kl, 0.0), jnp.where(ok, gain, 0.0), tried)


def trpo_step(surrogate: Callable, kl_fn: Callable, theta: jax.Array, max_kl: float,
              damping: float, cg_iters: int, max_backtracks: int, kl_wall: float = 1.0,
              accept_ratio: float = 0.0):
    """One TRPO update of the flat parameters θ, maximizing `surrogate` with the step scaled to
    mean KL(π_θ_old || π_θ) = max_kl in the KL's quadratic model; the line search accepts up
    to kl_wall · max_kl and a gain of accept_ratio of the predicted one. kl_fn(θ_old) must be 0."""
    g = jax.grad(surrogate)(theta)
    fvp = fisher_vector_product(kl_fn, theta, damping)
    direction = conjugate_gradient(fvp, g, cg_iters)
    shs = jnp.vdot(direction, fvp(direction))
    scale = jnp.sqrt(2.0 * max_kl / jnp.maximum(shs, 1e-12))
    full_step = jnp.where(jnp.isfinite(scale), scale, 0.0) * direction
    return line_search(surrogate, kl_fn, theta, full_step, kl_wall * max_kl, max_backtracks,
                       accept_ratio=accept_ratio, expected=jnp.vdot(g, full_step))
