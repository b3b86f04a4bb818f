"""The runner: walks a run's schedule, phase by phase, through the loop; owns the run's files.

It holds the agent, the `RunPosition`, the logs and the checkpointer, and hands the loop its
hooks (checkpoint, stop, results). Robustness: `Runner.resume` continues a run from its newest
checkpoint at the exact schedule position (inside a phase, its envs from the snapshot the checkpoint
holds, so the run goes on exactly as it would have; Atari's emulators cannot be saved, so there
they are re-created and reset with a seed of the phase and the env steps it has done, and the
resume says so); `request_stop` (from a
signal) ends the run at the end of the update (on JAX-native envs: the chunk of updates) running,
with a checkpoint; a non-finite number raises `NumericalError` (training.loop) before anything
bad is saved.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

from tapd_jax.core.state import AgentState, RunPosition
from tapd_jax.envs.games import run_spec
from tapd_jax.experiment import config as config_lib
from tapd_jax.experiment import methods
from tapd_jax.experiment.config import Config
from tapd_jax.experiment.machine import machine_info, resume_warning
from tapd_jax.experiment.methods import Phase
from tapd_jax.experiment.runfiles import PHASES, RESULTS, CsvWriter, rewrite_rows
from tapd_jax.experiment.streams import STREAMS_VERSION
from tapd_jax.training import checkpoint as ckpt_lib
from tapd_jax.training.checkpoint import Checkpointer, CheckpointError
from tapd_jax.training.learners import Record
from tapd_jax.training.logger import RunLogger
from tapd_jax.training.loop import NumericalError, run_phase
from tapd_jax.training.phases import build_learners, fresh_agent, restore_agent
from tapd_jax.training.rollout import HostEnvSnapshot, Snapshot, snapshot_target
from tapd_jax.training.wandb_sink import WandbOptions

__all__ = ["NumericalError", "Runner", "Stopped"]


class Stopped(Exception):
    """The run stopped on request (a signal); `checkpoint` is where `--resume` goes on from."""

    def __init__(self, signum: int, checkpoint: Path | None):
        super().__init__(f"stopped by signal {signum}")
        self.signum, self.checkpoint = signum, checkpoint


def _schedule_json(schedule: list[Phase]) -> list[dict]:
    return json.loads(json.dumps([p.to_dict() for p in schedule]))


def streams_warning(meta: dict[str, Any], path: Path | str) -> str | None:
    """The line to warn with when a checkpoint's random streams are not this code's (a checkpoint
    without the stamp predates it: version 1); None when they are."""
    version = meta.get("streams_version", 1)
    if version == STREAMS_VERSION:
        return None
    return (
        f"warning: checkpoint {path} was written with random streams version {version}, this code "
        f"draws version {STREAMS_VERSION}: the phases after it are neither run's uninterrupted "
        "numbers (start the run anew to compare it with runs of this code)"
    )


def envs_restart_warning(
    meta: dict[str, Any], path: Path | str, schedule: list[Phase]
) -> str | None:
    """The line a resume inside a phase prints where its checkpoint holds no env snapshot; None
    at a phase boundary or with one."""
    position = RunPosition.from_dict(meta["position"])
    if position.phase_complete or position.phase_steps_done == 0 or meta.get("env_task"):
        return None
    task = schedule[position.phase_index].task
    return (
        f"warning: checkpoint {path} is inside a phase on {task}, whose envs it could not save "
        "(ale-py's emulators, or a checkpoint older than host-env snapshots): they restart from "
        "a seed of the phase and its env steps done, so the run from here is not the "
        "uninterrupted one"
    )


class Runner:
    """One run: `Runner(cfg, run_dir).run()`, or `Runner.resume(run_dir).run()`.

    `schedule` replaces the method's own (bin/bench runs its measurement phases so);
    `save_checkpoints=False` writes none.
    """

    def __init__(
        self,
        cfg: Config,
        run_dir: str | Path,
        *,
        progress_bar: bool = True,
        tensorboard: bool = True,
        wandb: WandbOptions | None = None,
        schedule: list[Phase] | None = None,
        save_checkpoints: bool = True,
        report_keys: dict | None = None,
    ):
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        self.spec = run_spec(methods.run_tasks(cfg))
        self.schedule = schedule if schedule is not None else methods.schedule(cfg)
        self.num_phases = len(self.schedule)
        self.learners = build_learners(cfg, self.spec, {p.kind for p in self.schedule})
        self.kinds = {p.kind for p in self.schedule}
        self.agent: AgentState = fresh_agent(cfg, self.spec, kinds=self.kinds)
        self.position = RunPosition()
        # a run begun before design files keeps its report's keys in config.yaml (analysis.design)
        config = {**cfg.to_dict(), **(report_keys or {})}
        self.logger = RunLogger(self.run_dir, config, tensorboard=tensorboard, wandb=wandb)
        self.checkpointer = (
            Checkpointer(self.run_dir, keep=cfg.keep_checkpoints) if save_checkpoints else None
        )
        self.progress_bar = progress_bar
        self.last_checkpoint: Path | None = None
        self.stop_signal: int | None = None
        self._results: CsvWriter | None = None
        # (checkpoint, task, bytes of a host snapshot or None) of a checkpoint with an env item
        self._env_checkpoint: tuple[Path, str, int | None] | None = None

    @classmethod
    def resume(cls, run_dir: str | Path, **kw) -> Runner:
        """A runner positioned at the newest complete checkpoint of run_dir, logs cut back to it."""
        path = ckpt_lib.resolve(run_dir)
        meta = ckpt_lib.read_meta(path)
        try:
            cfg = config_lib.from_saved(meta["config"])
        except config_lib.ConfigError as e:
            raise CheckpointError(f"checkpoint {path}: its config no longer loads ({e})") from None
        if not methods.schedule_matches(meta.get("schedule") or [], methods.schedule(cfg)):
            raise CheckpointError(
                f"checkpoint {path}: its schedule differs from what this code makes of its config"
            )
        position = RunPosition.from_dict(meta["position"])
        index, complete = position.phase_index, position.phase_complete

        def keep(row_index: int, row_step: int) -> bool:
            if row_index != index:
                return row_index < index
            return complete or row_step <= position.env_step

        rewrite_rows(Path(run_dir), keep)  # before the logger opens the files for appending
        kept = {k: meta["config"][k] for k in config_lib.MOVED_TO_DESIGN if k in meta["config"]}
        runner = cls(cfg, run_dir, report_keys=kept, **kw)
        runner.agent = restore_agent(path, cfg, runner.spec, meta, runner.kinds)
        runner.position = (
            position.replace(phase_index=index + 1, phase_steps_done=0, phase_complete=False)
            if complete
            else position
        )
        runner.last_checkpoint = path
        for warning in (
            streams_warning(meta, path),
            resume_warning(meta.get("machine"), path),
            envs_restart_warning(meta, path, runner.schedule),
        ):
            if warning:
                print(warning, file=sys.stderr)
        if not complete and meta.get("env_task"):
            runner._env_checkpoint = (path, meta["env_task"], meta.get("env_host_bytes"))
        if runner.position.phase_index >= runner.num_phases:
            runner.close()
            raise CheckpointError(
                f"run {run_dir} has finished: nothing left to run (final checkpoint {path})"
            )
        return runner

    # ---- the run ----
    def run(self) -> Path | None:
        first, resumed = self.position.phase_index, self.position.phase_steps_done > 0
        phase_log = PHASES.writer(self.run_dir)
        try:
            for index in range(first, self.num_phases):
                phase = self.schedule[index]
                if index > first:
                    self.position = self.position.replace(
                        phase_index=index, phase_steps_done=0, phase_complete=False
                    )
                if self.stop_requested():
                    self.stop()
                started, steps_before = time.perf_counter(), self.position.env_step
                agent, position = run_phase(
                    self.learners[phase.kind], phase, self.agent, self.position, self
                )
                self.agent, self.position = (
                    agent,
                    position.replace(phase_steps_done=phase.steps, phase_complete=True),
                )
                phase_log.write(
                    dict(
                        phase_index=index,
                        env_step=self.position.env_step,
                        kind=phase.kind,
                        label=phase.label,
                        task=phase.task,
                        visit=phase.visit,
                        env_steps=self.position.env_step - steps_before,
                        wall_s=time.perf_counter() - started,
                        resumed=int(index == first and resumed),
                    )
                )
                self.checkpoint(self.agent, self.position, phase)
        finally:
            phase_log.close()
            self.close()
        return self.last_checkpoint

    def close(self) -> None:
        if self._results is not None:
            self._results.close()
        self.logger.close()
        if self.checkpointer is not None:
            self.checkpointer.close()

    # ---- hooks the loop calls ----
    def checkpoint(
        self, agent: AgentState, position: RunPosition, phase: Phase, env: Snapshot | None = None
    ) -> None:
        """Every phase boundary and every checkpoint_every env steps (inside a phase, with the
        envs' snapshot `env` where they can be saved). Kept for good: the end of each task visit
        (or draw), which holds the KB after it and the active column as it was at the end of its
        progress phase; the others rotate (keep_checkpoints)."""
        if self.checkpointer is None:
            return
        meta = checkpoint_meta(self.cfg, self.schedule, agent, position, phase, env)
        index = position.phase_index
        following = self.schedule[index + 1] if index + 1 < self.num_phases else None
        permanent = position.phase_complete and ends_a_visit(phase, following)
        self.last_checkpoint = self.checkpointer.save(
            position.env_step, agent, meta, permanent=permanent, env=env
        )

    def resumed_env(self, task: str) -> Snapshot | None:
        """The env snapshot of the checkpoint this run resumed from inside a phase on `task`, once
        (the phase that resumes takes it); None where it holds none."""
        if self._env_checkpoint is None or self._env_checkpoint[1] != task:
            return None
        path, _, host_bytes = self._env_checkpoint
        self._env_checkpoint = None
        return ckpt_lib.restore_env(path, snapshot_target(self.cfg, task, host_bytes))

    def request_stop(self, signum: int) -> None:
        """Finish the current update, checkpoint, and raise Stopped (called from a signal
        handler)."""
        self.stop_signal = signum

    def stop_requested(self) -> bool:
        return self.stop_signal is not None

    def stop(self) -> None:
        raise Stopped(self.stop_signal or 0, self.last_checkpoint)

    def write_result(self, row: dict[str, Any]) -> None:
        if (
            self._results is None
        ):  # opened at the first evaluation: a run without any writes no results.csv
            self._results = RESULTS.writer(self.run_dir)
        self._results.write(row)
        self.logger.evaluation(row)

    def write_record(self, record: Record) -> None:
        """A row a phase's begin left for a run file (a new Progressive column's parameters)."""
        log = record.file.writer(self.run_dir)
        log.write(record.row)
        log.close()
        print(record.message, file=sys.stderr)


def checkpoint_meta(
    cfg: Config,
    schedule: list[Phase],
    agent: AgentState,
    position: RunPosition,
    phase: Phase,
    env: Snapshot | None,
) -> dict[str, Any]:
    """What a checkpoint records beside the agent: the config and schedule it resumes under, where
    it stands, and the envs' task (and a host snapshot's size) where it holds their state."""
    meta: dict[str, Any] = {
        "config": cfg.to_dict(),
        "position": position.to_dict(),
        "phase": phase.to_dict(),
        "progressive_columns": len(agent.columns),
        "schedule": _schedule_json(schedule),
        "streams_version": STREAMS_VERSION,
        "machine": machine_info(),  # a resume on another record warns (experiment.machine)
    }
    if env is not None:
        meta["env_task"] = phase.task
        if isinstance(env, HostEnvSnapshot):
            meta["env_host_bytes"] = int(env.blob.size)
    return meta


def ends_a_visit(phase: Phase, following: Phase | None) -> bool:
    """`phase` is the last of its task visit (or task-agnostic draw): the run's last phase
    (`following` None), or one followed by another task, visit or draw."""
    return following is None or (following.task, following.visit, following.agnostic) != (
        phase.task,
        phase.visit,
        phase.agnostic,
    )
