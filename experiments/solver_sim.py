"""Raw MJX simulation speed of one env with its model's solver settings and with 1/4 iterations.

    python experiments/solver_sim.py [env=hopper] [num_envs=2048] [steps=200]

Uniform random actions, one jitted lax.scan over a vmapped env.step, timed after a warm-up call.
"""

import sys

from brax import envs as brax_envs

from rail_jax import envs
from rail_jax.bench import sim_steps_per_s

if __name__ == "__main__":
    kw = dict(a.split("=", 1) for a in sys.argv[1:])
    name, b, t = kw.get("env", "hopper"), int(kw.get("num_envs", 2048)), int(kw.get("steps", 200))
    model_default = brax_envs.get_environment(envs.task(name).brax_name, backend="mjx")
    fast = brax_envs.get_environment(envs.task(name).brax_name, backend="mjx")
    fast.sys = fast.sys.tree_replace({"opt.iterations": 1, "opt.ls_iterations": 4})
    for label, env in (("model", model_default), ("iter1_ls4", fast)):
        sps = sim_steps_per_s(env, b, t)
        print(f"{name} {label}: {sps:,.0f} steps/s, {b / sps * 1e3:.2f} ms/step", flush=True)
