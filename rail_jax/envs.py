"""The paper's five tasks as Brax environments on the MJX backend."""

from __future__ import annotations

import dataclasses

from brax import envs as brax_envs


@dataclasses.dataclass(frozen=True)
class Task:
    """A task of the paper's Table 1, with Gym v1's episode length."""

    brax_name: str
    episode_length: int
    iterations: int
    expert_trajectories: int
    lambda_cvar: float


# Table 1 of the paper: training iterations, expert trajectories, lambda_CVaR.
TASKS: dict[str, Task] = {
    "reacher": Task("reacher", 50, 200, 18, 0.25),
    "halfcheetah": Task("halfcheetah", 1000, 500, 25, 0.5),
    "hopper": Task("hopper", 1000, 500, 25, 0.5),
    "walker2d": Task("walker2d", 1000, 500, 25, 0.25),
    "humanoid": Task("humanoid", 1000, 1500, 240, 0.75),
}


def task(name: str) -> Task:
    if name not in TASKS:
        raise ValueError(f"unknown env {name!r}; valid: {', '.join(TASKS)}")
    return TASKS[name]


def make(name: str):
    """The Brax environment of a task, on the MJX backend, without wrappers.

    Episodes are cut at the task's length by the rollout itself, so no
    EpisodeWrapper or AutoResetWrapper is applied.
    """
    return brax_envs.get_environment(task(name).brax_name, backend="mjx")
