"""Orbax checkpoints of the whole training state, keyed by the update count.

Saves are synchronous and atomic (orbax writes a temporary folder and renames it), so a crash or a
Ctrl-C never leaves a half-written checkpoint as the latest one; the last `keep` are kept.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp


class CheckpointError(RuntimeError):
    """No usable checkpoint (missing, or unreadable / not matching the configuration)."""


class Store:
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
        self.manager.save(step, args=ocp.args.StandardSave(state))
        self.manager.wait_until_finished()

    def latest_step(self) -> int | None:
        if not self.directory.is_dir():
            return None
        return self.manager.latest_step()

    def restore_latest(self, abstract_state: Any, shardings: Any) -> Any:
        """The latest checkpoint restored into the structure, dtypes and shardings of `abstract_state`."""
        step = self.latest_step()
        if step is None:
            raise CheckpointError(f"no checkpoint in {self.directory}")
        return self.restore(step, abstract_state, shardings)

    def restore(self, step: int, abstract_state: Any, shardings: Any) -> Any:
        """Checkpoint `step` restored into the structure, dtypes and shardings of `abstract_state`."""
        if not self.directory.is_dir() or step not in self.manager.all_steps():
            kept = sorted(self.manager.all_steps()) if self.directory.is_dir() else []
            raise CheckpointError(f"no checkpoint {step} in {self.directory} (kept: {kept or 'none'})")
        target = jax.tree_util.tree_map(lambda a, s: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=s),
                                        abstract_state, shardings)
        try:
            return self.manager.restore(step, args=ocp.args.StandardRestore(target))
        except Exception as err:  # noqa: BLE001 - orbax raises many kinds; all mean "unusable"
            hint = ""
            if "tree structures do not match" in str(err):
                hint = ("; its training state has another structure: written by an older holonav_jax (the state "
                        "gained fields on 2026-12-14, and the optimizer's adam_eps on 2026-12-16) or another "
                        "configuration. Its policy can still be evaluated")
            raise CheckpointError(f"checkpoint {self.directory / str(step)} cannot be restored "
                                  f"({type(err).__name__}: {str(err).splitlines()[0][:300]}){hint}") from None

    def restore_latest_params(self, abstract_params: Any, sharding: Any) -> Any:
        """Only the `params` entry of the latest checkpoint (what a policy needs), placed with `sharding`.

        A partial restore: the rest of the training state (which changes between versions of the code)
        is not read, so evaluation also works on runs saved by older code or on other device counts.
        """
        step = self.latest_step()
        if step is None:
            raise CheckpointError(f"no checkpoint in {self.directory}")
        target = {"params": jax.tree_util.tree_map(
            lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=sharding), abstract_params)}
        restore_args = jax.tree_util.tree_map(lambda _: ocp.ArrayRestoreArgs(sharding=sharding), target)
        path = self.directory / str(step) / "default"
        try:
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
