"""Throughput measurements, which `python -m rail_jax.bench` records: raw simulation, RAIL
training, brax's PPO and a vmapped sweep, in one process, on the same env and batch.
Per batch size B it measures
1. raw simulation: B envs, one episode length of uniform random actions in one jitted lax.scan
   over a vmapped env.step (the ceiling: nothing but the physics);
2. RAIL training (Table 1's λ_CVaR): env steps per second over whole iterations. Rollouts run
   the full episode length (rollout_stop_early=false) and the learning passes cover every step
   (time_slices=1), so each iteration simulates and learns from B × T steps, as one of a
   policy that no longer falls does;
3. brax's PPO trainer with its published settings for the env (rail_jax.ppo), B envs;
4. a K-member sweep (K = sweep_members, fewer where K × B would exceed max_sweep_envs), B envs
   each, against one member (sweep_members=0 leaves it out);
5. with several devices visible, training against the device count (1, 2, 4, ...): one run
   with its envs split over them, and the sweep spread over them;
and the seconds of each phase of an iteration (each phase jitted alone), the train step's
device memory (XLA's memory analysis of the compiled step) and the process's peak. Every timed
call follows a warm-up call on inputs of the same types, so no compilation is timed.
Measurements that run out of device memory are recorded as such.
"""

from __future__ import annotations

import time

import jax
import numpy as np

from rail_jax import demonstrations, envs, learner, members, policies, ppo
from rail_jax.config import Config, ConfigError


def _timed(fn, *args):
    t = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return out, time.perf_counter() - t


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
    best = min(_timed(run, jax.random.PRNGKey(i + 1))[1] for i in range(repeats))
    return num_envs * steps / best


def _memory_bytes(compiled) -> int | None:
    m = compiled.memory_analysis()
    if m is None:
        return None
    return int(m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes
               - m.alias_size_in_bytes)


def _steps_per_s(step, state, iterations: int, steps_per_iteration: int, **jit):
    """(env steps/s over `iterations` whole calls after one warm-up, the compiled step's memory).
    A compiled step cannot recompile: fed a state of other types it raises instead."""
    compiled = jax.jit(step, **jit).lower(state).compile()
    (state, _), _ = _timed(compiled, state)
    total = 0.0
    for _ in range(iterations):
        (state, _), dt = _timed(compiled, state)
        total += dt
    return steps_per_iteration * iterations / total, _memory_bytes(compiled)


def device_counts(visible: int) -> list[int]:
    """1, 2, 4, ... up to `visible`, and `visible` itself."""
    counts = [1 << i for i in range(visible.bit_length()) if 1 << i <= visible]
    return counts + ([visible] if counts[-1] != visible else [])


def scaling(cfg: Config, env, expert, iterations: int, sweep_members: int, per_iteration: int,
            counts: list[int] | None = None) -> list[dict]:
    """One run with its envs split over d devices and a sweep of `sweep_members` members spread
    over them, for each d of `counts` (default device_counts of the visible devices): env
    steps/s of each, the sweep's member-iterations/s, and both against d = 1. A count that
    does not split num_envs is left out of the run's figures (None). `per_iteration`: the env
    steps of one member's iteration."""
    ms = members.grid([cfg.lambda_cvar], [cfg.alpha], list(range(sweep_members)))
    rows = []
    for d in counts or device_counts(len(jax.devices())):
        row: dict = {"devices": d, "run_steps_per_s": None}
        if cfg.num_envs % d == 0:
            state = learner.init_state(cfg, env, jax.random.PRNGKey(cfg.seed))
            state, env_sharding, out_shardings = members.spread_envs(state, cfg.num_envs, d)
            step = learner.make_train_step(cfg, env, expert, env_sharding=env_sharding)
            row["run_steps_per_s"] = _steps_per_s(step, state, iterations, per_iteration,
                                                  out_shardings=out_shardings)[0]
        if sweep_members:
            states, pad = members.spread(members.init_states(cfg, env, ms), d)
            # the padding's slots are simulated but not counted
            sps = _steps_per_s(members.make_step(cfg, env, expert), states, iterations,
                               sweep_members * per_iteration,
                               out_shardings=members.sweep_out_shardings(states))[0]
            row.update(sweep_members=sweep_members, sweep_padding=pad, sweep_steps_per_s=sps,
                       sweep_member_iterations_per_s=sps / per_iteration)
        rows.append(row)
    for key in ("run_steps_per_s", "sweep_steps_per_s"):
        base = rows[0].get(key)
        for row in rows:
            if base and row.get(key):
                row[key.replace("steps_per_s", "speedup")] = row[key] / base
    return rows


def phase_seconds(cfg: Config, env, expert, iterations: int) -> dict:
    """Mean seconds of each phase of an iteration, each jitted alone (the fused step is a little
    faster than their sum)."""
    p = learner.make_phases(cfg, env, expert)
    roll, disc, value, policy, finish = (jax.jit(f) for f in p)
    state = learner.init_state(cfg, env, jax.random.PRNGKey(cfg.seed))
    totals = dict(rollout=0.0, discriminator=0.0, value=0.0, policy=0.0, other=0.0)
    for i in range(iterations + 1):  # the first pass compiles
        (state, ep), t_roll = _timed(roll, state)
        (state, step_cost, rewards, _), t_disc = _timed(disc, state, ep)
        (state, adv, _), t_value = _timed(value, state, ep, rewards)
        (state, _), t_policy = _timed(policy, state, ep, step_cost, adv)
        (state, _), t_other = _timed(finish, state, ep, step_cost)
        if i:
            for k, t in zip(totals, (t_roll, t_disc, t_value, t_policy, t_other), strict=True):
                totals[k] += t / iterations
    return totals


