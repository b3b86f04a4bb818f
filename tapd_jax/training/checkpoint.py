"""Checkpoints, through Orbax only: named items `state` (the AgentState tree) and `meta` (JSON).

<run_dir>/checkpoints/<env_step>/ holds one checkpoint, and no crash at any instant leaves a run
without its newest complete checkpoint:
- Orbax writes each checkpoint to a temporary directory and renames it when complete, so a crash
  never leaves a half-written one under a checkpoint's name.
- Replacing the checkpoint at an env step (a later position at the same env step: an evaluate phase
  takes none) writes the new one whole as <env_step>.new/ first, then moves the old one away and
  renames the new one into place. resolve() ranks <env_step>.new above <env_step>, so until the new
  one is complete the old one is the newest, and from then on the new one is. A Checkpointer
  finishes a swap a crash interrupted when it first saves, not when it starts: Runner.resume makes
  its Checkpointer between resolving a checkpoint and restoring it.
- Deleting one (a replaced or a pruned one) is a rename into checkpoints/deleted/, emptied after and
  at start, so a crash never leaves a half-deleted one under a checkpoint's name; nothing reads the
  trash.
`meta` carries the format version, the full config and the schedule position, so a checkpoint is
restored into an abstract target rebuilt from its own config. A checkpoint inside a phase also
holds the item `env` (meta `env_task` names the game): on JAX-native envs their state and frames,
on host envs the bytes of their pickle (meta `env_host_bytes` counts them), so a resumed run goes on
exactly as the uninterrupted one; Atari's emulators cannot be saved (ale-py), so there is none.
"""

from __future__ import annotations

import os
import shutil
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from tapd_jax.core.state import AgentState, AgentStateV2, AgentStateV5

# 2: a KB without adaptors, Online EWC's network as the KB, RunPosition in meta; 3: + intrinsic;
# 4: + the item `env` (a JAX-native phase's env snapshot) in a checkpoint inside such a phase;
# 5: + the item `env` inside a phase on host envs (but Atari's)
FORMAT_VERSION = 6
# a version-2 checkpoint restores with fresh intrinsic-reward statistics (it predates them); one
# of version 3 inside a phase (or 4, inside one on host envs) has no env snapshot, so its envs
# start afresh as they did then
READS = (2, 3, 4, 5, 6)
TRASH = "deleted"  # where a deleted checkpoint goes in one rename before it is removed
NEW = ".new"  # suffix of a replacement, written whole before it takes its env step's name
UNFINISHED = "orbax-checkpoint-tmp"  # in the names of Orbax's writes not yet complete
# fault injection for tests: set to an env step, a process stops dead right after its first
# checkpoint at that env step (Checkpointer._hold_if_asked)
HOLD = "TAPD_HOLD_AFTER_CHECKPOINT"
HOLD_S = 600.0  # how long it waits there to be killed before it kills itself


class CheckpointError(RuntimeError):
    """A missing, partial, corrupt or incompatible checkpoint (a user-facing one-line message)."""


