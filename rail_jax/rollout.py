"""B complete episodes at once: one loop over a vmapped env.step (Algorithm 1, line 3)."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp


class Episodes(NamedTuple):
    """Time-major [T, B, ...] batch of B episodes cut at T steps."""

    obs: jax.Array  # s_t, zeroed where mask is False
    action: jax.Array  # the Gaussian sample a_t (unclipped), for log-probabilities
    env_action: jax.Array  # a_t clipped to the action box: what the env and D see
    mean: jax.Array  # the behaviour policy's mean at s_t, for the KL
    log_std: jax.Array
    reward: jax.Array  # true env reward
    terminated: jax.Array  # the episode ended at step t by the env (not by the horizon)
    mask: jax.Array  # step t happened: the episode had not ended before t
    final_obs: jax.Array  # [B, Do] s_T, for the value bootstrap at the horizon

    @property
    def returns(self):
        return jnp.sum(jnp.where(self.mask, self.reward, 0.0), axis=0)

    @property
    def lengths(self):
        return jnp.sum(self.mask, axis=0)


def rollout(env, act_fn: Callable, key: jax.Array, num_envs: int, length: int,
            stop_early: bool = False, axis_name: str | None = None) -> Episodes:
    """Runs `num_envs` episodes of at most `length` steps.

    act_fn(obs [B, Do], key) -> (action, mean, log_std) samples actions for the whole batch.
    Envs keep stepping after they terminate (brax has no per-env stop), and those steps are
    masked out; their observations are zeroed so that nothing downstream sees a diverged state.
    stop_early=True stops stepping once every episode has ended (a lax.while_loop writing into
    preallocated buffers; the steps it skips are masked anyway), which early in training, when
    episodes last tens of steps, saves most of the simulation. Both give the same valid steps.
    Under `jax.vmap(..., axis_name=axis_name)` (a sweep's members) the loop runs until every
    member's episodes have ended: the shared stop test keeps the step counter unbatched, where a
    per-member one would make vmap select between old and new copies of every buffer each step.
    """
    reset_key, scan_key = jax.random.split(key)
    state = jax.vmap(env.reset)(jax.random.split(reset_key, num_envs))
    alive = jnp.ones((num_envs,), bool)
    keys = jax.random.split(scan_key, length)

    def step(carry, k):
        state, alive = carry
        obs = jnp.where(alive[:, None], state.obs, 0.0)
        action, mean, log_std = act_fn(obs, k)
        env_action = jnp.clip(action, -1.0, 1.0)
        state = jax.vmap(env.step)(state, env_action)
        done = state.done > 0
        out = (obs, action, env_action, mean, log_std, jnp.where(alive, state.reward, 0.0),
               alive & done, alive)
        return (state, alive & ~done), out

    if stop_early:
        # The reset state differs from a stepped one in weak types; one step makes the carry's
        # types those the loop body returns.
        (state, alive), first = step((state, alive), keys[0])
        bufs = jax.tree.map(lambda x: jnp.zeros((length,) + x.shape, x.dtype).at[0].set(x), first)

        def body(c):
            t, carry, bufs = c
            carry, out = step(carry, keys[t])
            return t + 1, carry, jax.tree.map(lambda b, x: b.at[t].set(x), bufs, out)

        def running(c):
            any_alive = jnp.any(c[1][1])
            if axis_name is not None:
                any_alive = jax.lax.psum(any_alive.astype(jnp.int32), axis_name) > 0
            return (c[0] < length) & any_alive

        _, (state, alive), out = jax.lax.while_loop(
            running, body, (jnp.int32(1), (state, alive), bufs))
    else:
        (state, alive), out = jax.lax.scan(step, (state, alive), keys)
    final_obs = jnp.where(alive[:, None], state.obs, 0.0)
    return Episodes(*out, final_obs=final_obs)
