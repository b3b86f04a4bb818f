"""The phases a schedule is made of, run by one `Trainer` that owns the agent state, logs and checkpoints.

The trainer is the only stateful piece: it threads the pure `AgentState` through the jitted steps,
steps the envs on the host, and counts env steps over the whole run (the checkpoint step).
Progress, compress and Fisher interaction count as env steps; evaluation does not.

Robustness: `Trainer.resume` continues a run from its newest checkpoint at the exact schedule
position (envs are re-created and reset with a seed derived from that position: emulator state
cannot be saved); `request_stop` (from a signal) ends the run at the next update with a
checkpoint; a non-finite loss, gradient or parameter raises `NumericalError` before anything bad
is saved.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from tapd_jax import checkpoint as ckpt_lib
from tapd_jax.checkpoint import Checkpointer, CheckpointError
from tapd_jax.envs import derive_seed, make_env, run_spec
from tapd_jax.evaluation import evaluate, make_act
from tapd_jax.fisher import fisher_diagonal, make_fisher_step, minmax_normalise, online_update
from tapd_jax.logger import CsvFile, RunLogger, truncate_logs
from tapd_jax.methods import Phase, run_tasks, schedule
from tapd_jax.rollout import Episode, RolloutCollector
from tapd_jax.state import AgentState, networks, new_agent, new_progressive_column, param_count, reinit_active
from tapd_jax.steps import Rollout, make_a2c_steps, make_distill_step, make_explore_steps, make_progressive_steps

PHASE_FIELDS = ("phase_index", "env_step", "kind", "label", "task", "visit", "env_steps", "wall_s", "resumed")
RESULTS_FIELDS = ("env_step", "phase_index", "after_task", "visit", "eval_task", "network", "score", "episodes", "agent_steps")


class Stopped(Exception):
    """The run stopped on request (a signal); `checkpoint` is where `--resume` goes on from."""

    def __init__(self, signum: int, checkpoint: Path | None):
        super().__init__(f"stopped by signal {signum}")
        self.signum, self.checkpoint = signum, checkpoint


class NumericalError(Exception):
    """A non-finite loss, gradient or parameter; the message names phase, task, step and term."""


def ewc_active(cfg, *, fishers_done: int, phase_steps_done: int) -> bool:
    """Online EWC is on once a Fisher exists (from the second compress, or the second task of the
    Online EWC baseline on), after ewc_start env steps of the phase."""
    return fishers_done > 0 and phase_steps_done >= cfg.ewc_start


class Trainer:
    def __init__(self, cfg, run_dir: str | Path, *, progress_bar: bool = True, tensorboard: bool = True):
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        self.spec = run_spec(run_tasks(cfg))
        self.column, self.forward_model = networks(cfg, self.spec)
        self.a2c = make_a2c_steps(self.column, cfg)
        self.distill = make_distill_step(self.column, cfg)
        self.fisher_step = make_fisher_step(self.column, cfg.fisher_target)
        self.explore_steps = make_explore_steps(self.column, self.forward_model, cfg, self.a2c)
        self.agent: AgentState = new_agent(cfg, self.spec)
        self.schedule = schedule(cfg)
        self.logger = RunLogger(self.run_dir, cfg.to_dict(), tensorboard=tensorboard)
        self.checkpointer = Checkpointer(self.run_dir, keep=cfg.keep_checkpoints)
        self.progress_bar = progress_bar
        self.env_step = 0  # env steps over the whole run
        self.compresses_done = 0  # the KB holds something (laterals on) once this is > 0
        self.fishers_done = 0  # a Fisher and an anchor exist (EWC possible) once this is > 0
        self.progressive = make_progressive_steps(self.spec.num_actions, cfg)
        self.active_laterals = False  # whether the current active column was trained reading the KB
        self.last_checkpoint: Path | None = None
        self.start = (0, 0)  # (phase index, env steps of it already done): where run() begins
        self.stop_signal: int | None = None

    @classmethod
    def resume(cls, run_dir: str | Path, **kw) -> Trainer:
        """A trainer positioned at the newest complete checkpoint of run_dir, logs cut back to it."""
        from tapd_jax import config as config_lib

        path = ckpt_lib.resolve(run_dir)
        meta = ckpt_lib.read_meta(path)
        try:
            cfg = config_lib.from_dict(meta["config"])
        except config_lib.ConfigError as e:
            raise CheckpointError(f"checkpoint {path}: its config no longer loads ({e})") from None
        if [dataclasses.asdict(p) for p in schedule(cfg)] != meta.get("schedule"):
            raise CheckpointError(f"checkpoint {path}: its schedule differs from what this code makes of its config")
        agent = ckpt_lib.restore(path, new_agent(cfg, run_spec(run_tasks(cfg)), meta.get("progressive_columns", 0)))
        pos = meta["position"]
        index, done, complete = pos["phase_index"], pos["phase_steps_done"], pos["phase_complete"]

        def keep(row_index: int, row_step: int) -> bool:
            if row_index != index:
                return row_index < index
            return complete or row_step <= meta["env_step"]

        truncate_logs(Path(run_dir), keep)  # before the logger opens the files for appending
        trainer = cls(cfg, run_dir, **kw)
        trainer.agent = agent
        trainer.env_step = meta["env_step"]
        trainer.compresses_done = meta["compresses_done"]
        trainer.fishers_done = meta["fishers_done"]
        trainer.active_laterals = meta["laterals"]
        trainer.last_checkpoint = path
        trainer.start = (index + 1, 0) if complete else (index, done)
        if trainer.start[0] >= len(trainer.schedule):
            trainer.logger.close()
            trainer.checkpointer.close()
            raise CheckpointError(f"run {run_dir} has finished: nothing left to run (final checkpoint {path})")
        return trainer

    def request_stop(self, signum: int) -> None:
        """Finish the current update, checkpoint, and raise Stopped (called from a signal handler)."""
        self.stop_signal = signum

    # ---- the run ----
    def run(self) -> Path:
        runners = {
            "explore": self.explore, "progress": self.progress, "compress": self.compress,
            "fisher": self.fisher, "evaluate": self.evaluate,
        }
        first, done = self.start
        self._phase_log = CsvFile(self.run_dir / "phases.csv", PHASE_FIELDS)
        try:
            for index in range(first, len(self.schedule)):
                phase = self.schedule[index]
                self._check_stop()
                started, steps_before = time.perf_counter(), self.env_step
                runners[phase.kind](index, phase, done if index == first else 0)
                self._phase_log.write(dict(
                    phase_index=index, env_step=self.env_step, kind=phase.kind, label=phase.label, task=phase.task,
                    visit=phase.visit, env_steps=self.env_step - steps_before, wall_s=time.perf_counter() - started,
                    resumed=int(index == first and done > 0),
                ))
                self.checkpoint(index, phase, phase_steps_done=phase.steps, complete=True)
        finally:
            self._phase_log.close()
            self.logger.close()
            self.checkpointer.close()
        assert self.last_checkpoint is not None
        return self.last_checkpoint

    def checkpoint(self, index: int, phase: Phase, *, phase_steps_done: int, complete: bool) -> None:
        """Every phase boundary and every checkpoint_every env steps. Kept for good: the end of each
        task visit (or draw), which holds the KB after it and the active column as it was at the end
        of its progress phase; the others rotate (keep_checkpoints)."""
        meta = {
            "config": self.cfg.to_dict(),
            "position": {
                "phase_index": index,
                "kind": phase.kind,
                "agnostic": phase.agnostic,
                "task": phase.task,
                "visit": phase.visit,
                "phase_steps_done": phase_steps_done,
                "phase_complete": complete,
            },
            "compresses_done": self.compresses_done,
            "fishers_done": self.fishers_done,
            "progressive_columns": len(self.agent.columns),
            "laterals": self.active_laterals,
            "schedule": [dataclasses.asdict(p) for p in self.schedule],
        }
        following = self.schedule[index + 1] if index + 1 < len(self.schedule) else None
        visit_ends = following is None or (following.task, following.visit, following.agnostic) != (
            phase.task, phase.visit, phase.agnostic)
        self.last_checkpoint = self.checkpointer.save(self.env_step, self.agent, meta, permanent=complete and visit_ends)

    def _check_stop(self) -> None:
        if self.stop_signal is not None:
            raise Stopped(self.stop_signal, self.last_checkpoint)

    def _check_finite(self, index: int, phase: Phase, metrics: dict[str, float]) -> None:
        bad = [k for k, v in metrics.items() if not math.isfinite(v)]
        if bad:
            raise NumericalError(
                f"non-finite {', '.join(bad)} in phase {index} ({phase.label} {phase.task} visit {phase.visit + 1}) "
                f"at run env step {self.env_step}; the last good checkpoint is {self.last_checkpoint}"
            )

    # ---- the shared rollout loop ----
    def _rollouts(
        self,
        index: int,
        phase: Phase,
        policy: Callable,
        value_fn: Callable,
        update: Callable[[Rollout, int], dict],
        *,
        sync: Callable[[], None],
        done: int = 0,
        mid_phase_checkpoints: bool = True,
    ) -> None:
        """Rollouts of the phase's task from `done` to phase.steps env steps; `update(batch,
        steps_done)` returns metrics; `sync()` writes the phase's running state into self.agent.
        Without mid-phase checkpoints a stop request abandons the phase (resume redoes it)."""
        cfg = self.cfg
        env = make_env(cfg, phase.task, derive_seed(cfg.seed, index, done))
        collector = RolloutCollector(env, cfg.num_steps, clip_rewards=cfg.clip_rewards)
        per_update = cfg.num_steps * cfg.num_processes
        num_updates = math.ceil(phase.steps / per_update)
        recent: collections.deque[float] = collections.deque(maxlen=10)
        first = done // per_update
        bar = tqdm(
            total=num_updates * per_update,
            initial=first * per_update,
            desc=f"[{index + 1}/{len(self.schedule)}] {phase.label} {phase.task} {'draw' if phase.agnostic else 'visit'} {phase.visit + 1}",
            unit=" steps",
            unit_scale=True,
            disable=not self.progress_bar,
            dynamic_ncols=True,
        )
        start = last_log = time.perf_counter()
        steps_at_log = first * per_update
        try:
            for u in range(first + 1, num_updates + 1):
                batch, episodes = collector.collect(policy, value_fn)
                metrics = {k: float(v) for k, v in jax.device_get(update(batch, (u - 1) * per_update)).items()}
                self._check_finite(index, phase, metrics)
                self.env_step += per_update
                self._log_episodes(index, phase, episodes, recent)
                bar.update(per_update)
                if u % cfg.log_every == 0 or u == num_updates:
                    now = time.perf_counter()
                    row = dict(metrics)
                    row["steps_per_s"] = (u * per_update - steps_at_log) / max(now - last_log, 1e-9)
                    row["recent_score"] = float(np.mean(recent)) if recent else float("nan")
                    row["wall_s"] = now - start
                    self.logger.train(index, self.env_step, phase.label, phase.task, phase.visit, row)
                    bar.set_postfix(score=f"{row['recent_score']:.1f}", sps=f"{row['steps_per_s']:.0f}")
                    last_log, steps_at_log = now, u * per_update
                if u == num_updates:
                    continue
                crossed = self.env_step // cfg.checkpoint_every > (self.env_step - per_update) // cfg.checkpoint_every
                if self.stop_signal is not None and not mid_phase_checkpoints:
                    self._check_stop()
                if (crossed or self.stop_signal is not None) and mid_phase_checkpoints:
                    sync()
                    self.checkpoint(index, phase, phase_steps_done=u * per_update, complete=False)
                    self._check_stop()
        finally:
            bar.close()
            env.close()
        sync()

    def _log_episodes(self, index: int, phase: Phase, episodes: list[Episode], recent: collections.deque) -> None:
        for ep in episodes:
            recent.append(ep.score)
            self.logger.episode(index, self.env_step, phase.label, phase.task, phase.visit, ep.score, ep.length)

    # ---- phases ----
    def _start_active(self, fresh: bool) -> bool:
        """Before a progress or explore phase: maybe a fresh active column; laterals read the KB as it is now."""
        if fresh:
            self.agent = reinit_active(self.cfg, self.spec, self.agent)
        self.active_laterals = self.compresses_done > 0
        self.agent = self.agent.replace(lateral_kb=self.agent.kb.params)
        return self.active_laterals

    def _act_active(self, params, kb_params, obs, key, laterals: bool) -> tuple:
        """One acting step of the active column -> (next key, policy output for the collector);
        with laterals the KB's activations come back too, kept for the update (Rollout.kb_activations)."""
        if laterals:
            actions, values, key, kb_acts = self.a2c.act_keeping_kb(params, kb_params, obs, key)
            return key, (np.asarray(actions), values, kb_acts)
        actions, values, key = self.a2c.act(params, kb_params, obs, key, laterals=False)
        return key, (np.asarray(actions), values)

    def progress(self, index: int, phase: Phase, done: int = 0) -> None:
        """A2C on one task, clipped extrinsic reward: a fresh active column reading the KB (P&C,
        TAPD, plain A2C), the one network under online EWC, or the task's progressive column."""
        if self.cfg.method == "online-ewc":
            return self._progress_online_ewc(index, phase, done)
        if self.cfg.method == "progressive-nets":
            return self._progress_column(index, phase, done)
        laterals = self._start_active(fresh=True) if done == 0 else self.active_laterals
        kb_params = self.agent.lateral_kb  # frozen for the whole phase
        active, key = self.agent.active, self.agent.key

        def policy(obs):
            nonlocal key
            key, out = self._act_active(active.params, kb_params, obs, key, laterals)
            return out

        def value_fn(obs):
            return self.a2c.value(active.params, kb_params, obs, laterals=laterals)

        def update(batch, _done):
            nonlocal active
            active, metrics = self.a2c.update(active, kb_params, batch, laterals=laterals)
            jax.block_until_ready(active.params)  # the host reuses the rollout buffers next
            return metrics

        def sync():
            self.agent = self.agent.replace(active=active, key=key)

        self._rollouts(index, phase, policy, value_fn, update, sync=sync, done=done)

    def _progress_online_ewc(self, index: int, phase: Phase, done: int) -> None:
        """Online EWC: the same network on every task, never re-initialised; the penalty on its
        parameters from the second task on, once ewc_start env steps of the phase have passed."""
        cfg = self.cfg
        active, key = self.agent.active, self.agent.key
        fisher, anchor = self.agent.fisher, self.agent.anchor
        self.active_laterals = False

        def policy(obs):
            nonlocal key
            actions, values, key = self.a2c.act(active.params, active.params, obs, key, laterals=False)
            return np.asarray(actions), values

        def update(batch, steps_done):
            nonlocal active
            on = ewc_active(cfg, fishers_done=self.fishers_done, phase_steps_done=steps_done)
            active, metrics = self.a2c.update_ewc(active, batch, fisher, anchor, jnp.float32(cfg.ewc_lambda if on else 0.0))
            jax.block_until_ready(active.params)
            return {**metrics, "ewc_on": float(on)}

        def sync():
            self.agent = self.agent.replace(active=active, key=key)

        value_fn = lambda obs: self.a2c.value(active.params, active.params, obs, laterals=False)  # noqa: E731
        self._rollouts(index, phase, policy, value_fn, update, sync=sync, done=done)

    def _progress_column(self, index: int, phase: Phase, done: int) -> None:
        """Progressive Nets: the first visit to a task adds its column (adaptors from every earlier
        column, which stay frozen); later visits train the task's own column again."""
        k = self.cfg.tasks.index(phase.task)
        columns = list(self.agent.columns)
        if k == len(columns):
            key, sub = jax.random.split(self.agent.key)
            columns.append(new_progressive_column(self.cfg, self.spec, k, sub))
            self.agent = self.agent.replace(columns=tuple(columns), key=key)
            self._log_column(k, phase.task)
        frozen = tuple(c.params for c in columns[:k])
        state, key = columns[k], self.agent.key

        def policy(obs):
            nonlocal key
            actions, values, key = self.progressive.act((*frozen, state.params), obs, key)
            return np.asarray(actions), values

        def value_fn(obs):
            return self.progressive.act((*frozen, state.params), obs, key)[1]

        def update(batch, _done):
            nonlocal state
            state, metrics = self.progressive.update(state, frozen, batch)
            jax.block_until_ready(state.params)
            return metrics

        def sync():
            cols = list(self.agent.columns)
            cols[k] = state
            self.agent = self.agent.replace(columns=tuple(cols), key=key)

        self._rollouts(index, phase, policy, value_fn, update, sync=sync, done=done)

    def _log_column(self, k: int, task: str) -> None:
        """The scalability point of the paper: parameters added by each new column."""
        counts = [param_count(c.params) for c in self.agent.columns]
        log = CsvFile(self.run_dir / "columns.csv", ("column", "task", "params", "total_params"))
        log.write({"column": k, "task": task, "params": counts[k], "total_params": sum(counts)})
        log.close()
        print(f"progressive column {k} for {task}: {counts[k]:,} parameters, {sum(counts):,} in all", file=sys.stderr)

    def explore(self, index: int, phase: Phase, done: int = 0) -> None:
        """Task-agnostic exploration: A2C on the intrinsic reward only, the forward model learning
        alongside (it persists across the whole phase). Extrinsic rewards are logged, never used."""
        laterals = self._start_active(fresh=self.cfg.agnostic_new_column) if done == 0 else self.active_laterals
        kb_params = self.agent.lateral_kb
        active, forward, key = self.agent.active, self.agent.forward, self.agent.key

        def policy(obs):
            nonlocal key
            key, out = self._act_active(active.params, kb_params, obs, key, laterals)
            return out

        def update(batch, _done):
            nonlocal active, forward
            active, forward, metrics = self.explore_steps.update(active, forward, kb_params, batch, laterals=laterals)
            jax.block_until_ready(active.params)
            return metrics

        def sync():
            self.agent = self.agent.replace(active=active, forward=forward, key=key)

        # truncations do not bootstrap a non-episodic intrinsic return; with intrinsic_episodic they do
        value_fn = lambda obs: self.a2c.value(active.params, kb_params, obs, laterals=laterals)  # noqa: E731
        self._rollouts(index, phase, policy, value_fn, update, sync=sync, done=done)

    def compress(self, index: int, phase: Phase, done: int = 0) -> None:
        """Distil the active column into the KB; online EWC from the second compress on, once
        ewc_start env steps of this phase have passed. The active column is not touched."""
        cfg, agent = self.cfg, self.agent
        active_params, teacher_kb, laterals = agent.active.params, agent.lateral_kb, self.active_laterals
        fisher, anchor = agent.fisher, agent.anchor
        kb, key = agent.kb, agent.key
        kb_acts = cfg.compress_actor == "kb"

        def policy(obs):
            nonlocal key
            if kb_acts:
                actions, values, key = self.a2c.act(kb.params, kb.params, obs, key, laterals=False)
            else:
                actions, values, key = self.a2c.act(active_params, teacher_kb, obs, key, laterals=laterals)
            return np.asarray(actions), values

        def update(batch, done):
            nonlocal kb
            ewc_on = ewc_active(cfg, fishers_done=self.fishers_done, phase_steps_done=done)
            obs = batch.obs[:-1].reshape(-1, *batch.obs.shape[2:])
            kb, metrics = self.distill(
                kb, active_params, teacher_kb, obs, fisher, anchor, jnp.float32(cfg.ewc_lambda if ewc_on else 0.0),
                laterals=laterals,
            )
            jax.block_until_ready(kb.params)
            return {**metrics, "ewc_on": float(ewc_on)}

        def sync():
            self.agent = self.agent.replace(kb=kb, key=key)

        self._rollouts(index, phase, policy, lambda obs: np.zeros(obs.shape[0], np.float32), update, sync=sync, done=done)
        self.compresses_done += 1

    def fisher(self, index: int, phase: Phase, done: int = 0) -> None:
        """The KB acts for phase.steps samples; F <- ewc_gamma F + F_new (per-sample), theta* <- KB.

        The advantages A_t are n-step ones under the KB's value head, with the rewards the phase
        learns from: clipped extrinsic ones, or intrinsic ones in the task-agnostic phase.
        """
        cfg, key = self.cfg, self.agent.key
        # the KB's Fisher (P&C, TAPD); Online EWC estimates it on its one network
        kb_params = self.agent.active.params if cfg.method == "online-ewc" else self.agent.kb.params
        forward_params = self.agent.forward.params
        obs, actions, advantages = [], [], []

        def policy(o):
            nonlocal key
            a, v, key = self.a2c.act(kb_params, kb_params, o, key, laterals=False)
            return np.asarray(a), v

        def value_fn(o):
            return self.a2c.value(kb_params, kb_params, o, laterals=False)

        def collect(batch, _done):
            if phase.agnostic:
                rewards, _ = self.explore_steps.rewards(forward_params, batch)
                batch = batch.replace(rewards=rewards)
                if not cfg.intrinsic_episodic:
                    batch = batch.replace(terminals=np.zeros_like(batch.terminals), truncations=np.zeros_like(batch.truncations))
            adv = np.asarray(self.a2c.advantages(kb_params, kb_params, batch, laterals=False)).reshape(-1)
            obs.append(batch.obs[:-1].reshape(-1, *batch.obs.shape[2:]).copy())
            actions.append(batch.actions.reshape(-1).copy())
            advantages.append(adv)
            return {"advantage_abs_mean": float(np.mean(np.abs(adv)))}

        def sync():
            self.agent = self.agent.replace(key=key)

        start = time.perf_counter()
        self._rollouts(index, phase, policy, value_fn, collect, sync=sync, mid_phase_checkpoints=False)
        n = phase.steps
        new = fisher_diagonal(
            self.fisher_step, kb_params, np.concatenate(obs)[:n], np.concatenate(actions)[:n],
            np.concatenate(advantages)[:n], batch_size=cfg.batch_size_fisher,
        )
        if cfg.fisher_minmax:
            new = minmax_normalise(new)
        leaves = jax.tree.leaves(new)
        stats = {
            "samples": n,
            "fisher_new_mean": float(sum(jnp.sum(f) for f in leaves) / sum(f.size for f in leaves)),
            "fisher_new_max": float(max(jnp.max(f) for f in leaves)),
        }
        self._check_finite(index, phase, stats)  # a non-finite Fisher would poison every later compress
        # The running Fisher starts at zeros, so the first update is F_new itself.
        self.agent = self.agent.replace(fisher=online_update(self.agent.fisher, new, gamma=cfg.ewc_gamma), anchor=kb_params)
        self.fishers_done += 1
        self.logger.train(index, self.env_step, f"{phase.label}_estimate", phase.task, phase.visit,
                          {**stats, "wall_s": time.perf_counter() - start})

    def evaluate(self, index: int, phase: Phase, done: int = 0) -> None:
        """Active column (with its laterals) and KB on every task of the run; appends to results.csv."""
        cfg = self.cfg
        results = CsvFile(self.run_dir / "results.csv", RESULTS_FIELDS)
        # every evaluation uses the same env seeds (cfg.seed), so visits compare like with like and
        # `bin/evaluate --steps eval_steps` on the checkpoint reproduces these numbers
        nets = {"online-ewc": ("active",), "progressive-nets": ("column",)}.get(cfg.method, ("active", "kb"))
        pairs = [(j, task, network) for j, task in enumerate(cfg.tasks) for network in nets
                 if network != "column" or j < len(self.agent.columns)]  # a column exists once its task was visited
        bar = tqdm(pairs, desc=f"[{index + 1}/{len(self.schedule)}] evaluate after {phase.task} visit {phase.visit + 1}",
                   disable=not self.progress_bar, dynamic_ncols=True, unit=" evals")
        try:
            for j, task, network in bar:
                self._check_stop()  # a stop abandons the evaluation; resume redoes it whole
                act = make_act(self.a2c, self.agent, network, laterals=self.active_laterals,
                               progressive=self.progressive, task_index=j)
                result = evaluate(cfg, act, task, agent_steps=phase.steps, num_envs=cfg.eval_envs, seed=cfg.seed)
                results.write(dict(
                    env_step=self.env_step, phase_index=index, after_task=phase.task, visit=phase.visit,
                    eval_task=task, network="active" if network == "column" else network, score=result.mean, episodes=len(result.scores),
                    agent_steps=result.agent_steps,
                ))
        finally:
            bar.close()
            results.close()
