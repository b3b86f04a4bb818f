"""Checkpoints, through Orbax only: named items `state` (the AgentState tree) and `meta` (JSON).

<run_dir>/checkpoints/<env_step>/ holds one checkpoint; Orbax writes it to a temporary directory
and renames it when complete, so a crash never leaves a half-written checkpoint under a step name.
Deleting one is a rename too (into checkpoints/deleted/, emptied after), so a crash never leaves a
half-deleted one under a step name either.
`meta` carries the format version, the full config and the schedule position, so a checkpoint is
restored into an abstract target rebuilt from its own config.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp

FORMAT_VERSION = 3  # 2: a KB without adaptors, Online EWC's network as the KB, RunPosition in meta; 3: + intrinsic
TRASH = "deleted"  # where a deleted checkpoint goes in one rename before it is removed
READS = (
    2,
    3,
)  # a version-2 checkpoint restores with fresh intrinsic-reward statistics (it ran before they existed)


class CheckpointError(RuntimeError):
    """A missing, partial, corrupt or incompatible checkpoint (a user-facing one-line message)."""


class Checkpointer:
    """Saves to <run_dir>/checkpoints; keeps every `permanent` checkpoint and the last `keep` others."""

    def __init__(self, run_dir: str | Path, keep: int = 3):
        self.directory = Path(run_dir).absolute() / "checkpoints"
        self.keep = keep
        self._permanent: dict[int, bool] = {}  # env step -> kept for good, read from meta once
        self._manager = ocp.CheckpointManager(
            self.directory,
            options=ocp.CheckpointManagerOptions(
                max_to_keep=None,
                enable_async_checkpointing=False,
                create=True,
                cleanup_tmp_directories=True,
                todelete_subdir=TRASH,
            ),
            item_names=("state", "meta"),
        )
        self._empty_trash()  # what a crash left there

    def save(self, env_step: int, state: Any, meta: dict[str, Any], *, permanent: bool) -> Path:
        meta = {
            **meta,
            "format_version": FORMAT_VERSION,
            "env_step": env_step,
            "permanent": permanent,
        }
        if (
            env_step in self._manager.all_steps()
        ):  # a later position at the same env step (e.g. after an evaluation)
            self._manager.delete(env_step)
        # one transfer of the whole tree to numpy first: Orbax's path for jax.Arrays (a host copy per
        # array, replica slices) took 0.35 s for the MinAtar agent's 114 arrays, numpy 0.14 s; the
        # checkpoint restores to the same jax.Arrays bit for bit
        self._manager.save(
            env_step,
            args=ocp.args.Composite(
                state=ocp.args.StandardSave(jax.device_get(state)), meta=ocp.args.JsonSave(meta)
            ),
            force=True,
        )
        self._manager.wait_until_finished()
        self._permanent[env_step] = permanent
        self._prune()
        self._empty_trash()
        return self.directory / str(env_step)

    def _empty_trash(self) -> None:
        shutil.rmtree(self.directory / TRASH, ignore_errors=True)

    def _prune(self) -> None:
        steps = self._manager.all_steps()
        for step in steps:
            if step not in self._permanent:  # one saved before this process (a resumed run)
                try:
                    self._permanent[step] = bool(
                        read_meta(self.directory / str(step)).get("permanent")
                    )
                except (
                    CheckpointError
                ):  # half-deleted by a crash of a version before the trash: prunable
                    self._permanent[step] = False
        periodic = [s for s in steps if not self._permanent[s]]
        for step in sorted(periodic)[: -self.keep]:
            self._manager.delete(step)
            del self._permanent[step]

    def close(self) -> None:
        self._manager.close()


def resolve(path: str | Path) -> Path:
    """A checkpoint directory from a checkpoint, a checkpoints/ directory or a run directory (newest)."""
    path = Path(path).absolute()
    if (path / "meta").is_dir() and (path / "state").is_dir():
        return path
    for parent in (path / "checkpoints", path):
        if parent.is_dir():
            steps = sorted(
                (int(p.name), p)
                for p in parent.iterdir()
                if p.name.isdigit() and (p / "meta").is_dir()
            )
            if steps:
                return steps[-1][1]
    raise CheckpointError(f"no checkpoint found at {path}")


def read_meta(path: str | Path) -> dict[str, Any]:
    path = Path(path).absolute()
    try:
        meta = ocp.Checkpointer(ocp.JsonCheckpointHandler()).restore(path / "meta")
    except Exception as e:  # Orbax raises many kinds for unreadable files
        raise CheckpointError(
            f"checkpoint {path}: unreadable metadata ({type(e).__name__})"
        ) from None
    if not isinstance(meta, dict) or meta.get("format_version") not in READS:
        version = meta.get("format_version") if isinstance(meta, dict) else None
        raise CheckpointError(
            f"checkpoint {path}: format version {version!r}, this code reads {', '.join(map(str, READS))}"
        )
    return meta


def restore(path: str | Path, target: Any) -> Any:
    """The `state` item restored into the structure, shapes and dtypes of `target` (an AgentState
    from a version-2 checkpoint: with the target's own intrinsic-reward statistics, fresh ones)."""
    path = Path(path).absolute()
    from tapd_jax.core.state import AgentState, AgentStateV2

    if isinstance(target, AgentState) and read_meta(path)["format_version"] == 2:
        return _restore(path, AgentStateV2.of(target)).upgraded(target.intrinsic)
    return _restore(path, target)


def _restore(path: Path, target: Any) -> Any:
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, target)
    try:
        return ocp.StandardCheckpointer().restore(path / "state", abstract)
    except Exception as e:
        raise CheckpointError(
            f"checkpoint {path}: state does not restore ({type(e).__name__}: {str(e).splitlines()[0][:200]})"
        ) from None
