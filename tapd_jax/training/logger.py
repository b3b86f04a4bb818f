"""Run logs: CSV files (what reports read) and TensorBoard event files (what people browse).

runs/<name>/
  config.yaml        the full config, written once at the start
  train_<phase>.csv  one row every `log_every` updates: phase index, env step, task, visit, losses, speed
  episodes.csv       one row per finished real episode: phase index, env step, phase, task, visit, raw score, length
  results.csv        the end-of-task-visit evaluations (written by the evaluate phase)
  tb/                TensorBoard events, tags namespaced charts/ and losses/

Every CSV row carries the index of the schedule phase that wrote it, so a resumed run drops the
rows written after its checkpoint (`truncate_logs`) and appends without duplicates.
"""

from __future__ import annotations

import csv
import json
import math
import os
import platform
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

EPISODE_FIELDS = ("phase_index", "env_step", "phase", "task", "visit", "score", "length")


class RunLogger:
    def __init__(self, run_dir: Path, config: dict[str, Any], *, tensorboard: bool = True):
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        (self.run_dir / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
        (self.run_dir / "machine.json").write_text(json.dumps(machine_info(), indent=2))
        self._episodes = CsvFile(self.run_dir / "episodes.csv", EPISODE_FIELDS)
        self._train: dict[str, CsvFile] = {}  # one file per phase label: their metrics differ
        self._tb = None
        if tensorboard:
            from tensorboardX import SummaryWriter

            self._tb = SummaryWriter(str(self.run_dir / "tb"))
            self._tb.add_text(
                "hyperparameters", "\n".join(f"    {k}: {v}" for k, v in config.items())
            )

    def episode(
        self,
        index: int,
        env_step: int,
        phase: str,
        task: str,
        visit: int,
        score: float,
        length: int,
    ) -> None:
        self._episodes.write(
            dict(
                phase_index=index,
                env_step=env_step,
                phase=phase,
                task=task,
                visit=visit,
                score=score,
                length=length,
            )
        )
        if self._tb is not None:
            self._tb.add_scalar(f"charts/{phase}/{task}/episode_score", score, env_step)
            self._tb.add_scalar(f"charts/{phase}/{task}/episode_length", length, env_step)

    def train(
        self,
        index: int,
        env_step: int,
        phase: str,
        task: str,
        visit: int,
        metrics: dict[str, float],
    ) -> None:
        row = dict(
            phase_index=index, env_step=env_step, phase=phase, task=task, visit=visit, **metrics
        )
        if (
            phase not in self._train
        ):  # columns fixed by the phase's first row (or the existing file)
            self._train[phase] = CsvFile(self.run_dir / f"train_{phase}.csv", tuple(row))
        self._train[phase].write(row)
        self._episodes.flush()
        if self._tb is not None:
            for k, v in metrics.items():
                if isinstance(v, float) and math.isnan(v):  # e.g. no episode finished yet
                    continue
                prefix = "charts" if k in ("steps_per_s", "recent_score") else "losses"
                self._tb.add_scalar(f"{prefix}/{phase}/{k}", v, env_step)

    def close(self) -> None:
        for f in (self._episodes, *self._train.values()):
            f.close()
        if self._tb is not None:
            self._tb.close()


class CsvFile:
    """An append-only CSV; an existing file keeps its own header (a resumed run)."""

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
        self._writer.writerow(
            row
        )  # a key outside the header is a programming error: DictWriter raises
        self._file.flush()

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def truncate_logs(run_dir: Path, keep: Callable[[int, int], bool]) -> None:
    """Drop every CSV row whose (phase_index, env_step) `keep` rejects; rewrite files atomically."""
    for path in Path(run_dir).glob("*.csv"):
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            fields = reader.fieldnames
            if not fields or "phase_index" not in fields:
                continue
            rows = [
                r
                for r in reader
                if _complete(r, fields) and keep(int(r["phase_index"]), int(float(r["env_step"])))
            ]
        tmp = path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields)
            writer.writeheader()
            writer.writerows(rows)
        tmp.replace(path)


def _complete(row: dict[str, Any], fields: list[str]) -> bool:
    # a row cut by a kill mid-write has missing trailing fields
    return all(row.get(k) is not None for k in fields) and None not in row


def machine_info() -> dict[str, Any]:
    """What the compute table needs to say where a run's wall times come from."""
    import jax

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": len(os.sched_getaffinity(0))
        if hasattr(os, "sched_getaffinity")
        else os.cpu_count(),
        "jax_devices": [str(d) for d in jax.devices()],
        "python": platform.python_version(),
        "jax": jax.__version__,
    }
