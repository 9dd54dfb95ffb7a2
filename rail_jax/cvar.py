"""The CVaR term of RAIL: paper eqs. 5–8 and Appendix A.

Sign conventions: a step's GAIL cost is c = log D_π(s, a) ≤ 0 (its reward −c ≥ 0) and a
trajectory's cost R is eq. 6. The policy and ν minimize λ·H_α(R, ν); the discriminator
maximizes it (eq. 8).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rail_jax.rollout import sum_by_episode


def discounted_cost(step_costs: jax.Array, mask: jax.Array, gamma: float, step=None,
                    episode=None) -> jax.Array:
    """Paper eq. 6: R(ξ) = Σ_t γ^t c(s_t, a_t) over the valid steps; [T, B] -> [B], one
    trajectory a column. With `rollout_quota`'s step indices and episode ids, [T, B] -> [T·B]."""
    discount = (gamma ** jnp.arange(step_costs.shape[0], dtype=step_costs.dtype)[:, None]
                if step is None else gamma ** step.astype(step_costs.dtype))
    return sum_by_episode(jnp.where(mask, step_costs, 0.0) * discount, episode, mask.size)


def sample_mean(x: jax.Array, valid: jax.Array | None = None) -> jax.Array:
    """E over a sample of trajectories: all of x, or its `valid` entries (`rollout_quota`)."""
    if valid is None:
        return jnp.mean(x)
    return jnp.sum(jnp.where(valid, x, 0.0)) / jnp.maximum(jnp.sum(valid), 1)


def h_alpha(costs: jax.Array, nu: jax.Array, alpha: jax.Array, valid=None) -> jax.Array:
    """Paper eq. 5 estimated on a sample: H_α(R, ν) = ν + E[(R − ν)⁺] / (1 − α)."""
    return nu + sample_mean(jnp.maximum(costs - nu, 0.0), valid) / (1.0 - alpha)


def nu_gradient(costs: jax.Array, nu: jax.Array, alpha: jax.Array, valid=None) -> jax.Array:
    """Paper eq. A.3: ∂H_α/∂ν = 1 − E[1(R ≥ ν)] / (1 − α)."""
    return 1.0 - sample_mean((costs >= nu).astype(costs.dtype), valid) / (1.0 - alpha)


def nu_step(nu, costs, alpha, lam, lr: float, scale_by_lambda, valid=None):
    """ν ← ν − lr·∂(·)/∂ν, one step of batch gradient descent.

    The paper (Algorithm 1) descends ∂H_α/∂ν; the authors' code descends ∂(λ·H_α)/∂ν, so ν
    stays put when λ = 0 (`scale_by_lambda` true, or a traced 1.0). Both have the α-quantile
    of R as fixed point.
    """
    grad = nu_gradient(costs, nu, alpha, valid)
    new = nu - lr * jnp.where(jnp.asarray(scale_by_lambda) > 0, lam * grad, grad)
    # a sample with no trajectory (a segment in which none ended) says nothing of the quantile
    return new if valid is None else jnp.where(jnp.any(valid), new, nu)


def policy_weights(costs, nu, alpha, lam) -> jax.Array:
    """Paper eq. A.2: ∇_π λH_α = λ/(1−α)·E[∇ log P(ξ|π)·(R − ν)⁺].

    ∇ log P(ξ|π) = Σ_t ∇ log π(a_t|s_t), so every step of trajectory ξ carries the same weight
    w(ξ) = λ/(1−α)·(R(ξ) − ν)⁺, undiscounted and unnormalized, as in the authors' code. [B] -> [B].
    """
    return lam / (1.0 - alpha) * jnp.maximum(costs - nu, 0.0)


def authors_disc_weights(costs, lengths, nu, alpha, lam, gamma: float) -> jax.Array:
    """The authors' per-trajectory weight of their discriminator term (github Santara/RAIL
    adb9eed, policyopt/imitation.py, `reward_param_weights_trajspecific`):
    w_D(ξ) = λ/(1−α)·1(R ≥ ν)·(1 − γ^L)/(1 − γ), L the trajectory's length. [B] -> [B]."""
    return lam / (1.0 - alpha) * (costs >= nu) * (1.0 - gamma**lengths) / (1.0 - gamma)


def authors_disc_term(costs, lengths, steps, nu, alpha, lam, gamma: float, mean_reward,
                      valid=None) -> jax.Array:
    """The CVaR term of the authors' discriminator loss, exactly as coded there:
    `loss = loss_AL − λ·mean(CVaR_weights)·mean(rewards_B)`, which this returns without its
    λ: mean(CVaR_weights) is w_D (`authors_disc_weights`, a constant) averaged over the
    batch's steps, each trajectory's repeated on its `steps` in the batch, and mean(rewards_B)
    the mean GAIL reward −log D_π over the policy's and the expert's pairs (`mean_reward`, the
    only part with a gradient). Minimizing the loss therefore raises the reward of every pair
    while tail trajectories exist: the opposite sign of eq. 8 (whose discriminator ascends
    H_α, i.e. raises the tail's cost), and a term on every pair, not on the tail's.
    `valid` ([E], segments): the trajectories that ended in this batch; the others weigh 0."""
    w = authors_disc_weights(costs, lengths, nu, alpha, lam, gamma)
    if valid is not None:
        w = jnp.where(valid, w, 0.0)
    mean_w = jnp.sum(w * steps) / jnp.maximum(jnp.sum(steps), 1.0)
    return jax.lax.stop_gradient(mean_w) * mean_reward


def disc_objective(step_costs, mask, nu, alpha, gamma: float, mode: str) -> jax.Array:
    """The discriminator's CVaR term H_α(R(D), ν) (eq. 8), whose gradient the discriminator ascends.

    mode="exact": H_α of the sampled costs, differentiated by autodiff. d(x)⁺/dx is the
    indicator 1(x > 0), held constant, so the gradient is E[1(R ≥ ν)·Σ_t γ^t ∇c_t]/(1−α), the
    exact gradient of the estimator.

    mode="paper": Appendix A.1 writes ∇_D R = (1 − γ^L)/(1 − γ)·∇_D c, i.e. it treats ∇c as
    the same at every step of a trajectory. This surrogate has exactly that gradient, with ∇c
    read as the trajectory's mean per-step gradient; its value is not H_α. (The authors'
    released code is not reproduced here; see the README.)
    """
    length = jnp.sum(mask, axis=0).astype(step_costs.dtype)
    return disc_objective_from_sums(discounted_cost(step_costs, mask, gamma),
                                    jnp.sum(jnp.where(mask, step_costs, 0.0), axis=0), length,
                                    nu, alpha, gamma, mode)


def disc_objective_from_sums(costs, cost_sums, length, nu, alpha, gamma: float, mode: str,
                             valid=None):
    """`disc_objective` from each trajectory's R (eq. 6), undiscounted cost sum and length, [B]
    each (or [E] with `valid`), which can be summed over slices of time steps."""
    if mode == "exact":
        return h_alpha(costs, nu, alpha, valid)
    if mode != "paper":
        raise ValueError(f"disc_objective: mode must be 'exact' or 'paper', got {mode!r}")
    horizon = (1.0 - gamma**length) / (1.0 - gamma)
    tail = jax.lax.stop_gradient((costs >= nu) * horizon)
    return nu + sample_mean(tail * cost_sums / jnp.maximum(length, 1.0), valid) / (1.0 - alpha)
