"""One learner per phase kind: what a phase trains, how it acts, and what it leaves behind.

Every rollout learner has the same interface, over a *carry* (a pytree holding the phase's
running state: the train states it moves, the parameters it reads, the RNG key and its counters):

- `begin(agent, position, phase) -> (agent, position)`: once, when the phase starts (not when a
  run resumes inside it): a fresh active column, laterals on or off, a new Progressive column;
- `init(agent, position, phase) -> carry`: the running state, taken from the agent;
- `act(carry, obs) -> (actions, carry, extras)`: one acting step (extras: the KB activations the
  update reuses, or None);
- `value(carry, obs) -> values`: V of a truncated episode's final observation (None: no returns);
- `update(carry, batch) -> (carry, metrics)`: one update on a rollout;
- `write(carry, agent) -> agent`: the running state back into the agent (mid-phase checkpoints);
- `finish(carry, agent, position, phase) -> (agent, position, summary)`: after the last update;
  `summary` (or None) is a row of numbers for the `<label>_estimate` log.

act, value and update are pure functions built from the jitted steps (`steps.py`), so a host loop
(`loop.py`) and a `lax.scan` over JAX-native envs can drive them alike. Learners know nothing of
the loop, the runner, logs or files; `checkpoints_mid_phase` False means a stop inside the phase
abandons it (the resumed run redoes it whole).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from tapd_jax.core.batch import Rollout
from tapd_jax.core.fisher import make_fisher_step, minmax_normalise, online_update
from tapd_jax.core.reward_norm import RewardStats
from tapd_jax.core.spec import EnvSpec
from tapd_jax.core.state import (
    AgentState,
    RunPosition,
    TrainState,
    networks,
    new_progressive_column,
    reinit_active,
    reset_kb_value_head,
)
from tapd_jax.core.steps import (
    make_a2c_steps,
    make_distill_step,
    make_explore_steps,
    make_progressive_steps,
)
from tapd_jax.experiment.methods import Phase, agnostic_draws
from tapd_jax.training.evaluation import Act, make_act


@dataclasses.dataclass(frozen=True)
class RunSteps:
    """The jitted steps of one run's networks, built once and shared by its learners."""

    cfg: Any
    spec: EnvSpec
    a2c: Any
    distill: Any
    fisher: Any
    explore: Any
    progressive: Any

    @classmethod
    def build(cls, cfg, spec: EnvSpec) -> RunSteps:
        column, forward_model = networks(cfg, spec)
        a2c = make_a2c_steps(column, cfg)
        return cls(
            cfg,
            spec,
            a2c,
            make_distill_step(column, cfg),
            make_fisher_step(column, cfg.fisher_target),
            make_explore_steps(column, forward_model, cfg, a2c),
            make_progressive_steps(spec.num_actions, cfg),
        )


def advantage_normalised(advantages: jax.Array) -> jax.Array:
    """A / sqrt(mean(A^2)) over a rollout's samples (fisher_advantage_norm); all-zero A stay zero."""
    return advantages / jnp.sqrt(jnp.mean(advantages**2) + 1e-12)


def _count(carry_steps: jax.Array, batch: Rollout) -> jax.Array:
    return carry_steps + batch.actions.size  # env steps: T x N


