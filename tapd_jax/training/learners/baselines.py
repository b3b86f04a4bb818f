"""The baselines' learners: Online EWC's one network under its penalty, and Progressive Nets'
columns."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from tapd_jax.core.batch import Rollout
from tapd_jax.core.state import (
    TrainState,
    new_column_state,
    new_progressive_column,
    param_count,
)
from tapd_jax.experiment.methods import Phase
from tapd_jax.experiment.runfiles import COLUMNS
from tapd_jax.experiment.streams import phase_key
from tapd_jax.training.learners.base import (
    Learner,
    Record,
    count_env_steps,
    ewc_switch,
)


@struct.dataclass
class EWCCarry:
    network: TrainState  # the one network (Online EWC's, finetune's)
    fisher: Any
    anchor: Any
    key: jax.Array
    steps_done: jax.Array
    # static: a Fisher exists (else the plain A2C step, finetune's always, is the one compiled)
    ewc_possible: bool = struct.field(pytree_node=False)


class OnlineEWCLearner(Learner):
    """progress_ewc: A2C of the one network, never re-initialised, plus (lambda/2) sum F (theta -
    theta*)^2 from the second task on, after ewc_start env steps of the phase."""

    parts = ("network",)

    def begin(self, agent, position, phase):
        if phase.visit == 0 and phase.task == self.cfg.tasks[0]:
            # the one network starts with the first task, from that phase's own stream: the column
            # every method's first progress phase starts from (common random numbers)
            key = phase_key(self.cfg.seed, phase, "init")
            agent = agent.replace(
                network=new_column_state(self.steps.hp, self.steps.spec, key, adaptors=False)
            )
        return agent, position.replace(laterals=False)

    def init(self, agent, position, phase) -> EWCCarry:
        return EWCCarry(
            network=agent.network,
            fisher=agent.fisher,
            anchor=agent.anchor,
            key=agent.key,
            steps_done=jnp.int32(position.phase_steps_done),
            ewc_possible=position.fishers_done > 0,
        )

    def act(self, carry: EWCCarry, obs):
        actions, _, key = self.steps.a2c.act(
            carry.network.params, None, obs, carry.key, laterals=False
        )
        return actions, carry.replace(key=key), None

    def value(self, carry: EWCCarry, obs):
        return self.steps.a2c.value(carry.network.params, None, obs, laterals=False)

    def _update(self, carry: EWCCarry, batch: Rollout):
        steps_done = count_env_steps(carry.steps_done, batch)
        if not carry.ewc_possible:
            # no Fisher yet (Online EWC's first task; finetune throughout): the plain A2C step, the
            # very computation of the other methods' progress phases, not one with a zero penalty
            network, metrics = self.steps.a2c.update(carry.network, None, batch, laterals=False)
            metrics = {**metrics, "ewc": jnp.float32(0.0), "ewc_on": jnp.float32(0.0)}
            return carry.replace(network=network, steps_done=steps_done), metrics
        on, ewc_lambda = ewc_switch(self.cfg, jnp.bool_(True), carry.steps_done)
        network, metrics = self.steps.a2c.update_ewc(
            carry.network, batch, carry.fisher, carry.anchor, ewc_lambda
        )
        return carry.replace(network=network, steps_done=steps_done), {
            **metrics,
            "ewc_on": on.astype(jnp.float32),
        }

    def write(self, carry: EWCCarry, agent):
        return agent.replace(network=carry.network, key=carry.key)


@struct.dataclass
class ColumnCarry:
    column: TrainState  # the task's own column
    frozen: tuple  # the parameters of every earlier column (their count fixes the architecture)
    key: jax.Array


class ColumnLearner(Learner):
    """progress_column: Progressive Nets. The first visit to a task adds its column (adaptors from
    every earlier column, which stay frozen); later visits train the task's own column again."""

    parts = ("columns",)

    def _index(self, phase: Phase) -> int:
        return self.cfg.tasks.index(phase.task)

    def begin(self, agent, position, phase):
        k = self._index(phase)
        if k == len(agent.columns):
            key = phase_key(self.cfg.seed, phase, "init")
            column = new_progressive_column(self.steps.hp, self.steps.spec, k, key)
            agent = agent.replace(columns=(*agent.columns, column))
        return agent, position.replace(laterals=False)

    def begun(self, agent, phase) -> Record | None:
        """A first visit added the task's column: its parameters (the scalability point of the
        paper: a column and one adaptor set per earlier column) go to columns.csv."""
        if phase.visit > 0:
            return None
        counts = [param_count(c.params) for c in agent.columns]
        k, total = self._index(phase), sum(counts)
        row = {"column": k, "task": phase.task, "params": counts[k], "total_params": total}
        message = (
            f"progressive column {k} for {phase.task}: {counts[k]:,} parameters, {total:,} in all"
        )
        return Record(COLUMNS, row, message)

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
