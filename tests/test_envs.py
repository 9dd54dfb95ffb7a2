import os
from importlib import metadata
from pathlib import Path

import jax
import pytest

import rail_jax
from rail_jax import envs


def test_unknown_env_lists_valid_ones():
    with pytest.raises(ValueError, match="reacher, halfcheetah, hopper, walker2d, humanoid"):
        envs.task("ant")


@pytest.mark.parametrize("name", ["hopper", "walker2d", "halfcheetah"])
def test_task_uses_its_solver_setting(name):
    sys = envs.make(name).sys
    assert (int(sys.opt.iterations), int(sys.opt.ls_iterations)) == envs.TASKS[name].solver


def test_observation_size_is_brax_s_without_its_eager_reset(reacher):
    # a real reset's observation (jitted: brax's own property resets eagerly, 30 s here)
    assert envs.observation_size(reacher) == jax.jit(reacher.reset)(jax.random.PRNGKey(0)).obs.shape[-1] == 11
    maps = Path("/proc/self/maps")
    if not maps.exists():
        pytest.skip("counts Linux memory mappings")
    count = lambda: len(maps.read_text().splitlines())  # noqa: E731
    before = count()
    for _ in range(5):
        envs.reset_shapes.__wrapped__(reacher)  # uncached, to count its own mappings
    assert count() - before < 50  # brax's property kept about 190 more on every read


def test_observation_size_is_kept_per_env():
    env = envs.make("reacher")
    assert envs.make("reacher") is env
    envs.observation_size(env)
    with pytest.MonkeyPatch.context() as m:  # a second trace of the reset would raise
        m.setattr(env, "reset", lambda *a: pytest.fail("traced the reset again"))
        assert envs.observation_size(env) == 11


def test_table1_presets():
    assert {n: (t.iterations, t.expert_trajectories, t.lambda_cvar) for n, t in envs.TASKS.items()} == {
        "reacher": (200, 18, 0.25), "halfcheetah": (500, 25, 0.5), "hopper": (500, 25, 0.5),
        "walker2d": (500, 25, 0.25), "humanoid": (1500, 240, 0.75)}
    assert envs.TASKS["reacher"].episode_length == 50
    assert all(t.episode_length == 1000 for n, t in envs.TASKS.items() if n != "reacher")


def test_xla_flags_turn_the_cpu_scheduler_off_only_under_jaxlib_0_10():
    off = "--xla_cpu_enable_concurrency_optimized_scheduler=false"
    assert rail_jax.xla_flags("", "0.10.2") == off
    assert rail_jax.xla_flags("--xla_dump_to=/tmp/x", "0.10.2") == f"--xla_dump_to=/tmp/x {off}"
    assert rail_jax.xla_flags("", "0.11.2") == ""
    mine = "--xla_cpu_enable_concurrency_optimized_scheduler=true"
    assert rail_jax.xla_flags(mine, "0.10.2") == mine
    # importing rail_jax, before jax started its backend, applied it to this process
    if rail_jax.xla_flags("", metadata.version("jaxlib")):
        assert "--xla_cpu_enable_concurrency_optimized_scheduler=" in os.environ["XLA_FLAGS"]


def test_building_an_env_keeps_mujocos_warnings_but_brax_models_own(capfd):
    import mujoco

    envs.make.__wrapped__("halfcheetah")  # its brax model sets the deprecated settotalmass
    assert capfd.readouterr().err == ""
    with envs._without_brax_model_warnings():
        mujoco.get_mju_user_warning()("a warning of the user's own")
    assert "WARNING: a warning of the user's own" in capfd.readouterr().err
    assert mujoco.get_mju_user_warning() is None  # MuJoCo's own handler again
