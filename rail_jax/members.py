"""A population of runs trained as one program: λ_CVaR, α, the discriminator's step size, the
variant (the paper's RAIL or the authors') and the seed are traced leaves of each member's
TrainState, so `jax.vmap(train_step)` steps every member at once; shape-setting settings
(num_envs, episode length, network sizes) are shared."""

from __future__ import annotations

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from rail_jax import learner
from rail_jax.config import VARIANTS, Config, ConfigError

MEMBERS = "members"  # the vmapped axis of a sweep
ENVS = "envs"  # the env axis of one run spread over devices


@dataclasses.dataclass(frozen=True)
class Member:
    lambda_cvar: float
    alpha: float
    seed: int
    disc_lr: float | None = None  # None: the config's
    variant: str | None = None  # a key of config.VARIANTS; None: the config's own keys


def grid(lambdas, alphas, seeds, disc_lrs=(None,), variants=(None,)) -> list[Member]:
    """Every combination, but GAIL once a seed: at λ_CVaR = 0 the variants train alike (only ν,
    which then acts on nothing, moves differently), so λ = 0 takes the first variant only."""
    return [Member(lam, a, s, lr, v)
            for lam, a, lr, v, s in itertools.product(lambdas, alphas, disc_lrs, variants, seeds)
            if lam != 0 or v == variants[0]]


def member_config(cfg: Config, m: Member) -> Config:
    """The config a member trains by, as if it were a run of its own."""
    cfg = dataclasses.replace(cfg, lambda_cvar=m.lambda_cvar, alpha=m.alpha, seed=m.seed,
                              disc_lr=cfg.disc_lr if m.disc_lr is None else m.disc_lr)
    if m.variant is not None:
        cfg = dataclasses.replace(cfg, variant=m.variant, **VARIANTS[m.variant])
    return cfg


def check_members(cfg: Config, ms: list[Member]) -> None:
    """ConfigError unless the members can share one program: what differs between them must be
    a traced leaf. ν₀ = VaR of the first batch (nu_init=none) and the discriminator terms
    `paper` and `none` are compiled in, so every member has them or none does."""
    cs = [member_config(cfg, m) for m in ms]
    for key, shared in (("nu_init", lambda c: c.nu_init is None),
                        ("disc_cvar_grad", lambda c: c.disc_cvar_grad in ("paper", "none")
                         and c.disc_cvar_grad)):
        if len({shared(c) for c in cs}) > 1:
            raise ConfigError(f"{key}: the members differ in {key}="
                              f"{sorted({str(getattr(c, key)) for c in cs})}, which one program "
                              f"cannot mix; sweep them apart")


def init_states(cfg: Config, env, ms: list[Member]):
    cfg = cfg.resolved()
    check_members(cfg, ms)
    keys = jnp.stack([jax.random.PRNGKey(m.seed) for m in ms])
    hp = stack([learner.hparams(member_config(cfg, m)) for m in ms])
    nu0 = stack([learner.nu_start(member_config(cfg, m)) for m in ms])
    return jax.vmap(lambda k, h, n: learner.init_state(cfg, env, k, h, n))(keys, hp, nu0)


def make_step(cfg: Config, env, expert=None, ms: list[Member] | None = None):
    """Every member's train step at once: states stacked on a leading axis -> (states, metrics).
    With the members `ms`, the program is compiled from the settings they share (a member's
    variant may change the config's nu_init and disc_cvar_grad: check_members)."""
    if ms:
        cfg = member_config(cfg.resolved(), ms[0])
    return jax.vmap(learner.make_train_step(cfg, env, expert, axis_name=MEMBERS),
                    axis_name=MEMBERS)


def member(states, i: int):
    """Member i of stacked states."""
    return jax.tree.map(lambda x: x[i], states)


def stack(states: list):
    return jax.tree.map(lambda *x: jnp.stack(x), *states)


def placed_devices(devices: int | None = None) -> list:
    """The devices a run or sweep is spread over: the first `devices` of them (None: all). In a
    run over several processes (rail_jax.distributed), every device of every process."""
    every = jax.devices()
    if jax.process_count() > 1:
        if devices not in (None, len(every)):
            raise ConfigError(f"devices: a run over {jax.process_count()} processes spreads over "
                              f"every device of each ({len(every)}); leave devices= out")
        return every
    return every[:min(len(every) if devices is None else devices, len(every))]