def ppo_steps_per_s(env_name: str, num_envs: int, train_steps: int = 1, epochs: int = 4,
                    **overrides) -> float:
    """brax PPO's own training steps/s (its `training/sps`), the median over epochs 2 to
    `epochs` of `train_steps` training steps each: the first one compiles."""
    s = ppo.settings(env_name, num_envs=num_envs, **overrides)
    sps = []
    ppo.train(env_name, num_timesteps=epochs * train_steps * ppo.steps_per_iteration(s),
              num_evals=epochs + 1, run_evals=False,
              progress_fn=lambda step, m: sps.append(float(m["training/sps"])),
              **{**overrides, "num_envs": num_envs})
    return float(np.median(sps[1:]))


def stand_in_demos(cfg: Config, env) -> learner.Demos:
    """Throughput does not depend on what the demonstrations show: where no expert is shipped,
    Table 1's number of trajectories from the untrained policy stands in."""
    state = learner.init_state(cfg, env, jax.random.PRNGKey(cfg.seed + 1))
    obs, act, _, length = policies.sample(policies.of_state(cfg, env, state),
                                          cfg.expert_trajectories, jax.random.PRNGKey(cfg.seed + 2),
                                          deterministic=False)
    return learner.Demos(obs, act, length)


def _oom(e: Exception) -> bool:
    return "RESOURCE_EXHAUSTED" in str(e) or "out of memory" in str(e).lower()


def _with_ratios(rec: dict) -> dict:
    def ratio(a, b):
        return rec[a] / rec[b] if rec.get(a) and rec.get(b) else None

    stats = jax.devices()[0].memory_stats() or {}
    return {**rec, "train_over_sim": ratio("train_steps_per_s", "sim_steps_per_s"),
            "train_over_ppo": ratio("train_steps_per_s", "ppo_steps_per_s"),
            "sweep_speedup": ratio("sweep_steps_per_s", "train_steps_per_s"),
            "process_peak_bytes_in_use": stats.get("peak_bytes_in_use")}


def measure(env_name: str, num_envs: int, iterations: int = 3, sweep_members: int = 16,
            max_sweep_envs: int = 16384, with_ppo: bool = True, with_phases: bool = True,
            with_scaling: bool = True, report=lambda rec: None) -> dict:
    """One record of the benchmark at batch size `num_envs` (see the module docstring);
    sweep_members=0 leaves the sweep out. `report` gets the record so far after each part, so
    a command cut short keeps what it measured; the parts run from the most to the least
    needed (simulation, training, sweep, PPO, phases)."""
    # whole episodes of the full length in every env: the batch is num_envs × the episode length
    cfg = Config(env=env_name, num_envs=num_envs, sampler="episodes", min_total_sa=0,
                 rollout_stop_early=False, time_slices=1).resolved()
    env, length = envs.make(env_name), envs.task(env_name).episode_length
    try:
        expert = demonstrations.for_config(cfg)
    except ConfigError:
        expert = stand_in_demos(cfg, env)
    rec: dict = {"num_envs": num_envs, "episode_length": length, "lambda_cvar": cfg.lambda_cvar}
    per_iteration = num_envs * length

    def attempt(key, fn):
        try:
            rec[key] = fn()
        except Exception as e:  # noqa: BLE001  only running out of memory is a result
            if not _oom(e):
                raise
            rec[key] = None
            rec.setdefault("out_of_memory", []).append(key)
        print(f"  {key}: {rec[key]}", flush=True)
        if key != "train":
            report(_with_ratios(rec))

    attempt("sim_steps_per_s", lambda: sim_steps_per_s(env, num_envs, length, repeats=3))
    step = learner.make_train_step(cfg, env, expert)
    state = learner.init_state(cfg, env, jax.random.PRNGKey(cfg.seed))
    attempt("train", lambda: _steps_per_s(step, state, iterations, per_iteration))
    rec["train_steps_per_s"], rec["peak_memory_bytes"] = rec.pop("train") or (None, None)
    report(_with_ratios(rec))
    if sweep_members:
        k = max(1, min(sweep_members, max_sweep_envs // num_envs))
        rec["sweep_members"] = k
        ms = members.grid([cfg.lambda_cvar], [cfg.alpha], list(range(k)))
        attempt("sweep_steps_per_s", lambda: _steps_per_s(
            members.make_step(cfg, env, expert), members.init_states(cfg, env, ms), iterations,
            k * per_iteration)[0])
    if with_ppo:
        attempt("ppo_steps_per_s", lambda: ppo_steps_per_s(env_name, num_envs))
    if with_phases:
        attempt("phase_seconds", lambda: phase_seconds(cfg, env, expert, iterations))
    if with_scaling and len(jax.devices()) > 1:
        attempt("scaling", lambda: scaling(cfg, env, expert, iterations,
                                           rec.get("sweep_members", 0), per_iteration))
    return _with_ratios(rec)
