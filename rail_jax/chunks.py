"""Sums over a batch of B envs × T steps one slice of time steps at a time, so that the
gradient and Fisher-vector passes of the value and policy updates hold one slice's activations
rather than the whole batch's (about 6 KB a sample for the policy's linearized KL gradient:
27 GiB for Hopper at 4096 envs × 1000 steps).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp


def count(length: int, num_envs: int, max_samples: int) -> int:
    """The fewest slices, dividing the episode length, of at most `max_samples` samples each
    (one step a slice if even that is larger)."""
    return next(c for c in range(1, length + 1)
                if length % c == 0 and (length // c) * num_envs <= max_samples or c == length)


def chunked_sum(fn: Callable, data, chunks: int):
    """Σ_k fn(data_k) over `chunks` equal slices of the leading (time) axis of every leaf of
    `data`; fn returns a pytree of sums. Each slice's intermediates are recomputed, not stored,
    when the sum is differentiated or linearized (jax.checkpoint), so memory holds one slice's.
    chunks=1 is fn(data)."""
    if chunks == 1:
        return fn(data)
    split = jax.tree.map(lambda a: a.reshape(chunks, a.shape[0] // chunks, *a.shape[1:]), data)
    return jax.tree.map(lambda x: jnp.sum(x, axis=0), jax.lax.map(jax.checkpoint(fn), split))
