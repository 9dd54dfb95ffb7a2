"""What the learner makes of the demonstrations: openai/imitation's subsampling, the flat
batch of expert pairs the discriminator sees, and the statistics normalizers start from."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from brax.training.acme import running_statistics


def subsample(demos, every: int, seed: int = 0):
    """Every `every`-th pair of each demonstration, from an offset drawn uniformly in
    [0, every) per trajectory, as openai/imitation's `load_dataset` (data_subsamp_freq) does;
    its offsets come from a fixed RandomState(0), so a sweep's members and every seed see the
    same pairs. A demonstration shorter than its offset contributes none. `demos` is a
    learner.Demos (obs [N, T, Do], act [N, T, Da], length [N]); the result is one too,
    right-padded to ⌈T / every⌉ steps. every=1 returns `demos` itself."""
    if every == 1:
        return demos
    obs, act, length = (np.asarray(x) for x in demos)
    n, t = obs.shape[:2]
    start = np.random.RandomState(seed).randint(0, every, size=n)
    # picked[i, j] = step start_i + j·every of trajectory i, valid while it is < length_i
    steps = start[:, None] + every * np.arange(-(-t // every))[None, :]
    valid = steps < length[:, None]
    rows = np.arange(n)[:, None]
    index = np.where(valid, steps, 0)
    zero = lambda x: np.where(valid[..., None], x[rows, index], 0).astype(x.dtype)  # noqa: E731
    return type(demos)(jnp.asarray(zero(obs)), jnp.asarray(zero(act)),
                       jnp.asarray(valid.sum(1).astype(length.dtype)))


# tanh(u) of float32 rounds to ±1 for |u| > 9; atanh of the clamped value keeps such a pair finite
_TANH_EDGE = 1.0 - 1e-6


def unsquash(demos, squash: str):
    """The demonstrations' actions in the imitator's action space (Config.action_squash): under
    tanh, atanh of the env actions, which undoes the squash of brax PPO's tanh-Gaussian experts
    (the Gaussian samples up to float rounding); under clip, as they are."""
    if squash == "clip":
        return demos
    act = jnp.arctanh(jnp.clip(jnp.asarray(demos.act), -_TANH_EDGE, _TANH_EDGE))
    return demos._replace(act=act)


def flat(demos):
    """The demonstrations as one batch of pairs: obs [N·T, Do], act [N·T, Da], valid [N·T]."""
    n, t = demos.obs.shape[:2]
    mask = jnp.arange(t)[None, :] < demos.length[:, None]
    return demos.obs.reshape(n * t, -1), demos.act.reshape(n * t, -1), mask.reshape(-1)


@jax.jit
def statistics(x, valid):
    """brax running statistics of the `valid` rows of x [N, D], as if updated from zero."""
    state = running_statistics.init_state(jnp.zeros((x.shape[-1],), jnp.float32))
    state = running_statistics.update(state, x, weights=valid.astype(jnp.float32))
    # brax keeps std_eps a Python float, which a jitted step returns weakly typed: the next
    # iteration's signature would differ from the first's, and the step compile twice
    return state.replace(std_eps=jnp.asarray(state.std_eps, jnp.float32))