def spread(states, devices: int | None = None):
    """Stacked states placed over `devices` devices (placed_devices), members split along
    the mesh's one axis; XLA partitions the vmapped step the same way, so each device steps
    its own members and only the rollout's stop test (a psum over members) crosses devices.
    A member count that does not divide evenly is padded with copies of the last member,
    whose results are dropped. Returns (states, padding)."""
    mesh_devices = placed_devices(devices)
    n_dev = len(mesh_devices)
    n = int(np.asarray(states.iteration).shape[0])
    if n_dev <= 1:
        return _committed(states, mesh_devices[0]), 0
    pad = -n % n_dev
    if pad:
        states = jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], pad, 0)]), states)
    sharding = NamedSharding(Mesh(np.asarray(mesh_devices), (MEMBERS,)), PartitionSpec(MEMBERS))
    return jax.device_put(_host_if_several_processes(states), sharding), pad


def sweep_out_shardings(states):
    """`jax.jit`'s out_shardings for the step of states placed by `spread`: states and metrics
    stay split by member as they came in, so the step never compiles again for another layout;
    None for states on one device."""
    sharding = states.iteration.sharding
    if not isinstance(sharding, NamedSharding):
        return None
    return jax.tree.map(lambda x: x.sharding, states), sharding


def spread_envs(state, num_envs: int, devices: int | None = None):
    """One run's state placed over `devices` devices (placed_devices): the segments sampler's
    env states split along the mesh's one axis, everything else replicated. With the returned
    `env_sharding` given to `learner.make_train_step` (fresh resets are split the same way, so
    the episodes samplers split too) and `out_shardings` to `jax.jit`, XLA partitions the step
    so that each device simulates its own envs and every sum over the batch (the
    discriminator's, value's and policy's gradients, the normalizers' statistics, the
    Fisher-vector products and CG's dot products, the line search's surrogate and KL, ν's
    gradient and the batch's VaR/CVaR) becomes an all-reduce: the update is the one-device
    update of the whole batch, up to the order of float sums. Returns (state, env_sharding,
    out_shardings), the last two None on one device."""
    mesh_devices = env_devices(num_envs, devices)
    n_dev = len(mesh_devices)
    if n_dev <= 1:
        return _committed(state, mesh_devices[0]), None, None
    mesh = Mesh(np.asarray(mesh_devices), (ENVS,))
    env_sharding, replicated = NamedSharding(mesh, PartitionSpec(ENVS)), NamedSharding(mesh, PartitionSpec())
    state = _host_if_several_processes(state)
    placed = jax.device_put(state, replicated)
    if state.sampler is not None:
        placed = placed.replace(sampler=jax.device_put(state.sampler, env_sharding))
    shardings = jax.tree.map(lambda x: x.sharding, placed)
    return placed, env_sharding, (shardings, replicated)


def env_devices(num_envs: int, devices: int | None = None) -> list:
    """The devices (placed_devices) a run's `num_envs` envs split over; ConfigError if they do
    not split evenly. Cheap, so a run checks it before it builds its env and state."""
    mesh_devices = placed_devices(devices)
    if num_envs % len(mesh_devices):
        raise ConfigError(f"num_envs={num_envs} does not split evenly over {len(mesh_devices)} "
                          f"devices; set num_envs to a multiple of it, or devices=")
    return mesh_devices


def _committed(tree, device):
    """`tree` committed to `device`, every leaf. jit keys its programs by whether each argument
    is committed: a fresh state is not, one restored from a checkpoint is (orbax places it),
    and a step's outputs are when any input was, so without this a resumed run compiled its
    step twice (restored, then stepped) and never hit the fresh run's cached program."""
    return jax.device_put(tree, device)


def _host_if_several_processes(tree):
    """Over several processes, a global array is made from host values (every process holds
    the same ones), not from a local device's array."""
    return jax.device_get(tree) if jax.process_count() > 1 else tree
