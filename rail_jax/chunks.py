"""Sums over a batch of B envs × T steps one slice of time steps at a time, so that the
gradient and Fisher-vector passes of the value and policy updates hold one slice's activations
rather than the whole batch's (about 6 KB a sample for the policy's linearized KL gradient:
27 GiB for Hopper at 4096 envs × 1000 steps), and so that slices past the longest episode of
the batch are skipped: early in training Hopper's episodes last tens of its 1000 steps, and the
passes over the padding cost as much as those over the steps.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp


def count(length: int, num_envs: int, max_samples: int, at_least: int = 1) -> int:
    """The fewest slices, at least `at_least` and dividing the episode length, of at most
    `max_samples` samples each (one step a slice if even that is larger)."""
    return next(c for c in range(min(at_least, length), length + 1)
                if length % c == 0 and (length // c) * num_envs <= max_samples or c == length)


def live(mask, chunks: int, axis_name: str | None = None):
    """How many leading slices of the [T, B] `mask` hold a valid step. Episodes start at step 0
    and end once, so every slice after them is empty. Under a sweep's vmap the count is the
    largest over members, which keeps the skipping test unbatched."""
    steps = jnp.sum(jnp.any(mask, axis=1)).astype(jnp.int32)
    n = -(-steps // (mask.shape[0] // chunks))
    return n if axis_name is None else jax.lax.pmax(n, axis_name)


def chunked_sum(fn: Callable, data, chunks: int, live=None):
    """Σ_k fn(data_k) over `chunks` equal slices of the leading (time) axis of every leaf of
    `data`; fn returns a pytree of sums. Each slice's intermediates are recomputed, not stored,
    when the sum is differentiated or linearized (jax.checkpoint), so memory holds one slice's.
    With `live` (see `live`), slices from that index on are taken to sum to zero and skipped;
    fn must weight its terms by the mask for that to hold. chunks=1 is fn(data)."""
    if chunks == 1:
        return fn(data)
    split = jax.tree.map(lambda a: a.reshape(chunks, a.shape[0] // chunks, *a.shape[1:]), data)
    body = jax.checkpoint(fn)
    if live is None:
        sums = jax.lax.map(body, split)
    else:
        empty = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype),
                             jax.eval_shape(fn, jax.tree.map(lambda a: a[0], split)))
        sums = jax.lax.map(lambda kd: jax.lax.cond(kd[0] < live, body, lambda _: empty, kd[1]),
                           (jnp.arange(chunks), split))
    return jax.tree.map(lambda x: jnp.sum(x, axis=0), sums)
