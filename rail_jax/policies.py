"""Trained policies, whichever trainer made them, as act functions for our rollout.

A run directory of `rail_jax.train` (config.json + orbax checkpoints) and an expert directory of
`rail_jax.expert` (expert.json + brax PPO checkpoints) load alike; demonstrations and
evaluation roll both out the same way.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from rail_jax import checkpoint, envs, learner
from rail_jax.config import Config, ConfigError, from_dict
from rail_jax.rollout import SQUASH, rollout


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
                 ("rail_jax", cfg.env, cfg.hidden, cfg.policy_std, cfg.action_squash))


def _brax_ppo(run_dir: Path, meta: dict, key: str = "expert") -> Agent:
    """brax's default PPO networks (what rail_jax.expert trains) with the last checkpoint's
    parameters. brax's own load_policy cannot read back the config it writes (brax 0.14.2)."""
    from brax.training.acme import running_statistics
    from brax.training.agents.ppo import checkpoint as ppo_checkpoint
    from brax.training.agents.ppo import networks as ppo_networks

    last = sorted((run_dir / "checkpoints").glob("[0-9]" * 12))
    if not last:
        raise ConfigError(f"{key}: {run_dir} holds no checkpoint")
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


def load(run_dir: str | Path, step: int | None = None, key: str = "expert") -> Agent:
    """The policy of a run or expert directory's last checkpoint that restores (a damaged newer
    one is skipped with a warning), or of a run's checkpoint of iteration `step`. Errors are
    ConfigErrors naming `key`, the setting that named the directory."""
    run_dir = Path(run_dir).absolute()  # orbax refuses relative checkpoint paths
    if (run_dir / "expert.json").is_file():
        if step is not None:
            raise ConfigError(f"{run_dir} is an expert; only its last checkpoint loads")
        return _brax_ppo(run_dir, json.loads((run_dir / "expert.json").read_text()), key)
    try:
        cfg = from_dict(json.loads((run_dir / "config.json").read_text()))
    except (OSError, ValueError, TypeError) as e:
        raise ConfigError(f"{key}: cannot read {run_dir / 'config.json'} ({e})") from None
    env = envs.make(cfg.env)
    # shapes only: restoring needs no freshly initialized parameters
    like = jax.eval_shape(lambda: learner.init_state(cfg, env, jax.random.PRNGKey(0)))
    try:
        if step is None:
            state, _ = checkpoint.restore_newest(run_dir, like,
                                                 warn=lambda w: print(w, file=sys.stderr))
        else:
            state = checkpoint.restore(run_dir, like, step)
    except (FileNotFoundError, ValueError) as e:
        raise ConfigError(f"{key}: {e}") from None
    if state is None:
        raise ConfigError(f"{key}: {run_dir} holds no checkpoint")
    return of_state(cfg, env, state)


_ROLLOUTS: dict = {}


def _rollout_fn(agent: Agent, n: int, deterministic: bool, returns_only: bool = False,
                members: int = 0):
    """rollout(params, key) for the agent's arch, compiled once per (arch, n, mode, members) and
    kept: an evaluation of a sweep's members and their expert would otherwise compile the same
    long MJX rollout again for each agent. With members > 0 it takes that many agents' params
    and keys, stacked, and rolls them out side by side."""
    spec = (agent.arch, n, deterministic, returns_only, members)
    if spec not in _ROLLOUTS:
        length = envs.task(agent.env_name).episode_length
        env, act = agent.env, agent.act
        # a brax expert's actions are tanh-squashed already: clipping leaves them as they are
        squash = SQUASH[agent.config.action_squash if agent.config else "clip"]
        # one stop test for all members: a per-member one would make vmap select between old
        # and new copies of the whole loop state every step
        axis = "members" if members else None

        def run(params, key):
            ep = rollout(env, act(params, deterministic), key, n, length, True, axis_name=axis,
                         squash=squash)
            return ep.returns if returns_only else ep

        _ROLLOUTS[spec] = jax.jit(jax.vmap(run, axis_name=axis) if members else run)
    return _ROLLOUTS[spec]


def returns(agent: Agent, n: int, key: jax.Array, deterministic: bool, chunk: int | None = None):
    """True returns of n episodes, rolled out `chunk` at a time to bound memory (by default
    4,096 on a GPU, which 1,024 envs leave half idle, and 1,024 elsewhere)."""
    return returns_of([agent], n, [key], deterministic, chunk)[0]


def returns_of(agents: list[Agent], n: int, keys: list, deterministic: bool,
               chunk: int | None = None, batch: int | None = None) -> list[np.ndarray]:
    """returns(agents[i], n, keys[i], ...) for each i, the agents (all of one arch) rolled out
    side by side, vmapped, up to `batch` envs at once (by default 16,384 on a GPU and 1,024
    elsewhere; four Humanoid chunks of 4,096). One by one, the 240 checkpoints a forty-seed
    sweep evaluates at last=3 were 480 rollouts of 1,000 sequential steps, most too small to
    fill the GPU. Equal agents with equal
    keys score equal episodes; against `returns` alone the vmapped arithmetic may round
    differently."""
    if len({a.arch for a in agents}) != 1:
        raise ValueError(f"returns_of: agents of one arch, got {sorted({a.arch for a in agents})}")
    gpu = jax.default_backend() == "gpu"
    size = min(n, chunk or (4096 if gpu else 1024))
    n_chunks = -(-n // size)
    group = min(len(agents), max(1, (batch or (16384 if gpu else 1024)) // size))
    run = _rollout_fn(agents[0], size, deterministic, True, group if group > 1 else 0)
    out = []
    for g in range(0, len(agents), group):
        part = agents[g:g + group]
        ks = [jax.random.split(k, n_chunks) for k in keys[g:g + group]]
        if group == 1:
            out.append(np.concatenate([np.asarray(run(part[0].params, k)) for k in ks[0]])[:n])
            continue
        pad = group - len(part)  # the last group filled with copies, so one program serves all
        params = jax.tree.map(lambda *x: jnp.stack(x), *[a.params for a in part + part[-1:] * pad])
        ks = jnp.stack(ks + ks[-1:] * pad)
        r = np.concatenate([np.asarray(run(params, ks[:, c])) for c in range(n_chunks)], axis=1)
        out += list(r[:len(part), :n])
    return out


def sample(agent: Agent, n: int, key: jax.Array, deterministic: bool):
    """n full episodes as NumPy, batch-major and right-padded: (obs, env actions, rewards, lengths)."""
    ep = _rollout_fn(agent, n, deterministic)(agent.params, key)
    mask = np.asarray(ep.mask).T
    swap = lambda x: np.asarray(x).swapaxes(0, 1)  # noqa: E731  time-major -> batch-major
    return (swap(ep.obs) * mask[..., None], swap(ep.env_action) * mask[..., None],
            swap(ep.reward) * mask, mask.sum(1))
