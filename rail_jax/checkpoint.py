"""Orbax checkpoints of the TrainState under <run>/checkpoints, indexed by iteration."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import numpy as np
import orbax.checkpoint as ocp
from brax.training.types import UInt64


def manager(run_dir: str | Path, max_to_keep: int = 3) -> ocp.CheckpointManager:
    """The checkpoints of a run directory. Over several processes each process's manager is its
    own (orbax would otherwise wait for all at every save and restore): process 0 saves the
    gathered state, any process restores it."""
    me = jax.process_index()
    alone = ocp.options.MultiprocessingOptions(primary_host=me, active_processes={me})
    return ocp.CheckpointManager(
        Path(run_dir).absolute() / "checkpoints",
        options=ocp.CheckpointManagerOptions(
            max_to_keep=max_to_keep, create=True,
            multiprocessing_options=(alone if jax.process_count() > 1
                                     else ocp.options.MultiprocessingOptions())),
    )


def _without_empty(tree):
    """`tree` with its zero-size arrays (an MJX state has several) as None: orbax cannot save
    them, and they hold nothing to restore."""
    return jax.tree.map(lambda x: None if x.size == 0 else x, tree)


def _with_empty(tree, like):
    """`tree` restored, its Nones back as the zero-size arrays of `like`."""
    return jax.tree.map(lambda y, x: jax.numpy.zeros(x.shape, x.dtype) if y is None and x is not None
                        else y, tree, like, is_leaf=lambda y: y is None)


def _numpy(tree):
    """`tree`'s leaves as numpy arrays. brax's UInt64 (a normalizer's count) turns whatever it
    is given into jax.Arrays, which orbax refuses to save from one process of several, so
    its nodes become dicts of the same fields: the same tree on disk."""
    return jax.tree.map(lambda x: {"hi": np.asarray(x.hi), "lo": np.asarray(x.lo)}
                        if isinstance(x, UInt64) else np.asarray(x), tree,
                        is_leaf=lambda x: isinstance(x, UInt64))


def save(mngr: ocp.CheckpointManager, step: int, state) -> None:
    """Saves a state (held on the host, or on this process's devices)."""
    mngr.save(step, args=ocp.args.StandardSave(_without_empty(_numpy(state))))
    mngr.wait_until_finished()


def steps(run_dir: str | Path) -> list[int]:
    """The iterations a run holds checkpoints of, oldest first."""
    with manager(run_dir) as mngr:
        return sorted(mngr.all_steps())


def delete_after(run_dir: str | Path, step: int) -> None:
    """Removes a run's checkpoints of iterations after `step`."""
    with manager(run_dir) as mngr:
        for s in [s for s in mngr.all_steps() if s > step]:
            mngr.delete(s)


def restore(run_dir: str | Path, like, step: int | None = None):
    """The checkpoint of iteration `step` (by default the last one) of a run, shaped like
    `like` (a freshly initialized state, or its jax.eval_shape); None if the run has none."""
    with manager(run_dir) as mngr:
        step = mngr.latest_step() if step is None else step
        if step is None:
            return None
        if step not in mngr.all_steps():
            raise FileNotFoundError(f"{run_dir}: no checkpoint of iteration {step} "
                                    f"(it holds {sorted(mngr.all_steps())})")
        # Without a sharding orbax takes the saved one, which fails on another platform (a
        # GPU run's checkpoints restored on a CPU: "Topology mismatch"); jax.eval_shape has none.
        here = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
        abstract = jax.tree.map(lambda x: jax.ShapeDtypeStruct(
            x.shape, x.dtype, sharding=getattr(x, "sharding", None) or here), like)
        abstract, added = _older_hparams(mngr, step, abstract)
        restored = mngr.restore(step, args=ocp.args.StandardRestore(_without_empty(abstract)))
        return _with_empty(_with_hparams(restored, like, added), like)


def _older_hparams(mngr, step: int, abstract):
    """(abstract, added): a checkpoint written before a field of the state's `hp` (HParams)
    existed lacks it, so `abstract` restores the fields it holds, as a dict; `added` names the
    rest (empty for a checkpoint of today's state, or a tree with no `hp`)."""
    hp = getattr(abstract, "hp", None)
    if hp is None or not dataclasses.is_dataclass(hp):
        return abstract, ()
    # the manager reads an item's metadata only once it has saved or restored it
    item = Path(mngr.directory) / str(step) / "default"
    saved = ocp.StandardCheckpointHandler().metadata(item).tree.get("hp", {})
    names = [f.name for f in dataclasses.fields(hp)]
    added = tuple(n for n in names if n not in saved)
    if not added:
        return abstract, ()
    return abstract.replace(hp={n: getattr(hp, n) for n in names if n in saved}), added


def _with_hparams(restored, like, added: tuple):
    """`restored` with its `hp` an HParams again, the `added` fields taken from `like` (the
    config's values when it is a fresh state, zeros when it has shapes only)."""
    if not added:
        return restored
    fill = {n: getattr(like.hp, n) for n in added}
    fill = {n: v if isinstance(v, jax.Array) else jax.numpy.zeros(v.shape, v.dtype)
            for n, v in fill.items()}
    return restored.replace(hp=type(like.hp)(**restored.hp, **fill))


def restore_newest(run_dir: str | Path, like, warn=None):
    """(state, iteration) of the newest checkpoint of a run that restores, shaped like `like`;
    (None, None) if the run holds none. A damaged one (a partial copy, a full disk) costs that
    checkpoint, not the run: `warn(message)` is told which was skipped, and why. Raises
    ValueError naming the run if checkpoints exist and none restores."""
    held = steps(run_dir)
    errors = []
    for step in reversed(held):
        try:
            return restore(run_dir, like, step), step
        except Exception as e:  # noqa: BLE001  orbax raises many kinds for a damaged file
            errors.append(f"{step} ({type(e).__name__}: {str(e).splitlines()[0][:120]})")
            if warn is not None:
                warn(f"warning: checkpoint {step} of {run_dir} does not restore "
                     f"({type(e).__name__}); trying the one before it")
    if held:
        raise ValueError(f"{run_dir}: no checkpoint restores: {'; '.join(errors)}")
    return None, None
