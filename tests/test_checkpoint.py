"""Checkpoints restore where they were not saved: a GPU run's evaluated on a CPU."""

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rail_jax import checkpoint

SAVE = """
import sys, jax, jax.numpy as jnp
from rail_jax import checkpoint
on = jax.devices()[1]
state = {"w": jax.device_put(jnp.arange(6.0).reshape(2, 3), on), "n": jax.device_put(jnp.int32(3), on)}
with checkpoint.manager(sys.argv[1]) as m:
    checkpoint.save(m, 7, state)
"""


def test_restores_a_checkpoint_saved_on_another_topology(tmp_path):
    # saved on the second of two host devices: this process has one, as a CPU has after a GPU
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2",
           "JAX_PLATFORMS": "cpu"}
    subprocess.run([sys.executable, "-c", SAVE, str(tmp_path)], env=env, check=True)
    like = jax.eval_shape(lambda: {"w": jnp.zeros((2, 3)), "n": jnp.int32(0)})
    state = checkpoint.restore(tmp_path, like)
    np.testing.assert_array_equal(state["w"], np.arange(6.0).reshape(2, 3))
    assert int(state["n"]) == 3 and checkpoint.steps(tmp_path) == [7]
    with pytest.raises(FileNotFoundError, match="no checkpoint of iteration 8"):
        checkpoint.restore(tmp_path, like, 8)


def test_a_restored_state_placed_for_a_run_calls_the_fresh_states_program(tmp_path, reacher):
    """jit keys its programs by whether each argument is committed to a device: a fresh state
    is not, a restored one is, and a step's outputs follow. Placed by spread_envs (a run) or
    spread (a sweep), fresh, restored and stepped states are one signature, so a resumed run
    compiles its step once, the program a fresh run compiled. Reacher's state holds every kind
    of leaf (the env states', empty ones among them, the normalizers', the optimizers')."""
    from rail_jax import learner, members
    from rail_jax.config import Config

    cfg = Config(env="reacher", num_envs=2, segment_steps=5).resolved()
    fresh = learner.init_state(cfg, reacher, jax.random.PRNGKey(0))
    with checkpoint.manager(tmp_path) as m:
        checkpoint.save(m, 1, fresh)
    restored = checkpoint.restore(tmp_path, fresh)
    assert not all(x.committed for x in jax.tree.leaves(fresh)), "the case this guards"
    step = jax.jit(lambda s: jax.tree.map(lambda x: x, s))
    run = [members.spread_envs(s, cfg.num_envs)[0] for s in (fresh, restored)]
    sweep = [members.spread(jax.tree.map(lambda x: x[None], s))[0] for s in (fresh, restored)]
    for placed in (run, sweep):
        stepped = step(placed[1])
        for s in (*placed, stepped):
            step(s)
        assert step._cache_size() == 1
        step = jax.jit(lambda s: jax.tree.map(lambda x: x, s))
