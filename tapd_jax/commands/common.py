"""What every command line shares: user errors as one line on stderr with exit status 2, the
compilation cache, and the one way a run directory is removed."""

from __future__ import annotations

import argparse
import shutil
import sys
from collections.abc import Callable
from pathlib import Path

from tapd_jax.core import xla_cache
from tapd_jax.experiment import config as config_lib
from tapd_jax.training.checkpoint import CheckpointError

EXIT_USAGE = 2
# what a run directory holds (runner, logger, bin/evaluate): removing one removes nothing else
RUN_DIR_ENTRIES = ("config.yaml", "machine.json", "checkpoints", "tb", "evaluations")


class UsageError(Exception):
    """A user error: printed as one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """argparse whose errors are a UsageError (one line) instead of usage + message."""

    def error(self, message: str):
        raise UsageError(message)


def run_command(main: Callable[[list[str] | None], int], prog: str, argv: list[str] | None) -> int:
    """main(argv) with the compilation cache on; a user error -> one line on stderr, exit 2."""
    xla_cache.enable()
    try:
        return main(argv)
    except (UsageError, config_lib.ConfigError, CheckpointError) as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return EXIT_USAGE


def remove_run_dir(run_dir: Path) -> None:
    """Remove run_dir only if it is recognisably a run directory of this project (UsageError)."""
    if not run_dir.is_dir():
        raise UsageError(f"--overwrite: {run_dir} is not a directory; not removed")
    entries = sorted(run_dir.iterdir())
    if entries and not (run_dir / "config.yaml").is_file():
        raise UsageError(
            f"--overwrite: {run_dir} has no config.yaml, so it is not a run directory; not removed"
        )
    for entry in entries:
        # a run writes its CSVs plain; bin/snapshot gzips the large ones, and a sweep copied back
        # from a snapshot starts its unfinished runs again, so the gzipped form is a run's too
        is_csv = entry.name.endswith((".csv", ".csv.gz")) and entry.is_file()
        if entry.name not in RUN_DIR_ENTRIES and not is_csv:
            raise UsageError(
                f"--overwrite: {entry} is not something a run writes; {run_dir} not removed"
            )
    shutil.rmtree(run_dir)
