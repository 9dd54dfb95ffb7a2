"""Brax's PPO trainer on the project's tasks: the reference for throughput (benchmark) and for
expert quality.

brax 0.14.2's trainers call `jax.device_put_replicated`, which jax 0.10 removed; `patch_brax`
puts back a replacement with the same meaning (a leading device axis, one copy per device),
only where jax lacks it.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from rail_jax import envs

# PPO settings of brax's training colab (reacher, halfcheetah, humanoid). The colab trains hopper
# and walker2d with SAC; for those, the PPO settings of its earlier version as collected in
# RobertTLange/gymnax-blines (episode length restored to 1000, timesteps not doubled).
# action_repeat is 1 throughout (brax: reacher 4, hopper 2, walker2d 3): the demonstrations are
# sampled, and the imitator acts, at every env step, so the expert must be trained that way, and
# the benchmark compares trainers that query their policy equally often.
PUBLISHED = {
    "reacher": dict(num_timesteps=50_000_000, reward_scaling=5, action_repeat=1, unroll_length=50,
                    num_minibatches=32, num_updates_per_batch=8, discounting=0.95,
                    learning_rate=3e-4, entropy_cost=1e-3, num_envs=2048, batch_size=256),
    "halfcheetah": dict(num_timesteps=50_000_000, reward_scaling=1, action_repeat=1,
                        unroll_length=20, num_minibatches=32, num_updates_per_batch=8,
                        discounting=0.95, learning_rate=3e-4, entropy_cost=1e-3, num_envs=2048,
                        batch_size=512),
    "hopper": dict(num_timesteps=100_000_000, reward_scaling=5, action_repeat=1, unroll_length=20,
                   num_minibatches=32, num_updates_per_batch=8, discounting=0.999,
                   learning_rate=6e-4, entropy_cost=1e-2, num_envs=2048, batch_size=256),
    "walker2d": dict(num_timesteps=100_000_000, reward_scaling=10, action_repeat=1,
                     unroll_length=50, num_minibatches=32, num_updates_per_batch=8,
                     discounting=0.98, learning_rate=3e-4, entropy_cost=1e-2, num_envs=2048,
                     batch_size=256),
    "humanoid": dict(num_timesteps=50_000_000, reward_scaling=0.1, action_repeat=1,
                     unroll_length=10, num_minibatches=32, num_updates_per_batch=8,
                     discounting=0.97, learning_rate=3e-4, entropy_cost=1e-3, num_envs=2048,
                     batch_size=1024),
}


def device_put_replicated(x, devices):
    """x with a leading axis of len(devices), one copy on each device (the removed jax API)."""
    # The mesh axis carries brax's pmap axis name ('i' in all its trainers): jax keys a pmapped
    # function's compilation on the mesh of its inputs, so an epoch fed these arrays first and its
    # own outputs (mesh 'i') after would compile twice; the second compile once passed for brax's
    # steady-state speed in the benchmark.
    mesh = Mesh(np.asarray(devices), ("i",))
    sharding = NamedSharding(mesh, PartitionSpec("i"))

    def put(a):
        a = jnp.asarray(a)
        return jax.device_put(jnp.broadcast_to(a, (len(devices),) + a.shape), sharding)

    return jax.tree.map(put, x)


def patch_brax() -> None:
    try:
        jax.device_put_replicated  # noqa: B018
    except AttributeError:
        jax.device_put_replicated = device_put_replicated


def settings(env_name: str, **overrides) -> dict:
    """The published settings for `env_name`, with `overrides`; the batch must split into
    minibatches of whole environments, as brax asserts."""
    envs.task(env_name)  # an unknown name is an error listing the valid ones
    s = {**PUBLISHED[env_name], **overrides}
    if (s["batch_size"] * s["num_minibatches"]) % s["num_envs"]:
        raise ValueError(f"ppo: batch_size × num_minibatches = "
                         f"{s['batch_size'] * s['num_minibatches']} is not a multiple of "
                         f"num_envs = {s['num_envs']}")
    return s


def steps_per_iteration(s: dict) -> int:
    """Env steps of one brax PPO training step (one unroll of every minibatch)."""
    return s["batch_size"] * s["unroll_length"] * s["num_minibatches"] * s["action_repeat"]


def train(env_name: str, seed: int = 0, progress_fn=lambda *a: None, **overrides):
    """brax.training.agents.ppo.train on our env (MJX, the task's solver and episode length);
    returns brax's (make_policy, params, metrics)."""
    patch_brax()
    from brax.training.agents.ppo import train as ppo

    s = settings(env_name, **overrides)
    fn = functools.partial(ppo.train, episode_length=envs.task(env_name).episode_length,
                           normalize_observations=True, seed=seed, progress_fn=progress_fn, **s)
    return fn(environment=envs.make(env_name))