class Checkpointer:
    """Saves to <run_dir>/checkpoints; keeps every `permanent` checkpoint and the last `keep`
    others. One Checkpointer writes a run's checkpoints at a time (a sweep's per-run lock)."""

    def __init__(self, run_dir: str | Path, keep: int = 3):
        self.directory = Path(run_dir).absolute() / "checkpoints"
        self.keep = keep
        self._permanent: dict[int, bool] = {}  # env step -> kept for good, read from meta once
        self._swaps_finished = False
        self.directory.mkdir(parents=True, exist_ok=True)
        self._orbax = ocp.Checkpointer(ocp.CompositeCheckpointHandler())
        for path in self.directory.iterdir():  # what a crash left: unfinished writes, the trash
            if UNFINISHED in path.name:
                self._discard(path)
        self._empty_trash()

    def save(
        self, env_step: int, state: Any, meta: dict[str, Any], *, permanent: bool, env: Any = None
    ) -> Path:
        """The checkpoint at `env_step` (replacing one there) -> its directory; `env` (or None) is
        saved as the item `env`. When it returns, the checkpoints/ directory holds checkpoints
        under their env steps' names only."""
        meta = {
            **meta,
            # the parts of the method's agent it holds (core.state.PARTS; columns once there is one)
            **({"state_parts": list(state.parts)} if isinstance(state, AgentState) else {}),
            "format_version": FORMAT_VERSION,
            "env_step": env_step,
            "permanent": permanent,
        }
        self._finish_swaps()
        final = self.directory / str(env_step)
        replaces = final.exists()  # a later position at the same env step (after an evaluation)
        # one transfer of the whole tree to numpy first: Orbax's path for jax.Arrays (a host copy
        # per array, replica slices) is slower for the agent's many small arrays; the checkpoint
        # restores to the same jax.Arrays bit for bit
        items = {"state": state} if env is None else {"state": state, "env": env}
        self._orbax.save(
            _replacement(final) if replaces else final,
            args=ocp.args.Composite(
                meta=ocp.args.JsonSave(meta),
                **{k: ocp.args.StandardSave(v) for k, v in jax.device_get(items).items()},
            ),
        )
        if replaces:
            self._swap(final)
        self._permanent[env_step] = permanent
        self._prune()
        self._empty_trash()
        self._hold_if_asked(env_step)
        return final

    def _swap(self, final: Path) -> None:
        """The complete replacement of `final` takes its name; the old one goes to the trash. In
        between, resolve() finds the replacement under its own name."""
        if final.exists():
            self._discard(final)
        _replacement(final).rename(final)

    def _finish_swaps(self) -> None:
        """The swaps a crash interrupted (a replacement exists only once complete), once, before
        this Checkpointer's first save: from then on every name is an env step's."""
        if not self._swaps_finished:
            for path in self.directory.iterdir():
                if path.name.endswith(NEW) and _step(path.name) is not None:
                    self._swap(path.with_name(path.name.removesuffix(NEW)))
            self._swaps_finished = True

    def _discard(self, path: Path) -> None:
        """Out of sight in one rename (into the trash); the next _empty_trash removes it."""
        trash = self.directory / TRASH
        trash.mkdir(exist_ok=True)
        if (trash / path.name).exists():  # left there by a crash during a removal
            shutil.rmtree(trash / path.name)
        path.rename(trash / path.name)

    def _empty_trash(self) -> None:
        shutil.rmtree(self.directory / TRASH, ignore_errors=True)

    def _prune(self) -> None:
        steps = {
            int(p.name): p for p in self.directory.iterdir() if p.name.isdigit() and p.is_dir()
        }
        for step, path in steps.items():
            if step not in self._permanent:  # one saved before this process (a resumed run)
                try:
                    self._permanent[step] = bool(read_meta(path).get("permanent"))
                except CheckpointError:  # half-deleted, without the trash's rename: prunable
                    self._permanent[step] = False
        periodic = [s for s in steps if not self._permanent[s]]
        for step in sorted(periodic)[: -self.keep]:
            self._discard(steps[step])
            del self._permanent[step]

    def _hold_if_asked(self, env_step: int) -> None:
        """Fault injection: where the environment sets HOLD to this env step, the process stops
        here for good, as if killed right after this checkpoint but killable by whoever runs it,
        so that a test kills a run (or its sweep's driver) at an exact point of the run rather
        than at a moment. Never returns then: after HOLD_S it SIGKILLs itself.

        An environment variable rather than a setter, set by tests only: the tests that need it
        hold a run in another process, which they cannot reach but which inherits their
        environment (tests/test_sweep.py: a run in the Ray worker of a driver they kill;
        tests/test_fused.py: a bin/train they kill inside a phase). Unset, this is a dictionary
        lookup per checkpoint."""
        if os.environ.get(HOLD) == str(env_step):
            time.sleep(HOLD_S)
            os.kill(os.getpid(), signal.SIGKILL)

    def close(self) -> None:
        self._orbax.close()


