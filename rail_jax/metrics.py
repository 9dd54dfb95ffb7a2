"""Tail-risk metrics of the paper's §3.1 and §5: VaR, CVaR, relative risk, gains in reliability.

All functions take NumPy or JAX arrays (JAX in, JAX out) and reduce over the last axis, so a
batch of samples [..., N] gives [...] results.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def _xp(x):
    return jnp if isinstance(x, jax.Array) else np


def var_cvar(costs, alpha, valid=None):
    """Paper eqs. 4–5 on an empirical sample of N costs (last axis).

    VaR_α is the ⌈αN⌉-th smallest cost, the least z with P(Z ≤ z) ≥ α. CVaR_α is
    min_ν H_α(Z, ν) (Rockafellar–Uryasev), attained at ν = VaR_α; when αN is whole it is the
    mean of the (1 − α)N largest costs. With `valid` (JAX, one axis), the sample is the valid
    entries of `costs`, N their number.
    """
    if valid is not None:
        n = jnp.maximum(jnp.sum(valid), 1)
        k = jnp.clip(jnp.ceil(alpha * n - 1e-6).astype(jnp.int32), 1, n) - 1
        var = jnp.sort(jnp.where(valid, costs, jnp.inf))[k]
        tail = jnp.sum(jnp.where(valid, jnp.maximum(costs - var, 0.0), 0.0)) / n
        return var, var + tail / (1.0 - alpha)
    xp = _xp(costs)
    costs = xp.asarray(costs)
    n = costs.shape[-1]
    # The 1e-6 keeps float error (0.9·50 = 45.000000000000004) from moving ⌈αN⌉ up by one.
    k = xp.clip(xp.ceil(xp.asarray(alpha) * n - 1e-6).astype(np.int32), 1, n) - 1
    ordered = xp.sort(costs, axis=-1)
    var = xp.take_along_axis(ordered, xp.broadcast_to(k, costs.shape[:-1])[..., None], axis=-1)
    cvar = var[..., 0] + xp.mean(xp.maximum(costs - var, 0.0), axis=-1) / (1.0 - alpha)
    return var[..., 0], cvar


def relative(agent, expert):
    """Paper eqs. 12–13: 100·(risk(E) − risk(A)) / |risk(E)|, in percent; higher is safer."""
    xp = _xp(agent)
    return 100.0 * (expert - agent) / xp.abs(expert)


def gain_in_reliability(rail_relative, gail_relative):
    """Paper eqs. 14–15: GR = relative risk of RAIL − relative risk of GAIL, in percent."""
    return rail_relative - gail_relative
