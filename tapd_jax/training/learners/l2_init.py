"""L2-init (Kumar et al. 2023, "Maintaining plasticity in continual learning via regenerative
regularization"; REMARL2's baseline): finetune's one network, never re-initialised, trained on each
task in turn by A2C plus (c / 2) sum (theta - theta_0)^2, a pull toward its own initial weights.

theta_0 is not stored: the network starts from the first task's first phase's "init" stream
(`experiment.streams`), so each phase draws it again from that key, bit for bit what `begin`
built, and a checkpoint holds nothing of it.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from tapd_jax.core.batch import Rollout
from tapd_jax.core.state import TrainState, make_optimizer, networks, new_column_state
from tapd_jax.core.steps import a2c_step
from tapd_jax.experiment.methods import Phase
from tapd_jax.experiment.streams import phase_key
from tapd_jax.training.learners.baselines import OnlineEWCLearner


def l2_init_penalty(params: Any, initial: Any, coef: float | jax.Array) -> jax.Array:
    """(coef / 2) * sum_i (theta_i - theta_0,i)^2 over every parameter of the tree."""
    terms = jax.tree.map(
        lambda p, p0: jnp.sum((p - jax.lax.stop_gradient(p0)) ** 2), params, initial
    )
    return 0.5 * coef * sum(jax.tree.leaves(terms))


@struct.dataclass
class L2InitCarry:
    network: TrainState  # the one network
    initial: Any  # theta_0: its parameters before the first update
    key: jax.Array


class L2InitLearner(OnlineEWCLearner):
    """progress_l2: A2C of the one network plus the pull toward theta_0 (config `l2_init_coef`),
    from the first update of the first task on. Its begin, act, value and write are finetune's."""

    def __init__(self, steps):
        super().__init__(steps)
        column = networks(steps.hp.network, steps.spec)[0].clone(lateral_columns=0)
        self._forward = lambda params, obs: column.apply(params, obs)[:2]
        self._tx = make_optimizer(steps.hp.optimiser)

    def initial_params(self, phase: Phase) -> Any:
        """theta_0: what begin drew at the first task's first visit."""
        first = dataclasses.replace(phase, task=self.cfg.tasks[0], visit=0)
        key = phase_key(self.cfg.seed, first, "init")
        return new_column_state(self.steps.hp, self.steps.spec, key, adaptors=False).params

    def init(self, agent, position, phase) -> L2InitCarry:
        return L2InitCarry(network=agent.network, initial=self.initial_params(phase), key=agent.key)

    def _update(self, carry: L2InitCarry, batch: Rollout):
        coef = jnp.float32(self.cfg.l2_init_coef)
        network, metrics = a2c_step(
            self._forward,
            carry.network,
            batch,
            self._tx,
            self.steps.hp.a2c,
            lambda params: l2_init_penalty(params, carry.initial, coef),
        )
        metrics["l2_init"] = metrics.pop("ewc")  # a2c_step names its extra term ewc
        return carry.replace(network=network), metrics
