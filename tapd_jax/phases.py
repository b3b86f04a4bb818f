"""The phases a schedule is made of, run by one `Trainer` that owns the agent state, logs and checkpoints.

The trainer is the only stateful piece: it threads the pure `AgentState` through the jitted steps,
steps the envs on the host, and counts env steps over the whole run (the checkpoint step).
"""

from __future__ import annotations

import collections
import math
import time
from pathlib import Path

import jax
import numpy as np
from tqdm import tqdm

from tapd_jax.checkpoint import Checkpointer
from tapd_jax.envs import derive_seed, make_env, run_spec
from tapd_jax.logger import RunLogger
from tapd_jax.methods import Phase, schedule
from tapd_jax.rollout import RolloutCollector
from tapd_jax.state import AgentState, networks, new_agent, reinit_active
from tapd_jax.steps import make_a2c_steps


class Trainer:
    def __init__(self, cfg, run_dir: str | Path, *, progress_bar: bool = True, tensorboard: bool = True):
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        self.spec = run_spec(tuple(cfg.tasks))
        self.column, self.forward_model = networks(cfg, self.spec)
        self.a2c = make_a2c_steps(self.column, cfg)
        self.agent: AgentState = new_agent(cfg, self.spec)
        self.schedule = schedule(cfg)
        self.logger = RunLogger(self.run_dir, cfg.to_dict(), tensorboard=tensorboard)
        self.checkpointer = Checkpointer(self.run_dir, keep=cfg.keep_checkpoints)
        self.progress_bar = progress_bar
        self.env_step = 0  # env steps over the whole run
        self.laterals = False  # on once the KB holds something (after the first compress)
        self.last_checkpoint: Path | None = None

    # ---- the run ----
    def run(self) -> Path:
        try:
            for index, phase in enumerate(self.schedule):
                if phase.kind == "progress":
                    self.progress(index, phase)
                else:
                    raise ValueError(f"unknown phase kind {phase.kind!r}")
                self.checkpoint(index, phase, phase_steps_done=phase.steps, boundary=True)
        finally:
            self.logger.close()
            self.checkpointer.close()
        assert self.last_checkpoint is not None
        return self.last_checkpoint

    def checkpoint(self, index: int, phase: Phase, *, phase_steps_done: int, boundary: bool) -> None:
        meta = {
            "config": self.cfg.to_dict(),
            "position": {
                "phase_index": index,
                "kind": phase.kind,
                "task": phase.task,
                "visit": phase.visit,
                "phase_steps_done": phase_steps_done,
                "phase_complete": boundary,
            },
            "laterals": self.laterals,
        }
        self.last_checkpoint = self.checkpointer.save(self.env_step, self.agent, meta, boundary=boundary)

    # ---- phases ----
    def progress(self, index: int, phase: Phase) -> None:
        """A2C of a freshly initialised active column on one task, extrinsic (clipped) reward."""
        cfg = self.cfg
        self.agent = reinit_active(cfg, self.spec, self.agent)
        env = make_env(cfg, phase.task, derive_seed(cfg.seed, index))
        collector = RolloutCollector(env, cfg.num_steps, clip_rewards=cfg.clip_rewards)
        per_update = cfg.num_steps * cfg.num_processes
        num_updates = math.ceil(phase.steps / per_update)
        laterals = self.laterals
        kb_params = self.agent.kb.params
        key = self.agent.key
        active = self.agent.active

        def policy(obs):
            nonlocal key
            actions, values, key = self.a2c.act(active.params, kb_params, obs, key, laterals=laterals)
            return np.asarray(actions), values

        def value_fn(obs):
            return self.a2c.value(active.params, kb_params, obs, laterals=laterals)

        recent = collections.deque(maxlen=10)
        bar = tqdm(
            total=num_updates * per_update,
            desc=f"[{index + 1}/{len(self.schedule)}] progress {phase.task} visit {phase.visit + 1}",
            unit=" steps",
            unit_scale=True,
            disable=not self.progress_bar,
            dynamic_ncols=True,
        )
        start = last_log = time.perf_counter()
        steps_at_log = 0
        try:
            for update in range(1, num_updates + 1):
                batch, episodes = collector.collect(policy, value_fn)
                active, metrics = self.a2c.update(active, kb_params, batch, laterals=laterals)
                jax.block_until_ready(active.params)  # the host reuses the rollout buffers next
                self.env_step += per_update
                for ep in episodes:
                    recent.append(ep.score)
                    self.logger.episode(self.env_step, phase.kind, phase.task, phase.visit, ep.score, ep.length)
                bar.update(per_update)
                if update % cfg.log_every == 0 or update == num_updates:
                    now = time.perf_counter()
                    done = update * per_update
                    row = {k: float(v) for k, v in metrics.items()}
                    row["steps_per_s"] = (done - steps_at_log) / max(now - last_log, 1e-9)
                    row["recent_score"] = float(np.mean(recent)) if recent else float("nan")
                    row["wall_s"] = now - start
                    self.logger.train(self.env_step, phase.kind, phase.task, phase.visit, row)
                    bar.set_postfix(score=f"{row['recent_score']:.1f}", sps=f"{row['steps_per_s']:.0f}")
                    last_log, steps_at_log = now, done
                if self.env_step // cfg.checkpoint_every > (self.env_step - per_update) // cfg.checkpoint_every:
                    self.agent = self.agent.replace(active=active, key=key)
                    if update < num_updates:
                        self.checkpoint(index, phase, phase_steps_done=update * per_update, boundary=False)
        finally:
            bar.close()
            env.close()
        self.agent = self.agent.replace(active=active, key=key)
