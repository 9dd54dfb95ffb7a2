"""The one pytree a run advances: networks, optimizer states, ν, normalizer, key, counters."""

from __future__ import annotations

from typing import Any

import jax
from brax.training.acme import running_statistics
from flax import struct


@struct.dataclass
class HParams:
    """Settings a sweep varies, kept as traced leaves so one compiled step serves all members."""

    lambda_cvar: jax.Array
    alpha: jax.Array
    disc_lr: jax.Array  # the discriminator's Adam step size
    # the variant's choices (config.VARIANTS), 1.0 or 0.0, so that one sweep trains the paper's
    # RAIL and the authors' side by side: ν's step scaled by λ_CVaR, and the discriminator's
    # CVaR term the authors' (else eq. 8's)
    nu_scale_by_lambda: jax.Array
    disc_authors: jax.Array


@struct.dataclass
class TrainState:
    policy: Any
    value: Any
    disc: Any
    value_opt: Any
    disc_opt: Any
    nu: jax.Array
    hp: HParams
    norm: running_statistics.RunningStatisticsState  # of observations: policy and value
    disc_norm: running_statistics.RunningStatisticsState  # of (obs, action): discriminator
    sampler: Any  # rollout.SegmentCarry (sampler=segments), or None
    key: jax.Array
    iteration: jax.Array
    env_steps: jax.Array
