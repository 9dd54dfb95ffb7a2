"""Throughput measurements (the benchmark CLI of the sweep/benchmark issue builds on these)."""

from __future__ import annotations

import time

import jax


def sim_steps_per_s(env, num_envs: int, steps: int, repeats: int = 1) -> float:
    """Raw simulation: `num_envs` envs, `steps` uniform random actions in one jitted lax.scan over
    a vmapped env.step; the best of `repeats` timed calls after a warm-up call of the same types."""

    def run(key):
        k0, k1 = jax.random.split(key)
        state = jax.vmap(env.reset)(jax.random.split(k0, num_envs))

        def body(s, k):
            a = jax.random.uniform(k, (num_envs, env.action_size), minval=-1, maxval=1)
            s = jax.vmap(env.step)(s, a)
            return s, s.reward

        return jax.lax.scan(body, state, jax.random.split(k1, steps))[1].sum()

    run = jax.jit(run)
    run(jax.random.PRNGKey(0)).block_until_ready()
    best = float("inf")
    for i in range(repeats):
        t = time.perf_counter()
        run(jax.random.PRNGKey(i + 1)).block_until_ready()
        best = min(best, time.perf_counter() - t)
    return num_envs * steps / best
