"""One program over several processes (several hosts, or processes of one host): jax.distributed
joins them, every process runs the same jitted step on its share of a global device mesh, and
process 0 alone writes the run directory.

Every process computes the same initial state from the seed and reads the same demonstrations,
so placing host values on the global mesh needs no exchange; what the host loop reads back
(metrics, checkpoints) is gathered to every process, which all must call together.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.experimental import multihost_utils

from rail_jax.config import Config, ConfigError


def initialize(cfg: Config) -> None:
    """jax.distributed.initialize from cfg's coordinator / num_processes / process_id (auto:
    jax's own detection of a cluster, SLURM, Open MPI, ...), before anything else touches a
    device; nothing without a coordinator, or when already joined."""
    if cfg.coordinator is None or jax.distributed.is_initialized():
        return
    # CPU devices of several processes talk through gloo; GPUs through NCCL either way.
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    try:
        if cfg.coordinator == "auto":
            jax.distributed.initialize()
        else:  # config.validate checked that num_processes and process_id come with it
            jax.distributed.initialize(cfg.coordinator, cfg.num_processes, cfg.process_id)
    except (RuntimeError, ValueError) as e:
        raise ConfigError(f"coordinator: cannot join {cfg.coordinator} ({e})") from None


def is_writer() -> bool:
    """Whether this process writes the run directory (process 0)."""
    return jax.process_index() == 0


def to_host(tree):
    """`tree`'s arrays as numpy on this process, whole: a global array sharded over several
    processes is gathered (a collective: every process calls it at the same point)."""
    if jax.process_count() == 1:
        return jax.device_get(tree)
    return jax.tree.map(np.asarray, multihost_utils.process_allgather(tree, tiled=True))


def barrier(name: str) -> None:
    """Waits until every process got here (no-op in one process)."""
    if jax.process_count() > 1:
        multihost_utils.sync_global_devices(name)


def agree(value: int) -> int:
    """The largest of every process's `value` (a collective): the host loop's decisions (a
    signal received, a time limit passed) must be the same in all, or their steps part."""
    if jax.process_count() == 1:
        return value
    return int(np.max(multihost_utils.process_allgather(np.asarray(value, np.int32))))
