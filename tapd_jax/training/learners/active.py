"""The active column's learners: progress (A2C of a fresh column reading the KB) and explore
(A2C on the intrinsic reward, the forward model learning beside it)."""

from __future__ import annotations

from typing import Any

import jax
from flax import struct

from tapd_jax.core.batch import Rollout
from tapd_jax.core.reward_norm import RewardStats
from tapd_jax.core.state import (
    TrainState,
    reinit_active,
    reset_kb_value_head,
)
from tapd_jax.experiment.streams import phase_key
from tapd_jax.training.learners.base import (
    Learner,
)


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

    parts = ("active",)

    def fresh_column(self) -> bool:
        return True

    def begin(self, agent, position, phase):
        seed, spec = self.cfg.seed, self.steps.spec
        if self.cfg.agnostic_kb_value == "reset" and phase.after_agnostic:
            agent = reset_kb_value_head(
                self.steps.hp, spec, agent, phase_key(seed, phase, "kb_value")
            )
        if self.fresh_column():  # a new active column, adaptors and optimiser state
            agent = reinit_active(self.steps.hp, spec, agent, phase_key(seed, phase, "init"))
        if agent.kb is not None:  # the KB as it is now, frozen for the phase
            agent = agent.replace(lateral_kb=agent.kb.params)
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

    parts = ("active", "forward", "intrinsic")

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
