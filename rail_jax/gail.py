"""The GAIL discriminator's loss and the cost it defines (paper eqs. 3 and 8)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


def step_cost(logits):
    """c(s, a) = log D_π(s, a) ≤ 0; the policy's GAIL reward is −c = −log D_π ≥ 0."""
    return jax.nn.log_sigmoid(logits)


class Sums(NamedTuple):
    """One side's sums over its valid pairs: log-likelihood of its label, D's entropy, pairs D
    labels right, and their number."""

    log_lik: jax.Array
    entropy: jax.Array
    correct: jax.Array
    count: jax.Array


def bernoulli_entropy(logits):
    p = jax.nn.sigmoid(logits)
    return -(p * jax.nn.log_sigmoid(logits) + (1.0 - p) * jax.nn.log_sigmoid(-logits))


def side_sums(logits, mask, from_policy: bool) -> Sums:
    """Sums of one side: policy pairs are labelled D_π = 1 (logit > 0), expert pairs 0."""
    sign = 1.0 if from_policy else -1.0

    def total(x):
        return jnp.sum(jnp.where(mask, x, 0.0))

    return Sums(total(jax.nn.log_sigmoid(sign * logits)), total(bernoulli_entropy(logits)),
                total((sign * logits > 0).astype(logits.dtype)), jnp.sum(mask).astype(logits.dtype))


def loss_from_sums(policy: Sums, expert: Sums, ent_coef: float):
    """Negative of eq. 3's inner objective, E_π[log D] + E_πE[log(1 − D)], minus an entropy
    bonus on D's predictions (openai/imitation's regularizer). Returns (loss, accuracy)."""
    def mean(a, b):
        return a / jnp.maximum(b, 1)

    log_lik = mean(policy.log_lik, policy.count) + mean(expert.log_lik, expert.count)
    entropy = mean(policy.entropy + expert.entropy, policy.count + expert.count)
    accuracy = 0.5 * (mean(policy.correct, policy.count) + mean(expert.correct, expert.count))
    return -log_lik - ent_coef * entropy, accuracy
