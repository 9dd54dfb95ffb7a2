"""Trained policies, whichever trainer made them, as act functions for our rollout.

A run directory of `rail_jax.train` (config.json + orbax checkpoints) and an expert directory of
`rail_jax.expert` (expert.json + brax PPO checkpoints) load alike; demonstrations and
evaluation roll both out the same way.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from rail_jax import checkpoint, envs, learner
from rail_jax.config import Config, ConfigError, from_dict
from rail_jax.rollout import rollout


class Agent(NamedTuple):
    env_name: str
    env: object
    params: Any  # what act reads; passed traced, so one compiled rollout serves every agent of an arch
    # act(params, deterministic) -> act_fn(obs [B, Do], key) -> (action, mean, log_std)
    act: Callable
    config: Config | None  # the run's config, for rail_jax.train runs
    arch: tuple  # agents with equal arch have interchangeable act functions

    def act_fn(self, deterministic: bool) -> Callable:
        return self.act(self.params, deterministic)


def of_state(cfg: Config, env, state) -> Agent:
    nets = learner.make_nets(cfg, env)
    return Agent(cfg.env, env, state, lambda st, det: learner.make_act_fn(nets, st, det), cfg,
                 ("rail_jax", cfg.env, cfg.hidden, cfg.policy_std))


def _brax_ppo(run_dir: Path, meta: dict) -> Agent:
    """brax's default PPO networks (what rail_jax.expert trains) with the last checkpoint's
    parameters. brax's own load_policy cannot read back the config it writes (brax 0.14.2)."""
    from brax.training.acme import running_statistics
    from brax.training.agents.ppo import checkpoint as ppo_checkpoint
    from brax.training.agents.ppo import networks as ppo_networks

    last = sorted((run_dir / "checkpoints").glob("[0-9]" * 12))
    if not last:
        raise ConfigError(f"expert: {run_dir} holds no checkpoint")
    env = envs.make(meta["env"])
    net = ppo_networks.make_ppo_networks(envs.observation_size(env), env.action_size,
                                         preprocess_observations_fn=running_statistics.normalize)
    make_policy = ppo_networks.make_inference_fn(net)

    def act(params, deterministic):
        policy = make_policy(params, deterministic=deterministic)

        def act_fn(obs, key):
            # Only the action is used outside TRPO; a tanh-Gaussian has no mean/log-std of ours.
            a, _ = policy(obs, key)
            return a, a, jnp.zeros_like(a)

        return act_fn

    return Agent(meta["env"], env, ppo_checkpoint.load(last[-1]), act, None,
                 ("brax_ppo", meta["env"]))


def load(run_dir: str | Path, step: int | None = None) -> Agent:
    """The policy of a run or expert directory's last checkpoint, or of a run's checkpoint of
    iteration `step`."""
    run_dir = Path(run_dir).absolute()  # orbax refuses relative checkpoint paths
    if (run_dir / "expert.json").is_file():
        if step is not None:
            raise ConfigError(f"{run_dir} is an expert; only its last checkpoint loads")
        return _brax_ppo(run_dir, json.loads((run_dir / "expert.json").read_text()))
    try:
        cfg = from_dict(json.loads((run_dir / "config.json").read_text()))
    except (OSError, ValueError, TypeError) as e:
        raise ConfigError(f"expert: cannot read {run_dir / 'config.json'} ({e})") from None
    env = envs.make(cfg.env)
    try:
        # shapes only: restoring needs no freshly initialized parameters
        like = jax.eval_shape(lambda: learner.init_state(cfg, env, jax.random.PRNGKey(0)))
        state = checkpoint.restore(run_dir, like, step)
    except FileNotFoundError as e:
        raise ConfigError(str(e)) from None
    if state is None:
        raise ConfigError(f"expert: {run_dir} holds no checkpoint")
    return of_state(cfg, env, state)


_ROLLOUTS: dict = {}


def _rollout_fn(agent: Agent, n: int, deterministic: bool, returns_only: bool = False):
    """rollout(params, key) for the agent's arch, compiled once per (arch, n, mode) and kept:
    evaluating the members of a sweep and their expert, each twice, otherwise compiled a
    1,000-step MJX rollout fourteen times (over 400 s for Hopper on an H100)."""
    spec = (agent.arch, n, deterministic, returns_only)
    if spec not in _ROLLOUTS:
        length = envs.task(agent.env_name).episode_length
        env, act = agent.env, agent.act

        def run(params, key):
            ep = rollout(env, act(params, deterministic), key, n, length, True)
            return ep.returns if returns_only else ep

        _ROLLOUTS[spec] = jax.jit(run)
    return functools.partial(_ROLLOUTS[spec], agent.params)


def returns(agent: Agent, n: int, key: jax.Array, deterministic: bool, chunk: int | None = None):
    """True returns of n episodes, rolled out `chunk` at a time to bound memory (by default
    4,096 on a GPU, which 1,024 envs leave half idle, and 1,024 elsewhere)."""
    chunk = chunk or (4096 if jax.default_backend() == "gpu" else 1024)
    size = min(n, chunk)
    run = _rollout_fn(agent, size, deterministic, returns_only=True)
    keys = jax.random.split(key, -(-n // size))
    return np.concatenate([np.asarray(run(k)) for k in keys])[:n]


def sample(agent: Agent, n: int, key: jax.Array, deterministic: bool):
    """n full episodes as NumPy, batch-major and right-padded: (obs, env actions, rewards, lengths)."""
    ep = _rollout_fn(agent, n, deterministic)(key)
    mask = np.asarray(ep.mask).T
    swap = lambda x: np.asarray(x).swapaxes(0, 1)  # noqa: E731  time-major -> batch-major
    return (swap(ep.obs) * mask[..., None], swap(ep.env_action) * mask[..., None],
            swap(ep.reward) * mask, mask.sum(1))
