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


def test_a_checkpoint_from_before_a_settings_field_restores_with_the_configs_value(tmp_path,
                                                                                  reacher):
    """A state saved before HParams held the variant's flags (the shipped Hopper expert's, a
    user's older run) restores: a fresh state's flags fill in the missing fields (a resume), and
    zeros where the state given has shapes only (policies.load)."""
    import dataclasses

    from rail_jax import learner
    from rail_jax.config import Config

    cfg = Config(env="reacher", num_envs=2, segment_steps=5, variant="authors",
                 nu_scale_by_lambda=True, disc_cvar_grad="authors").resolved()
    fresh = learner.init_state(cfg, reacher, jax.random.PRNGKey(0))
    older = {f.name: getattr(fresh.hp, f.name) for f in dataclasses.fields(fresh.hp)
             if f.name not in ("nu_scale_by_lambda", "disc_authors")}
    with checkpoint.manager(tmp_path) as m:
        checkpoint.save(m, 1, fresh.replace(hp=older, iteration=jnp.int32(1)))
    restored = checkpoint.restore(tmp_path, fresh)
    assert int(restored.iteration) == 1 and type(restored.hp) is type(fresh.hp)
    assert (float(restored.hp.nu_scale_by_lambda), float(restored.hp.disc_authors)) == (1.0, 1.0)
    assert float(restored.hp.lambda_cvar) == float(fresh.hp.lambda_cvar)
    shapes = checkpoint.restore(tmp_path, jax.eval_shape(lambda: fresh))
    assert (float(shapes.hp.nu_scale_by_lambda), float(shapes.hp.disc_authors)) == (0.0, 0.0)
    # a checkpoint of today's state keeps its own values
    with checkpoint.manager(tmp_path / "now") as m:
        checkpoint.save(m, 1, fresh)
    now = checkpoint.restore(tmp_path / "now", jax.eval_shape(lambda: fresh))
    assert float(now.hp.disc_authors) == 1.0