def ewc_switch(cfg, ewc_possible: jax.Array, steps_done: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Online EWC is on once a Fisher exists, after ewc_start env steps of the phase -> (on, the
    penalty's factor: lambda, or lambda * ewc_gamma as the paper's eq. 10 has it)."""
    on = ewc_possible & (steps_done >= cfg.ewc_start)
    factor = cfg.ewc_lambda * (cfg.ewc_gamma if cfg.ewc_penalty_gamma else 1.0)
    return on, jnp.where(on, jnp.float32(factor), jnp.float32(0.0))


class Learner:
    """Defaults of the interface above; subclasses define init, act, update, write. A subclass
    whose update composes several steps defines `_update` instead, and it is jitted whole."""

    checkpoints_mid_phase = True

    def __init__(self, steps: RunSteps):
        self.steps, self.cfg = steps, steps.cfg
        if hasattr(self, "_update"):
            self.update = jax.jit(self._update)

    def begin(
        self, agent: AgentState, position: RunPosition, phase: Phase
    ) -> tuple[AgentState, RunPosition]:
        return agent, position

    value = None  # value(carry, obs) -> V for truncation bootstraps; None: the phase learns from no returns

    def finish(self, carry: Any, agent: AgentState, position: RunPosition, phase: Phase):
        return self.write(carry, agent), position, None


# ---------------------------------------------------------------- the active column
@struct.dataclass
class ActiveCarry:
    active: TrainState
    kb_params: Any  # the KB the laterals read, as it was when the phase began (None: laterals off)
    forward: TrainState | None  # the forward model (explore only)
    intrinsic: RewardStats | None  # the intrinsic reward's running statistics (explore only)
    key: jax.Array
    laterals: bool = struct.field(pytree_node=False)  # static: two compilations, never one per call


class ProgressLearner(Learner):
    """progress: A2C of a fresh active column on the task's clipped extrinsic reward, reading the
    KB through its laterals once the KB holds a compress (P&C, TAPD, plain A2C)."""

    def fresh_column(self) -> bool:
        return True

    def begin(self, agent, position, phase):
        if (
            self.cfg.agnostic_kb_value == "reset"
            and not phase.agnostic
            and self.cfg.method == "tapd"
            and position.compresses_done == len(agnostic_draws(self.cfg))
        ):  # the task-agnostic phase just ended
            agent = reset_kb_value_head(self.cfg, self.steps.spec, agent)
        if self.fresh_column():  # a new active column, adaptors and optimiser state
            agent = reinit_active(self.cfg, self.steps.spec, agent)
        agent = agent.replace(
            lateral_kb=agent.kb.params
        )  # the KB as it is now, frozen for the phase
        return agent, position.replace(laterals=position.compresses_done > 0)

    def init(self, agent, position, phase) -> ActiveCarry:
        return ActiveCarry(
            active=agent.active,
            kb_params=agent.lateral_kb if position.laterals else None,
            forward=None,
            intrinsic=None,
            key=agent.key,
            laterals=position.laterals,
        )

    def act(self, carry: ActiveCarry, obs):
        a2c = self.steps.a2c
        if carry.laterals:
            actions, _, key, kb_acts = a2c.act_keeping_kb(
                carry.active.params, carry.kb_params, obs, carry.key
            )
            return actions, carry.replace(key=key), kb_acts
        actions, _, key = a2c.act(carry.active.params, None, obs, carry.key, laterals=False)
        return actions, carry.replace(key=key), None

    def value(self, carry: ActiveCarry, obs):
        return self.steps.a2c.value(
            carry.active.params, carry.kb_params, obs, laterals=carry.laterals
        )

    def update(self, carry: ActiveCarry, batch: Rollout):
        active, metrics = self.steps.a2c.update(
            carry.active, carry.kb_params, batch, laterals=carry.laterals
        )
        return carry.replace(active=active), metrics

    def write(self, carry: ActiveCarry, agent):
        return agent.replace(active=carry.active, key=carry.key)


class ExploreLearner(ProgressLearner):
    """explore: A2C of the active column on the intrinsic reward alone, the forward model learning
    alongside (it persists across the whole task-agnostic phase). Extrinsic rewards are never read.
    The value of a truncated episode is bootstrapped only where the intrinsic return is episodic."""

    def fresh_column(self) -> bool:
        return self.cfg.agnostic_new_column

    def init(self, agent, position, phase) -> ActiveCarry:
        return (
            super()
            .init(agent, position, phase)
            .replace(forward=agent.forward, intrinsic=agent.intrinsic)
        )

    def update(self, carry: ActiveCarry, batch: Rollout):
        active, forward, intrinsic, metrics = self.steps.explore.update(
            carry.active,
            carry.forward,
            carry.intrinsic,
            carry.kb_params,
            batch,
            laterals=carry.laterals,
        )
        return carry.replace(active=active, forward=forward, intrinsic=intrinsic), metrics

    def write(self, carry: ActiveCarry, agent):
        return agent.replace(
            active=carry.active, forward=carry.forward, intrinsic=carry.intrinsic, key=carry.key
        )


# ---------------------------------------------------------------- the KB
@struct.dataclass
class CompressCarry:
    kb: TrainState
    teacher: Any  # the active column's parameters
    teacher_kb: Any  # the KB its laterals read in its progress phase (None: no laterals)
    fisher: Any
    anchor: Any
    key: jax.Array
    steps_done: jax.Array  # env steps of the phase
    ewc_possible: jax.Array  # a Fisher exists
    value_coef: jax.Array  # weight of the KB value regression (0 in task-agnostic compresses under agnostic_kb_value none)
    laterals: bool = struct.field(pytree_node=False)


class CompressLearner(Learner):
    """compress: distil the active column (the teacher, reading the KB as it was during its
    progress phase, so it stays fixed while the KB moves) into the KB: KL + value regression +
    online EWC from the second compress on, after ewc_start env steps of the phase. The KB acts
    (paper Algorithm 2) unless compress_actor is active. In the task-agnostic phase the teacher's
    value is an intrinsic one: agnostic_kb_value none leaves it out of the KB."""

    def init(self, agent, position, phase) -> CompressCarry:
        return CompressCarry(
            kb=agent.kb,
            teacher=agent.active.params,
            teacher_kb=agent.lateral_kb if position.laterals else None,
            fisher=agent.fisher,
            anchor=agent.anchor,
            key=agent.key,
            steps_done=jnp.int32(position.phase_steps_done),
            ewc_possible=jnp.bool_(position.fishers_done > 0),
            value_coef=jnp.float32(
                0.0
                if phase.agnostic and self.cfg.agnostic_kb_value == "none"
                else self.cfg.distill_value_coef
            ),
            laterals=position.laterals,
        )

    def act(self, carry: CompressCarry, obs):
        if self.cfg.compress_actor == "kb":
            actions, _, key = self.steps.a2c.act(
                carry.kb.params, None, obs, carry.key, laterals=False
            )
        else:
            actions, _, key = self.steps.a2c.act(
                carry.teacher, carry.teacher_kb, obs, carry.key, laterals=carry.laterals
            )
        return actions, carry.replace(key=key), None

    def _update(self, carry: CompressCarry, batch: Rollout):
        on, ewc_lambda = ewc_switch(self.cfg, carry.ewc_possible, carry.steps_done)
        obs = batch.obs[:-1].reshape(-1, *batch.obs.shape[2:])
        kb, metrics = self.steps.distill(
            carry.kb,
            carry.teacher,
            carry.teacher_kb,
            obs,
            carry.fisher,
            carry.anchor,
            ewc_lambda,
            carry.value_coef,
            laterals=carry.laterals,
        )
        return carry.replace(kb=kb, steps_done=_count(carry.steps_done, batch)), {
            **metrics,
            "ewc_on": on.astype(jnp.float32),
        }

    def write(self, carry: CompressCarry, agent):
        return agent.replace(kb=carry.kb, key=carry.key)

    def finish(self, carry, agent, position, phase):
        return (
            self.write(carry, agent),
            position.replace(compresses_done=position.compresses_done + 1),
            None,
        )


@struct.dataclass
class FisherCarry:
    params: Any  # the KB, acting
    forward_params: (
        Any  # the forward model giving the intrinsic rewards (task-agnostic phase), else None
    )
    intrinsic: (
        RewardStats | None
    )  # their normalisation's statistics (task-agnostic phase), else None
    key: jax.Array
    sums: Any  # sum over the samples so far of the per-sample squared gradients
    steps_done: jax.Array  # samples collected so far
    samples: jax.Array  # samples the estimate takes (the first ones; a rollout may overshoot)
    agnostic: bool = struct.field(pytree_node=False)


class FisherLearner(Learner):
    """fisher: the KB acts for phase.steps samples; F <- ewc_gamma F + F_new (per-sample
    squared gradients of log pi * A), theta* <- KB. A_t are n-step advantages under the KB's value
    head with the rewards the phase learns from: clipped extrinsic ones, or in the task-agnostic
    phase the intrinsic ones as the explore A2C gets them (normalised with the statistics the
    explore left). fisher_advantage_norm divides each rollout's A by their root mean square, so
    F = mean (A / rms(A))^2 (d log pi)^2: free of the reward scale, and the classical Fisher where
    |A| is constant."""

    checkpoints_mid_phase = False  # samples are not checkpointed: a stopped Fisher phase is redone

    def init(self, agent, position, phase) -> FisherCarry:
        kb = agent.kb.params
        return FisherCarry(
            params=kb,
            forward_params=agent.forward.params if phase.agnostic else None,
            intrinsic=agent.intrinsic if phase.agnostic else None,
            key=agent.key,
            sums=jax.tree.map(jnp.zeros_like, kb),
            steps_done=jnp.int32(0),
            samples=jnp.int32(phase.steps),
            agnostic=phase.agnostic,
        )

    def act(self, carry: FisherCarry, obs):
        actions, _, key = self.steps.a2c.act(carry.params, None, obs, carry.key, laterals=False)
        return actions, carry.replace(key=key), None

    def value(self, carry: FisherCarry, obs):
        return self.steps.a2c.value(carry.params, None, obs, laterals=False)

    def _update(self, carry: FisherCarry, batch: Rollout):
        if carry.agnostic:
            batch, _ = self.steps.explore.intrinsic_batch(
                carry.forward_params, carry.intrinsic, batch
            )
        advantages = self.steps.a2c.advantages(carry.params, None, batch, laterals=False).reshape(
            -1
        )
        raw_abs_mean = jnp.mean(jnp.abs(advantages))
        if self.cfg.fisher_advantage_norm:
            advantages = advantage_normalised(advantages)
        index = carry.steps_done + jnp.arange(advantages.shape[0])
        weights = (index < carry.samples).astype(jnp.float32)
        obs = batch.obs[:-1].reshape(-1, *batch.obs.shape[2:])
        sums = self.steps.fisher(carry.params, obs, batch.actions.reshape(-1), advantages, weights)
        carry = carry.replace(
            sums=jax.tree.map(jnp.add, carry.sums, sums), steps_done=_count(carry.steps_done, batch)
        )
        return carry, {"advantage_abs_mean": raw_abs_mean}

    def write(self, carry: FisherCarry, agent):
        return agent.replace(key=carry.key)

    def finish(self, carry: FisherCarry, agent, position, phase):
        new = jax.tree.map(lambda s: s / phase.steps, carry.sums)
        if self.cfg.fisher_minmax:
            new = minmax_normalise(new)
        leaves = jax.tree.leaves(new)
        summary = {
            "samples": phase.steps,
            "fisher_new_mean": float(sum(jnp.sum(f) for f in leaves) / sum(f.size for f in leaves)),
            "fisher_new_max": float(max(jnp.max(f) for f in leaves)),
        }
        # the running Fisher starts at zeros, so the first update is F_new itself
        agent = self.write(carry, agent).replace(
            fisher=online_update(agent.fisher, new, gamma=self.cfg.ewc_gamma), anchor=carry.params
        )
        return agent, position.replace(fishers_done=position.fishers_done + 1), summary


# ---------------------------------------------------------------- the baselines
@struct.dataclass
class EWCCarry:
    network: TrainState  # Online EWC's one network (held as the KB)
    fisher: Any
    anchor: Any
    key: jax.Array
    steps_done: jax.Array
    ewc_possible: jax.Array


class OnlineEWCLearner(Learner):
    """progress_ewc: A2C of the one network, never re-initialised, plus (lambda/2) sum F (theta -
    theta*)^2 from the second task on, after ewc_start env steps of the phase."""

    def begin(self, agent, position, phase):
        return agent, position.replace(laterals=False)

    def init(self, agent, position, phase) -> EWCCarry:
        return EWCCarry(
            network=agent.kb,
            fisher=agent.fisher,
            anchor=agent.anchor,
            key=agent.key,
            steps_done=jnp.int32(position.phase_steps_done),
            ewc_possible=jnp.bool_(position.fishers_done > 0),
        )

    def act(self, carry: EWCCarry, obs):
        actions, _, key = self.steps.a2c.act(
            carry.network.params, None, obs, carry.key, laterals=False
        )
        return actions, carry.replace(key=key), None

    def value(self, carry: EWCCarry, obs):
        return self.steps.a2c.value(carry.network.params, None, obs, laterals=False)

    def _update(self, carry: EWCCarry, batch: Rollout):
        on, ewc_lambda = ewc_switch(self.cfg, carry.ewc_possible, carry.steps_done)
        network, metrics = self.steps.a2c.update_ewc(
            carry.network, batch, carry.fisher, carry.anchor, ewc_lambda
        )
        return carry.replace(network=network, steps_done=_count(carry.steps_done, batch)), {
            **metrics,
            "ewc_on": on.astype(jnp.float32),
        }

    def write(self, carry: EWCCarry, agent):
        return agent.replace(kb=carry.network, key=carry.key)


@struct.dataclass
class ColumnCarry:
    column: TrainState  # the task's own column
    frozen: tuple  # the parameters of every earlier column (their count fixes the architecture)
    key: jax.Array


class ColumnLearner(Learner):
    """progress_column: Progressive Nets. The first visit to a task adds its column (adaptors from
    every earlier column, which stay frozen); later visits train the task's own column again."""

    def _index(self, phase: Phase) -> int:
        return self.cfg.tasks.index(phase.task)

    def begin(self, agent, position, phase):
        k = self._index(phase)
        if k == len(agent.columns):
            key, sub = jax.random.split(agent.key)
            agent = agent.replace(
                columns=(*agent.columns, new_progressive_column(self.cfg, self.steps.spec, k, sub)),
                key=key,
            )
        return agent, position.replace(laterals=False)

    def init(self, agent, position, phase) -> ColumnCarry:
        k = self._index(phase)
        return ColumnCarry(
            column=agent.columns[k],
            frozen=tuple(c.params for c in agent.columns[:k]),
            key=agent.key,
        )

    def act(self, carry: ColumnCarry, obs):
        actions, _, key = self.steps.progressive.act(
            (*carry.frozen, carry.column.params), obs, carry.key
        )
        return actions, carry.replace(key=key), None

    def value(self, carry: ColumnCarry, obs):
        return self.steps.progressive.act((*carry.frozen, carry.column.params), obs, carry.key)[1]

    def update(self, carry: ColumnCarry, batch: Rollout):
        column, metrics = self.steps.progressive.update(carry.column, carry.frozen, batch)
        return carry.replace(column=column), metrics

    def write(self, carry: ColumnCarry, agent):
        k = len(carry.frozen)
        return agent.replace(
            columns=(*agent.columns[:k], carry.column, *agent.columns[k + 1 :]), key=carry.key
        )


# ---------------------------------------------------------------- evaluation
class Evaluator:
    """evaluate: no learning; the phase's networks (active with its laterals, kb, or each task's
    own Progressive column) on every task of the run, as acting functions for `evaluation.evaluate`."""

    def __init__(self, steps: RunSteps):
        self.steps, self.cfg = steps, steps.cfg

    def acts(
        self, agent: AgentState, position: RunPosition, phase: Phase
    ) -> list[tuple[str, str, Act]]:
        """(task, network, act) in order; a Progressive column exists once its task was visited."""
        out = []
        for j, task in enumerate(self.cfg.tasks):
            for network in phase.networks.split("+"):
                if network == "column" and j >= len(agent.columns):
                    continue
                act = make_act(
                    self.steps.a2c,
                    agent,
                    network,
                    laterals=position.laterals,
                    progressive=self.steps.progressive,
                    task_index=j,
                )
                out.append((task, network, act))
        return out
