"""A population of runs trained as one program: λ_CVaR, α and the seed are traced leaves of
each member's TrainState, so `jax.vmap(train_step)` steps every member at once; shape-setting
settings (num_envs, episode length, network sizes) are shared."""

from __future__ import annotations

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from rail_jax import learner
from rail_jax.config import Config

MEMBERS = "members"  # the vmapped axis of a sweep


@dataclasses.dataclass(frozen=True)
class Member:
    lambda_cvar: float
    alpha: float
    seed: int


def grid(lambdas, alphas, seeds) -> list[Member]:
    return [Member(lam, a, s) for lam, a, s in itertools.product(lambdas, alphas, seeds)]


def init_states(cfg: Config, env, ms: list[Member]):
    keys = jnp.stack([jax.random.PRNGKey(m.seed) for m in ms])
    lams = jnp.array([m.lambda_cvar for m in ms], jnp.float32)
    alphas = jnp.array([m.alpha for m in ms], jnp.float32)
    return jax.vmap(lambda k, lam, a: learner.init_state(cfg, env, k, lam, a))(keys, lams, alphas)


def make_step(cfg: Config, env, expert=None):
    """Every member's train step at once: states stacked on a leading axis -> (states, metrics)."""
    return jax.vmap(learner.make_train_step(cfg, env, expert, axis_name=MEMBERS),
                    axis_name=MEMBERS)


def member(states, i: int):
    """Member i of stacked states."""
    return jax.tree.map(lambda x: x[i], states)


def stack(states: list):
    return jax.tree.map(lambda *x: jnp.stack(x), *states)


def spread(states, devices: int | None = None):
    """Stacked states placed over `devices` local devices (None: all), members split along
    the mesh's one axis; XLA partitions the vmapped step the same way, so each device steps
    its own members and only the rollout's stop test (a psum over members) crosses devices.
    A member count that does not divide evenly is padded with copies of the last member,
    whose results are dropped. Returns (states, padding)."""
    local = jax.local_devices()
    n_dev = min(len(local) if devices is None else devices, len(local))
    n = int(np.asarray(states.iteration).shape[0])
    if n_dev <= 1:
        return states, 0
    pad = -n % n_dev
    if pad:
        states = jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], pad, 0)]), states)
    sharding = NamedSharding(Mesh(np.asarray(local[:n_dev]), (MEMBERS,)), PartitionSpec(MEMBERS))
    return jax.device_put(states, sharding), pad
