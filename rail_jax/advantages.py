"""Generalized advantage estimation (Schulman et al. 2016) over masked, time-major batches."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def gae(rewards, values, bootstrap, terminated, mask, gamma: float, lam: float):
    """Advantages and value targets, all [T, B] except bootstrap [B].

    values[t] = V(s_t); bootstrap = V(s_T), used where an episode is still running at the
    horizon T (a time-limit cut, not a termination). A terminated step has no successor value
    and stops the backward recursion, so the masked-out steps after it never leak in.
    """
    keep = 1.0 - terminated.astype(values.dtype)
    next_values = keep * jnp.concatenate([values[1:], bootstrap[None]], axis=0)
    return gae_from_next(rewards, values, next_values, terminated, mask, gamma, lam)


def gae_from_next(rewards, values, next_values, ends, mask, gamma: float, lam: float):
    """`gae` given each step's successor value, [T, B] all: next_values[t] = V(s_{t+1}) of
    the same episode (0 after a termination), and `ends` marks the steps after which the
    backward recursion restarts, so that episodes run back to back in one column stay apart."""
    keep = 1.0 - ends.astype(values.dtype)
    deltas = rewards + gamma * next_values - values

    def backward(carry, x):
        delta, k, m = x
        adv = jnp.where(m, delta + gamma * lam * k * carry, 0.0)
        return adv, adv

    _, adv = jax.lax.scan(backward, jnp.zeros_like(values[0]), (deltas, keep, mask), reverse=True)
    return adv, jnp.where(mask, adv + values, 0.0)


def gae_segments(rewards, values, next_values, terminated, ends, gamma: float, lam: float):
    """`gae` over a segment of steps of envs that persist across segments, [T, B] all:
    next_values[t] = V(s_{t+1}) of the state the step reached (before any reset). A
    termination has no successor value; a time-limit end and the segment's last step bootstrap
    from it; the recursion restarts after every end, so episodes in one column stay apart."""
    next_values = jnp.where(terminated, 0.0, next_values)
    return gae_from_next(rewards, values, next_values, ends, jnp.ones(values.shape, bool),
                         gamma, lam)


def standardize(x, mask):
    """(x − mean)/std over the valid entries; invalid entries become 0."""
    n = jnp.maximum(jnp.sum(mask), 1)
    mean = jnp.sum(jnp.where(mask, x, 0.0)) / n
    std = jnp.sqrt(jnp.sum(jnp.where(mask, (x - mean) ** 2, 0.0)) / n)
    return jnp.where(mask, (x - mean) / (std + 1e-8), 0.0)
