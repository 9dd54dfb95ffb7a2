"""Policy, value function and discriminator as init/apply pairs (paper §4: 100-100 tanh MLPs).

Each `apply` takes the observation normalizer's statistics first, as brax's networks do, so
that every network sees observations standardized by the same running statistics.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from brax.training import networks as brax_networks
from brax.training.acme import running_statistics
from flax import linen

Params = Any


class Network(NamedTuple):
    init: Callable[[jax.Array], Params]
    apply: Callable[..., jax.Array]


def _mlp(out_size: int, hidden: Sequence[int]) -> linen.Module:
    return brax_networks.MLP(layer_sizes=list(hidden) + [out_size], activation=linen.tanh)


def make_policy(obs_size: int, act_size: int, hidden: Sequence[int], std: str,
                log_std_init: float = 0.0) -> Network:
    """Gaussian policy; `apply` returns (mean, log_std), each [..., act_size].

    std="network": the MLP outputs mean and log-std (2·act_size outputs, as the paper's §4
    describes), the latter offset by log_std_init. std="param": a state-independent log-std
    vector, as in openai/imitation, starting at log_std_init (its init_logstdev, 0 there).
    """
    if std not in ("network", "param"):
        raise ValueError(f"policy_std must be 'network' or 'param', got {std!r}")
    out = 2 * act_size if std == "network" else act_size
    mlp = _mlp(out, hidden)

    def init(key):
        params = {"mlp": mlp.init(key, jnp.zeros((1, obs_size)))}
        if std == "param":
            params["log_std"] = jnp.full((act_size,), log_std_init, jnp.float32)
        return params

    def apply(norm, params, obs):
        h = mlp.apply(params["mlp"], running_statistics.normalize(obs, norm))
        if std == "network":
            return h[..., :act_size], h[..., act_size:] + log_std_init
        return h, jnp.broadcast_to(params["log_std"], h.shape)

    return Network(init, apply)


def make_value(obs_size: int, hidden: Sequence[int]) -> Network:
    """V(s, t/T): openai/imitation feeds the value function the scaled time step as well,
    which it needs because episodes are cut at a fixed length."""
    mlp = _mlp(1, hidden)

    def init(key):
        return mlp.init(key, jnp.zeros((1, obs_size + 1)))

    def apply(norm, params, obs, time_frac):
        x = jnp.concatenate([running_statistics.normalize(obs, norm), time_frac[..., None]], -1)
        return mlp.apply(params, x)[..., 0]

    return Network(init, apply)


def make_discriminator(obs_size: int, act_size: int, hidden: Sequence[int],
                       input_norm: bool = False) -> Network:
    """D(s, a) as a logit: sigmoid(logit) is D_π, the probability that (s, a) came from the
    policy rather than the expert. input_norm=True: `apply`'s statistics are of the pair
    (s, a) and standardize both, as openai/imitation's discriminator does; else they are the
    observation statistics and actions enter raw."""
    mlp = _mlp(1, hidden)

    def init(key):
        return mlp.init(key, jnp.zeros((1, obs_size + act_size)))

    def apply(norm, params, obs, act):
        if input_norm:
            x = running_statistics.normalize(jnp.concatenate([obs, act], -1), norm)
        else:
            x = jnp.concatenate([running_statistics.normalize(obs, norm), act], -1)
        return mlp.apply(params, x)[..., 0]

    return Network(init, apply)


def gaussian_log_prob(mean, log_std, x):
    z = (x - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * jnp.log(2 * jnp.pi), axis=-1)


def gaussian_kl(mean0, log_std0, mean1, log_std1):
    """KL(N0 || N1) of diagonal Gaussians, summed over action dimensions."""
    var0, var1 = jnp.exp(2 * log_std0), jnp.exp(2 * log_std1)
    return jnp.sum(log_std1 - log_std0 + (var0 + (mean0 - mean1) ** 2) / (2 * var1) - 0.5, axis=-1)


def gaussian_entropy(log_std):
    return jnp.sum(log_std + 0.5 * jnp.log(2 * jnp.pi * jnp.e), axis=-1)
