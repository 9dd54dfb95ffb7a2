import pytest

from rail_jax import envs


def test_unknown_env_lists_valid_ones():
    with pytest.raises(ValueError, match="reacher, halfcheetah, hopper, walker2d, humanoid"):
        envs.task("ant")


@pytest.mark.parametrize("name", ["hopper", "walker2d", "halfcheetah"])
def test_task_uses_its_solver_setting(name):
    sys = envs.make(name).sys
    assert (int(sys.opt.iterations), int(sys.opt.ls_iterations)) == envs.TASKS[name].solver


def test_table1_presets():
    assert {n: (t.iterations, t.expert_trajectories, t.lambda_cvar) for n, t in envs.TASKS.items()} == {
        "reacher": (200, 18, 0.25), "halfcheetah": (500, 25, 0.5), "hopper": (500, 25, 0.5),
        "walker2d": (500, 25, 0.25), "humanoid": (1500, 240, 0.75)}
    assert envs.TASKS["reacher"].episode_length == 50
    assert all(t.episode_length == 1000 for n, t in envs.TASKS.items() if n != "reacher")
