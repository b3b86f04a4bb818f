"""Run logs: the CSV files of `experiment.runfiles` (what reports read), TensorBoard event files
(what people browse: tb/, tags namespaced charts/ and losses/) and, with `--wandb`, a Weights &
Biases run (training/wandb_sink.py)."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import yaml

from tapd_jax.experiment.machine import write_record
from tapd_jax.experiment.runfiles import EPISODES, TRAIN_KEYS, CsvWriter, train_file
from tapd_jax.training.wandb_sink import WandbOptions, WandbSink

# What tensorboardX imports only for other callers: torch (to accept its tensors; 1.5 s of every
# run's start where it is installed), boto3 and google.cloud (s3:// and gs:// log directories).
# The logger writes floats to a local directory.
_NOT_FOR_TENSORBOARD = ("torch", "boto3", "google.cloud")


def summary_writer(log_dir: Path):
    """tensorboardX's SummaryWriter, imported on first use without the modules it would only
    import for others (those already imported stay as they are)."""
    blocked = [m for m in _NOT_FOR_TENSORBOARD if m not in sys.modules]
    sys.modules.update(dict.fromkeys(blocked))  # None: `import m` raises ImportError
    try:
        from tensorboardX import SummaryWriter
    finally:
        for m in blocked:
            del sys.modules[m]
    return SummaryWriter(str(log_dir))


class RunLogger:
    def __init__(
        self,
        run_dir: Path,
        config: dict[str, Any],
        *,
        tensorboard: bool = True,
        wandb: WandbOptions | None = None,
    ):
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        (self.run_dir / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
        write_record(self.run_dir)
        self._episodes = EPISODES.writer(self.run_dir)
        self._train: dict[str, CsvWriter] = {}  # one file per phase label: their metrics differ
        self._tb = None
        if tensorboard:
            self._tb = summary_writer(self.run_dir / "tb")
            self._tb.add_text(
                "hyperparameters", "\n".join(f"    {k}: {v}" for k, v in config.items())
            )
        self._wandb = WandbSink(wandb, self.run_dir, config) if wandb else None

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
        keys = (index, env_step, phase, task, visit, score, length)
        self._episodes.write(dict(zip(EPISODES.fields, keys, strict=True)))
        if self._tb is not None:
            self._tb.add_scalar(f"charts/{phase}/{task}/episode_score", score, env_step)
            self._tb.add_scalar(f"charts/{phase}/{task}/episode_length", length, env_step)
        if self._wandb is not None:
            where = f"{phase}/{task}"
            self._wandb.log(
                {f"{where}/episode_score": score, f"{where}/episode_length": length}, env_step
            )

    def train(
        self,
        index: int,
        env_step: int,
        phase: str,
        task: str,
        visit: int,
        metrics: dict[str, float],
    ) -> None:
        keys = dict(zip(TRAIN_KEYS, (index, env_step, phase, task, visit), strict=True))
        row = {**keys, **metrics}
        # columns fixed by the phase's first row (or the existing file)
        if phase not in self._train:
            self._train[phase] = CsvWriter(self.run_dir / train_file(phase), tuple(row))
        self._train[phase].write(row)
        self._episodes.flush()
        if self._tb is not None:
            for k, v in metrics.items():
                if isinstance(v, float) and math.isnan(v):  # e.g. no episode finished yet
                    continue
                prefix = "charts" if k in ("steps_per_s", "recent_score") else "losses"
                self._tb.add_scalar(f"{prefix}/{phase}/{k}", v, env_step)
        if self._wandb is not None:
            self._wandb.log({f"{phase}/{task}/{k}": v for k, v in metrics.items()}, env_step)

    def evaluation(self, row: dict[str, Any]) -> None:
        """A results.csv row (the Runner writes the CSV): to W&B, as eval/<network>/<task>."""
        if self._wandb is not None:
            name = f"eval/{row['network']}/{row['eval_task']}"
            self._wandb.log({f"{name}/score": float(row["score"])}, row["env_step"])

    def close(self) -> None:
        for f in (self._episodes, *self._train.values()):
            f.close()
        if self._tb is not None:
            self._tb.close()
        if self._wandb is not None:
            self._wandb.close()
