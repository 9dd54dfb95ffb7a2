"""The GAIL discriminator's loss and the cost it defines (paper eqs. 3 and 8)."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def step_cost(logits):
    """c(s, a) = log D_π(s, a) ≤ 0; the policy's GAIL reward is −c = −log D_π ≥ 0."""
    return jax.nn.log_sigmoid(logits)


def _masked_mean(x, mask):
    return jnp.sum(jnp.where(mask, x, 0.0)) / jnp.maximum(jnp.sum(mask), 1)


def bernoulli_entropy(logits):
    p = jax.nn.sigmoid(logits)
    return -(p * jax.nn.log_sigmoid(logits) + (1.0 - p) * jax.nn.log_sigmoid(-logits))


def disc_loss(policy_logits, policy_mask, expert_logits, expert_mask, ent_coef: float):
    """Negative of eq. 3's inner objective, E_π[log D] + E_πE[log(1 − D)], minus an entropy
    bonus on D's predictions (openai/imitation's regularizer). Returns (loss, accuracy)."""
    log_lik = _masked_mean(jax.nn.log_sigmoid(policy_logits), policy_mask) + _masked_mean(
        jax.nn.log_sigmoid(-expert_logits), expert_mask
    )
    n = jnp.sum(policy_mask) + jnp.sum(expert_mask)
    entropy = (
        jnp.sum(jnp.where(policy_mask, bernoulli_entropy(policy_logits), 0.0))
        + jnp.sum(jnp.where(expert_mask, bernoulli_entropy(expert_logits), 0.0))
    ) / jnp.maximum(n, 1)
    accuracy = 0.5 * (
        _masked_mean(policy_logits > 0, policy_mask) + _masked_mean(expert_logits < 0, expert_mask)
    )
    return -log_lik - ent_coef * entropy, accuracy
