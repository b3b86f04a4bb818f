"""Optional Weights & Biases logging (`bin/train --wandb PROJECT`, the extra `.[wandb]`): the
config, each phase's training rows, the episodes and the evaluations go to a W&B run beside the
run's own CSVs, which stay what the reports read.

The W&B run is the run directory's: its id is derived from the directory, so a resumed run logs
into the same W&B run (rows W&B already holds, the ones redone after the newest checkpoint, are
dropped by W&B: its steps only go forward). Its files go under <run_dir>/wandb. Mode `auto` logs
online where an API key is set (WANDB_API_KEY, or `wandb login`'s netrc entry) and offline
otherwise (`wandb sync <run_dir>/wandb/offline-run-*` uploads it later); an online start that
fails (no network) falls back to offline. A failure to log never fails the run: it prints one
warning line and the run goes on without W&B.
"""

from __future__ import annotations

import dataclasses
import hashlib
import netrc
import os
import sys
from pathlib import Path
from typing import Any

MODES = ("auto", "online", "offline")
WANDB_HOST = "api.wandb.ai"


@dataclasses.dataclass(frozen=True)
class WandbOptions:
    project: str
    mode: str = "auto"  # MODES


def has_api_key() -> bool:
    if os.environ.get("WANDB_API_KEY"):
        return True
    try:
        return netrc.netrc().authenticators(WANDB_HOST) is not None
    except (OSError, netrc.NetrcParseError):
        return False


def run_id(run_dir: Path) -> str:
    """A W&B run id of the run directory: the same for every process of the run."""
    where = str(Path(run_dir).resolve()).encode()
    return f"{Path(run_dir).name[:40]}-{hashlib.sha1(where).hexdigest()[:8]}"


class WandbSink:
    """One run's W&B run; every call is a no-op once logging has failed (or never started)."""

    def __init__(self, options: WandbOptions, run_dir: Path, config: dict[str, Any]):
        self._run = None
        modes = [options.mode] if options.mode != "auto" else []
        if not modes:
            modes = ["online", "offline"] if has_api_key() else ["offline"]
        if modes == ["online"]:
            modes.append("offline")  # no network: the run's rows are kept, for `wandb sync`
        try:
            import wandb  # heavy (and optional, '.[wandb]'): imported by a run with --wandb only
        except ImportError:
            self._fail("wandb is not installed: pip install -e '.[wandb]'")
            return
        errors = []
        for mode in modes:
            try:
                self._run = wandb.init(
                    project=options.project,
                    name=Path(run_dir).name,
                    id=run_id(run_dir),
                    resume="allow",
                    dir=str(run_dir),
                    config=config,
                    mode=mode,
                    settings=wandb.Settings(silent=True, init_timeout=30, console="off"),
                )
            except Exception as e:  # noqa: BLE001 (any failure of W&B leaves the run going)
                errors.append(f"{mode}: {_why(e)}")
                continue
            if errors:
                print(f"warning: W&B logs {mode} ({'; '.join(errors)})", file=sys.stderr)
            return
        self._fail("; ".join(errors))

    def _fail(self, why: str) -> None:
        print(f"warning: W&B logging off for this run ({why})", file=sys.stderr)
        self._run = None

    @property
    def active(self) -> bool:
        return self._run is not None

    def log(self, values: dict[str, float], env_step: int) -> None:
        if self._run is None:
            return
        try:
            self._run.log(values, step=int(env_step))
        except Exception as e:  # noqa: BLE001
            self._fail(_why(e))

    def close(self) -> None:
        if self._run is None:
            return
        try:
            self._run.finish()
        except Exception as e:  # noqa: BLE001
            self._fail(_why(e))
        self._run = None


def _why(e: Exception) -> str:
    lines = str(e).splitlines()
    return f"{type(e).__name__}: {lines[0][:120]}" if lines else type(e).__name__