def _replacement(final: Path) -> Path:
    return final.with_name(final.name + NEW)


def _step(name: str) -> int | None:
    """The env step of a checkpoint's directory name (<env_step> or <env_step>.new), else None."""
    digits = name.removesuffix(NEW)
    return int(digits) if digits.isdigit() else None


def resolve(path: str | Path) -> Path:
    """A checkpoint directory from a checkpoint, a checkpoints/ directory or a run directory: the
    newest complete one, by env step, and at one env step a replacement (<env_step>.new, complete
    whenever it exists) over the one it replaces."""
    path = Path(path).absolute()
    if (path / "meta").is_dir() and (path / "state").is_dir():
        return path
    for parent in (path / "checkpoints", path):
        if parent.is_dir():
            found = [
                ((step, p.name.endswith(NEW)), p)
                for p in parent.iterdir()
                if (step := _step(p.name)) is not None and (p / "meta").is_dir()
            ]
            if found:
                return max(found, key=lambda rank_path: rank_path[0])[1]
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
        reads = ", ".join(map(str, READS))
        raise CheckpointError(
            f"checkpoint {path}: format version {version!r}, this code reads {reads}"
        )
    return meta


def _listed(parts: set[str]) -> str:
    """Parts as the refusal names them (Progressive Nets' state is columns alone)."""
    return ", ".join(sorted(parts)) if parts else "columns only"


def restore(path: str | Path, target: Any, legacy: Callable[[], AgentStateV5] | None = None) -> Any:
    """The `state` item restored into the structure, shapes and dtypes of `target`.

    An AgentState of format 6 holds its method's parts (meta `state_parts`), and must be the
    target's. Formats 2-5 held every part for every method: they restore into `legacy()` (every
    part, as those formats built it; format 2 without the intrinsic statistics, which take the
    target's fresh ones) and keep the target's parts, Online EWC's and finetune's network from
    the old KB."""
    path = Path(path).absolute()
    if not isinstance(target, AgentState):
        return _restore(path, target)
    meta = read_meta(path)
    version = meta["format_version"]
    if version >= 6:
        # Progressive Nets' columns count as a part once there is one
        saved = set(meta.get("state_parts", ())) - {"columns"}
        wanted = set(target.parts) - {"columns"}
        if saved != wanted:
            raise CheckpointError(
                f"checkpoint {path}: it holds {_listed(saved)}; this run's method has "
                f"{_listed(wanted)} (a checkpoint of another method)"
            )
        return _restore(path, target)
    if legacy is None:
        raise CheckpointError(
            f"checkpoint {path}: format version {version} holds every method's parts; restore "
            "it with its run's config (training.phases.restore_agent)"
        )
    full = legacy()
    if version == 2:
        full = _restore(path, AgentStateV2.of(full)).upgraded(full.intrinsic)
    else:
        full = _restore(path, full)
    return full.parts_of(set(target.parts) | ({"columns"} if full.columns else set()))


def restore_env(path: str | Path, target: Any) -> Any:
    """The `env` item (a phase's env snapshot) restored into the structure of `target`."""
    return _restore(Path(path).absolute(), target, item="env")


def _restore(path: Path, target: Any, item: str = "state") -> Any:
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, target)
    if not (path / item).is_dir():
        raise CheckpointError(f"checkpoint {path}: no item {item!r}")
    try:
        restored = ocp.StandardCheckpointer().restore(path / item, abstract)
    except Exception as e:
        first = str(e).splitlines()[0][:200]
        raise CheckpointError(
            f"checkpoint {path}: {item} does not restore ({type(e).__name__}: {first})"
        ) from None
    return jax.tree.map(_uncommitted, restored)


def _uncommitted(x: Any) -> Any:
    """An array as a fresh one is: not committed to a device. Orbax restores committed arrays,
    and a jitted function compiles one program for committed arguments and another for fresh
    ones: without this a resumed run compiled each of its programs again."""
    return jax.device_put(np.asarray(x)) if isinstance(x, jax.Array) else x
