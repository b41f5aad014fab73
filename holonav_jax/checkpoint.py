"""Orbax checkpoints of the whole training state, keyed by the update count.

Saves are synchronous and atomic (orbax writes a temporary folder and renames it), so a crash or a
Ctrl-C never leaves a half-written checkpoint as the latest one; the last `keep` are kept.
"""

from __future__ import annotations

import contextlib
import logging
from pathlib import Path
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

MISMATCHES_SHOWN = 3  # leaves named in the error when a checkpoint's arrays do not fit the configuration


ITEM = "default"  # the folder orbax writes a single-item checkpoint's arrays to, inside the step's folder


class CheckpointError(RuntimeError):
    """No usable checkpoint (missing, or unreadable / not matching the configuration)."""


class Store:
    """The run's orbax checkpoints in `directory`, one per saved update number, the last `keep` kept."""

    def __init__(self, directory: Path, keep: int):
        self.directory = Path(directory).absolute()
        self._manager: ocp.CheckpointManager | None = None
        self._keep = keep

    @property
    def manager(self) -> ocp.CheckpointManager:
        if self._manager is None:  # created lazily: a failed resume must not create folders
            options = ocp.CheckpointManagerOptions(max_to_keep=self._keep, create=True,
                                                   enable_async_checkpointing=False)
            self._manager = ocp.CheckpointManager(self.directory, options=options)
        return self._manager

    def save(self, step: int, state: Any) -> None:
        """Save `state` as update `step` and wait until it is on disk (written atomically by orbax)."""
        self.manager.save(step, args=ocp.args.StandardSave(state))
        self.manager.wait_until_finished()

    def latest_step(self) -> int | None:
        """The update number of the newest complete checkpoint, None when there is none."""
        if not self.directory.is_dir():
            return None
        return self.manager.latest_step()

    def restore_latest(self, abstract_state: Any, shardings: Any, lacking: dict[str, Any] | None = None) -> Any:
        """The latest checkpoint restored into the structure, dtypes and shardings of `abstract_state`
        (`lacking` as for `restore`)."""
        step = self.latest_step()
        if step is None:
            raise CheckpointError(f"no checkpoint in {self.directory}")
        return self.restore(step, abstract_state, shardings, lacking)

    def restore(self, step: int, abstract_state: Any, shardings: Any, lacking: dict[str, Any] | None = None) -> Any:
        """Checkpoint `step` restored into the structure, dtypes and shardings of `abstract_state`.

        `lacking` (dotted leaf name -> array of that leaf's shape and dtype) holds values for leaves that
        a checkpoint written by older code may lack (numbers that joined the state since, which that code
        compiled in from the same config): such a checkpoint is restored with them filled in. A checkpoint
        that lacks any other leaf, or holds one `abstract_state` has not, cannot be restored."""
        if not self.directory.is_dir() or step not in self.manager.all_steps():
            kept = sorted(self.manager.all_steps()) if self.directory.is_dir() else []
            raise CheckpointError(f"no checkpoint {step} in {self.directory} (kept: {kept or 'none'})")
        target = jax.tree_util.tree_map(lambda a, s: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=s),
                                        abstract_state, shardings)
        misfits = self.misfitting_leaves(step, abstract_state)
        if misfits:
            shown = "; ".join(misfits[:MISMATCHES_SHOWN]) + (f"; and {len(misfits) - MISMATCHES_SHOWN} more"
                                                              if len(misfits) > MISMATCHES_SHOWN else "")
            raise CheckpointError(f"checkpoint {self.directory / str(step)} does not fit this configuration: "
                                  f"{len(misfits)} arrays differ in shape or dtype ({shown})")
        try:
            return self.manager.restore(step, args=ocp.args.StandardRestore(target))
        except Exception as err:  # noqa: BLE001 - orbax raises many kinds; all mean "unusable"
            older = None
            if "tree structures do not match" in str(err) and lacking:
                older = self._restore_filling(step, target, lacking)
            if older is not None:
                return older
            hint = ""
            if "tree structures do not match" in str(err):
                hint = ("; its training state has another structure: written by an older holonav_jax (the state "
                        "gained fields on 2026-12-14) or another configuration. Its policy can still be "
                        "evaluated")
            raise CheckpointError(f"checkpoint {self.directory / str(step)} cannot be restored "
                                  f"({type(err).__name__}: {str(err).splitlines()[0][:300]}){hint}") from None

    def _restore_filling(self, step: int, target: Any, lacking: dict[str, Any]) -> Any | None:
        """Checkpoint `step` restored in its own structure, its leaves put into `target`'s (abstract
        arrays with shardings) by name and the ones it lacks taken from `lacking`; None when it lacks a
        leaf that `lacking` has not, or holds one that `target` has not."""
        path = self.directory / str(step) / ITEM
        try:
            stored = ocp.StandardCheckpointHandler().metadata(path).tree
        except Exception:  # noqa: BLE001 - unreadable metadata: the caller reports the restore's error
            return None
        wanted = {leaf_name(p): leaf for p, leaf in jax.tree_util.tree_leaves_with_path(target)}
        have = {leaf.name for leaf in jax.tree_util.tree_leaves(stored)}
        if not have <= wanted.keys() or not wanted.keys() - have <= lacking.keys():
            return None
        own = jax.tree_util.tree_map(lambda leaf: wanted[leaf.name], stored)
        restore_args = jax.tree_util.tree_map(lambda t: ocp.ArrayRestoreArgs(sharding=t.sharding), own)
        try:
            with _without_context_warnings():
                restored = ocp.PyTreeCheckpointer().restore(
                    path, args=ocp.args.PyTreeRestore(item=own, restore_args=restore_args))
        except Exception:  # noqa: BLE001
            return None
        by_name = {leaf_name(p): x for p, x in jax.tree_util.tree_leaves_with_path(restored)}
        leaves = []
        for name, want in wanted.items():
            value = by_name.get(name)
            if value is None:
                value = jax.device_put(np.asarray(lacking[name], want.dtype), want.sharding)
                if value.shape != want.shape:
                    return None
            leaves.append(value)
        return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(target), leaves)

    def misfitting_leaves(self, step: int, abstract_state: Any) -> list[str]:
        """'name: shape dtype in the checkpoint, shape dtype wanted' for each array of checkpoint `step`
        whose shape or dtype differs from the same-named leaf of `abstract_state`; empty when all fit.

        Read from the checkpoint's metadata before restoring, because orbax fails such a restore deep in
        its asynchronous reads (and leaves un-awaited coroutines behind). Leaves present on one side only,
        or metadata that cannot be read, are left to the restore, which reports a structure mismatch.
        """
        try:
            stored = ocp.StandardCheckpointHandler().metadata(self.directory / str(step) / ITEM)
        except Exception:  # noqa: BLE001 - unreadable metadata: the restore itself says why
            return []
        have = {leaf.name: (tuple(leaf.shape), np.dtype(leaf.dtype)) for leaf in jax.tree_util.tree_leaves(stored)
                if hasattr(leaf, "shape") and hasattr(leaf, "name")}
        misfits = []
        for path, leaf in jax.tree_util.tree_leaves_with_path(abstract_state):
            name = leaf_name(path)
            want = (tuple(leaf.shape), np.dtype(leaf.dtype))
            if name in have and have[name] != want:
                (shape, dtype), (want_shape, want_dtype) = have[name], want
                misfits.append(f"{name}: {shape} {dtype} in the checkpoint, {want_shape} {want_dtype} wanted")
        return misfits

    def restore_params(self, abstract_params: Any, sharding: Any, step: int | None = None) -> Any:
        """Only the `params` entry of checkpoint `step` (None: the latest), what a policy needs, placed
        with `sharding`.

        A partial restore: the rest of the training state (which changes between versions of the code)
        is not read, so evaluation also works on runs saved by older code or on other device counts.
        """
        if step is None:
            step = self.latest_step()
            if step is None:
                raise CheckpointError(f"no checkpoint in {self.directory}")
        elif not self.directory.is_dir() or step not in self.manager.all_steps():
            kept = sorted(self.manager.all_steps()) if self.directory.is_dir() else []
            raise CheckpointError(f"no checkpoint {step} in {self.directory} (kept: {kept or 'none'})")
        target = {"params": jax.tree_util.tree_map(
            lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=sharding), abstract_params)}
        restore_args = jax.tree_util.tree_map(lambda _: ocp.ArrayRestoreArgs(sharding=sharding), target)
        path = self.directory / str(step) / ITEM
        try:
            with _without_context_warnings():
                restored = ocp.PyTreeCheckpointer().restore(
                    path, args=ocp.args.PyTreeRestore(item=target, restore_args=restore_args, transforms={}))
        except Exception as err:  # noqa: BLE001
            raise CheckpointError(f"checkpoint {self.directory / str(step)} cannot be restored "
                                  f"({type(err).__name__}: {str(err).splitlines()[0][:300]})") from None
        got = jax.tree_util.tree_map(lambda x: (x.shape, x.dtype), restored["params"])
        want = jax.tree_util.tree_map(lambda x: (x.shape, x.dtype), abstract_params)
        if got != want:
            raise CheckpointError(f"checkpoint {self.directory / str(step)}: its network does not match the "
                                  "run's config.yaml")
        return restored["params"]

    def close(self) -> None:
        if self._manager is not None:
            self._manager.close()


def leaf_name(path) -> str:
    """A pytree key path as orbax names the leaf in its metadata: the keys joined by dots."""
    parts = []
    for key in path:
        for attr in ("name", "key", "idx"):  # GetAttrKey, DictKey, SequenceKey
            if hasattr(key, attr):
                parts.append(str(getattr(key, attr)))
                break
        else:
            parts.append(str(key))
    return ".".join(parts)


class _ContextWarningFilter(logging.Filter):
    """Drops orbax's warning, one per array of a partial restore, that the array's reader was made
    without a shared TensorStore context (a memory note about OCDBT caches; a policy's few arrays need
    none), which buried the evaluation's own output."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "created with ts_context=None" not in record.getMessage()


@contextlib.contextmanager
def _without_context_warnings():
    logger, dropped = logging.getLogger("absl"), _ContextWarningFilter()
    logger.addFilter(dropped)
    try:
        yield
    finally:
        logger.removeFilter(dropped)
