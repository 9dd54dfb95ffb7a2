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
