"""The KB's learners: compress (distil the active column into the KB under online EWC) and
fisher (the KB's per-sample Fisher, its online update and the anchor)."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from tapd_jax.core.batch import Rollout
from tapd_jax.core.fisher import normalise, online_update
from tapd_jax.core.reward_norm import RewardStats
from tapd_jax.core.state import (
    TrainState,
)
from tapd_jax.training.learners.base import (
    Learner,
    advantage_normalised,
    count_env_steps,
    ewc_switch,
)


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
    # weight of the KB value regression (0 in task-agnostic compresses under agnostic_kb_value none)
    value_coef: jax.Array
    laterals: bool = struct.field(pytree_node=False)


class CompressLearner(Learner):
    """compress: distil the active column (the teacher, reading the KB as it was during its
    progress phase, so it stays fixed while the KB moves) into the KB: KL + value regression +
    online EWC from the second compress on, after ewc_start env steps of the phase. The KB acts
    (paper Algorithm 2) unless compress_actor is active. In the task-agnostic phase the teacher's
    value is an intrinsic one: agnostic_kb_value none leaves it out of the KB."""

    parts = ("active", "kb", "lateral_kb", "fisher", "anchor")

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
        return carry.replace(kb=kb, steps_done=count_env_steps(carry.steps_done, batch)), {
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
    # a phase is a few rollouts (batch_size_fisher x num_steps_fisher samples): a fused program per
    # game would take longer to compile than the updates it fuses run (docs/benchmarks.md)
    fuses = False

    parts = ("fisher", "anchor")

    def init(self, agent, position, phase) -> FisherCarry:
        kb = agent.keeper.params  # the KB, or the one network of Online EWC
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
            sums=jax.tree.map(jnp.add, carry.sums, sums),
            steps_done=count_env_steps(carry.steps_done, batch),
        )
        return carry, {"advantage_abs_mean": raw_abs_mean}

    def write(self, carry: FisherCarry, agent):
        return agent.replace(key=carry.key)

    def finish(self, carry: FisherCarry, agent, position, phase):
        new = normalise(jax.tree.map(lambda s: s / phase.steps, carry.sums), self.cfg.fisher_norm)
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
