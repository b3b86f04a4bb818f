"""Run logs: CSV files (what reports read) and TensorBoard event files (what people browse).

runs/<name>/
  config.yaml        the full config, written once at the start
  train_<phase>.csv  one row every `log_every` updates: env step, phase, task, visit, losses, speed
  episodes.csv       one row per finished real episode: env step, phase, task, visit, raw score, length
  tb/                TensorBoard events, tags namespaced charts/ and losses/
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import yaml

EPISODE_FIELDS = ("env_step", "phase", "task", "visit", "score", "length")


class RunLogger:
    def __init__(self, run_dir: Path, config: dict[str, Any], *, tensorboard: bool = True):
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        (self.run_dir / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
        self._episodes = self._open("episodes.csv", EPISODE_FIELDS)
        self._train: dict[str, csv.DictWriter] = {}  # one file per phase kind: their metrics differ
        self._tb = None
        if tensorboard:
            from tensorboardX import SummaryWriter

            self._tb = SummaryWriter(str(self.run_dir / "tb"))
            self._tb.add_text("hyperparameters", "\n".join(f"    {k}: {v}" for k, v in config.items()))

    def _open(self, name: str, fields: tuple[str, ...]) -> csv.DictWriter:
        path = self.run_dir / name
        new = not path.exists()
        f = path.open("a", newline="")
        writer = csv.DictWriter(f, fieldnames=fields)
        if new:
            writer.writeheader()
        writer.file = f  # type: ignore[attr-defined]
        return writer

    def episode(self, env_step: int, phase: str, task: str, visit: int, score: float, length: int) -> None:
        self._episodes.writerow(dict(env_step=env_step, phase=phase, task=task, visit=visit, score=score, length=length))
        if self._tb is not None:
            self._tb.add_scalar(f"charts/{phase}/{task}/episode_score", score, env_step)
            self._tb.add_scalar(f"charts/{phase}/{task}/episode_length", length, env_step)

    def train(self, env_step: int, phase: str, task: str, visit: int, metrics: dict[str, float]) -> None:
        row = dict(env_step=env_step, phase=phase, task=task, visit=visit, **metrics)
        if phase not in self._train:  # columns fixed by the phase's first row
            self._train[phase] = self._open(f"train_{phase}.csv", tuple(row))
        writer = self._train[phase]
        writer.writerow({k: row.get(k, "") for k in writer.fieldnames})
        writer.file.flush()  # type: ignore[attr-defined]
        self._episodes.file.flush()  # type: ignore[attr-defined]
        if self._tb is not None:
            for k, v in metrics.items():
                if v != v:  # NaN: e.g. no episode finished yet
                    continue
                prefix = "charts" if k in ("steps_per_s", "recent_score") else "losses"
                self._tb.add_scalar(f"{prefix}/{phase}/{k}", v, env_step)

    def close(self) -> None:
        for w in (self._episodes, *self._train.values()):
            w.file.close()  # type: ignore[attr-defined]
        if self._tb is not None:
            self._tb.close()
