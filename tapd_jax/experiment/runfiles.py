"""The files a run writes: every CSV's name and columns, its one writer and its one reader.

runs/<name>/
  config.yaml          the full config, written once at the start
  machine.json         CPU, cores, JAX devices, instruction-set level, XLA_FLAGS (where the wall
                       times and the digits come from; experiment.machine), each resume's too
  train_<label>.csv    every log_every updates: TRAIN_KEYS, then the phase's metrics
  episodes.csv         every real episode (all lives): EPISODES
  results.csv          the evaluations after each task visit: RESULTS
  phases.csv           every finished phase: PHASES
  columns.csv          Progressive Nets: the parameters each new column adds: COLUMNS
A sweep keeps one attempts/<run>.csv per run: ATTEMPT_FIELDS.

Every run CSV carries the index of the schedule phase that wrote each row, so a resumed run drops
the rows written after its checkpoint (`rewrite_rows`) and appends without duplicates. A row cut by
a kill mid-write lacks its trailing fields: readers drop it.
"""

from __future__ import annotations

import csv
import dataclasses
import gzip
from collections.abc import Callable
from pathlib import Path
from typing import Any


@dataclasses.dataclass(frozen=True)
class RunFile:
    """One CSV file of a run directory: its name and its columns."""

    name: str
    fields: tuple[str, ...]

    def path(self, run_dir: str | Path) -> Path:
        return Path(run_dir) / self.name

    def writer(self, run_dir: str | Path) -> CsvWriter:
        return CsvWriter(self.path(run_dir), self.fields)

    def read(self, run_dir: str | Path, problems: list[str] | None = None) -> list[dict] | None:
        return read_rows(self.path(run_dir), problems)


RESULTS = RunFile(
    "results.csv",
    (
        "env_step",
        "phase_index",
        "after_task",
        "visit",
        "eval_task",
        "network",
        "score",
        "episodes",
        "agent_steps",
    ),
)
EPISODES = RunFile(
    "episodes.csv", ("phase_index", "env_step", "phase", "task", "visit", "score", "length")
)
PHASES = RunFile(
    "phases.csv",
    ("phase_index", "env_step", "kind", "label", "task", "visit", "env_steps", "wall_s", "resumed"),
)
COLUMNS = RunFile("columns.csv", ("column", "task", "params", "total_params"))
# the leading columns of every train_<label>.csv; the phase's own metrics follow them
TRAIN_KEYS = ("phase_index", "env_step", "phase", "task", "visit")
# a sweep's attempts/<run>.csv: one row per attempt at the run, what it started from
ATTEMPT_FIELDS = ("attempt", "pid", "host", "started", "from_state", "from_env_step")


def train_file(label: str) -> str:
    """The training log of the phases labelled `label` (progress, agnostic_explore, ...)."""
    return f"train_{label}.csv"


class CsvWriter:
    """An append-only CSV, flushed every row; an existing file keeps its own header (a resumed
    run)."""

    def __init__(self, path: Path, fields: tuple[str, ...]):
        if path.exists() and path.stat().st_size > 0:
            with path.open(newline="") as f:
                fields = tuple(next(csv.reader(f)))
            self._file = path.open("a", newline="")
            self._writer = csv.DictWriter(self._file, fieldnames=fields)
        else:
            self._file = path.open("w", newline="")
            self._writer = csv.DictWriter(self._file, fieldnames=fields)
            self._writer.writeheader()

    def write(self, row: dict[str, Any]) -> None:
        self._writer.writerow(row)  # a key outside the header is a programming error: it raises
        self._file.flush()

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def complete(row: dict[str, Any]) -> bool:
    """A row has every field of its header (a kill mid-write leaves None; extra cells a None
    key)."""
    return None not in row and all(v is not None for v in row.values())


def read_rows(path: Path, problems: list[str] | None = None) -> list[dict[str, str]] | None:
    """The complete rows of a CSV, or of its gzipped copy `<name>.csv.gz` (results snapshots keep
    them so); None when neither exists. Dropped rows and unreadable files go to `problems`."""
    zipped = path.with_name(path.name + ".gz")
    if not path.exists() and not zipped.exists():
        return None
    problems = [] if problems is None else problems
    try:
        with path.open(newline="") if path.exists() else gzip.open(zipped, "rt", newline="") as f:
            rows = list(csv.DictReader(f))
    except (csv.Error, UnicodeDecodeError, OSError) as e:
        problems.append(f"`{path}`: unreadable ({e})")
        return None
    kept = [r for r in rows if complete(r)]
    if len(kept) < len(rows):
        problems.append(f"`{path}`: {len(rows) - len(kept)} truncated or malformed row(s) skipped")
    return kept


def rewrite_rows(run_dir: Path, keep: Callable[[int, int], bool]) -> None:
    """Drop every run-CSV row whose (phase_index, env_step) `keep` rejects (and every truncated
    row); each file rewritten atomically (a temporary file renamed over it)."""
    for path in Path(run_dir).glob("*.csv"):
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            fields = reader.fieldnames
            if not fields or "phase_index" not in fields:
                continue
            rows = [
                r
                for r in reader
                if complete(r) and keep(int(r["phase_index"]), int(float(r["env_step"])))
            ]
        tmp = path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields)
            writer.writeheader()
            writer.writerows(rows)
        tmp.replace(path)
