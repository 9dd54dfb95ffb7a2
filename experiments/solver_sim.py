"""MJX solver settings of one env: the model's own against 1 iteration / 4 line-search steps.

    python experiments/solver_sim.py [env=hopper] [num_envs=2048] [steps=200] [fidelity=false]
        [candidates=1:4]

`candidates` are ITERATIONS:LINE_SEARCH settings to compare with the model's own. Speed: uniform
random actions, one jitted lax.scan over a vmapped env.step, timed after a warm-up
call. Fidelity (fidelity=true): the states a near-converged solver (100 iterations, 100
line-search steps, tolerance 1e-10) visits under random actions are stepped once more by each
setting with the same action; the error of each setting's next velocities against the
near-converged ones, relative to their mean magnitude, is the one-step error that setting adds.
"""

import dataclasses
import json
import sys

import jax
import jax.numpy as jnp
from brax import envs as brax_envs

from rail_jax import envs
from rail_jax.envs import TASKS
from rail_jax.options import at_least, help_text, option, parse, wants_help
from rail_jax.speed import sim_steps_per_s

CONVERGED = "100:100"


def make(name: str, setting: str):
    """The env with solver `setting`: "model" (its own) or "ITERATIONS:LINE_SEARCH"."""
    env = brax_envs.get_environment(envs.task(name).brax_name, backend="mjx")
    if setting != "model":
        it, ls = map(int, setting.split(":"))
        env.sys = env.sys.tree_replace({"opt.iterations": it, "opt.ls_iterations": ls,
                                        **({"opt.tolerance": 1e-10} if setting == CONVERGED else {})})
    return env


def one_step_errors(name: str, num_envs: int, steps: int, settings: list[str]) -> dict:
    ref = make(name, CONVERGED)
    k0, k1 = jax.random.split(jax.random.PRNGKey(0))
    acts = jax.random.uniform(k1, (steps, num_envs, ref.action_size), minval=-1, maxval=1)

    def visit(s, a):
        return jax.vmap(ref.step)(s, a), s

    _, states = jax.jit(lambda s: jax.lax.scan(visit, s, acts))(
        jax.vmap(ref.reset)(jax.random.split(k0, num_envs)))
    flat = jax.tree.map(lambda x: x.reshape((steps * num_envs,) + x.shape[2:]), states)
    flat_acts = acts.reshape(-1, ref.action_size)
    qvel = {s: jax.jit(jax.vmap(make(name, s).step))(flat, flat_acts).pipeline_state.qvel
            for s in settings + [CONVERGED]}
    scale = float(jnp.mean(jnp.abs(qvel[CONVERGED])))
    return {s: float(jnp.mean(jnp.abs(qvel[s] - qvel[CONVERGED]))) / scale for s in settings}


@dataclasses.dataclass(frozen=True)
class Args:
    env: str = option("hopper", "the task", choices=tuple(TASKS))
    num_envs: int = option(2048, "parallel envs", check=at_least(1))
    steps: int = option(200, "steps timed", check=at_least(1))
    candidates: str = option("1:4", "solver settings ITERATIONS:LS_ITERATIONS, comma-separated")
    fidelity: bool = option(False, "also the one-step qvel error of each against a converged solve")


if __name__ == "__main__":
    if wants_help(sys.argv[1:]):
        print(help_text("python experiments/solver_sim.py", Args))
        sys.exit(0)
    a = parse(Args, sys.argv[1:])
    name, b, t = a.env, a.num_envs, a.steps
    settings = ["model"] + a.candidates.split(",")
    for s in settings:
        sps = sim_steps_per_s(make(name, s), b, t)
        print(f"{name} {s}: {sps:,.0f} steps/s, {b / sps * 1e3:.2f} ms/step", flush=True)
    if a.fidelity:
        print(json.dumps({"env": name, "one_step_relative_qvel_error":
                          one_step_errors(name, b, t, settings)}))
