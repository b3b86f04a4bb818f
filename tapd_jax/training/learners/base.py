"""What every learner shares: the run's jitted steps, the interface's defaults, the EWC switch
and the run-file record a phase's begin may leave."""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from tapd_jax.core.batch import Rollout
from tapd_jax.core.fisher import make_fisher_step
from tapd_jax.core.hparams import Hyperparams
from tapd_jax.core.spec import EnvSpec
from tapd_jax.core.state import (
    AgentState,
    RunPosition,
    networks,
)
from tapd_jax.core.steps import (
    make_a2c_steps,
    make_distill_step,
    make_explore_steps,
    make_progressive_steps,
)
from tapd_jax.experiment.config import Config
from tapd_jax.experiment.methods import Phase
from tapd_jax.experiment.runfiles import RunFile
from tapd_jax.training.settings import hyperparams


@dataclasses.dataclass(frozen=True)
class RunSteps:
    """The jitted steps of one run's networks, built once and shared by its learners."""

    cfg: Any
    hp: Hyperparams  # the numbers the core's steps were built with (`training.settings`)
    spec: EnvSpec
    a2c: Any
    distill: Any
    fisher: Any
    explore: Any
    progressive: Any

    @classmethod
    def build(cls, cfg: Config, spec: EnvSpec) -> RunSteps:
        hp = hyperparams(cfg)
        column, forward_model = networks(hp.network, spec)
        a2c = make_a2c_steps(column, hp)
        return cls(
            cfg,
            hp,
            spec,
            a2c,
            make_distill_step(column, hp),
            make_fisher_step(column, cfg.fisher_target),
            make_explore_steps(column, forward_model, hp, a2c),
            make_progressive_steps(spec.num_actions, hp),
        )


def advantage_normalised(advantages: jax.Array) -> jax.Array:
    """A / sqrt(mean(A^2)) over a rollout's samples (fisher_advantage_norm); all-zero A stay
    zero."""
    return advantages / jnp.sqrt(jnp.mean(advantages**2) + 1e-12)


def count_env_steps(carry_steps: jax.Array, batch: Rollout) -> jax.Array:
    return carry_steps + batch.actions.size  # env steps: T x N


def ewc_switch(
    cfg: Config, ewc_possible: jax.Array, steps_done: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Online EWC is on once a Fisher exists, after ewc_start env steps of the phase -> (on, the
    penalty's factor: lambda, or lambda * ewc_gamma as the paper's eq. 10 has it)."""
    on = ewc_possible & (steps_done >= cfg.ewc_start)
    factor = cfg.ewc_lambda * (cfg.ewc_gamma if cfg.ewc_penalty_gamma else 1.0)
    return on, jnp.where(on, jnp.float32(factor), jnp.float32(0.0))


@dataclasses.dataclass(frozen=True)
class Record:
    """A row for one of the run's files (what a phase's begin did), and the line that says it."""

    file: RunFile
    row: dict[str, Any]
    message: str


class Learner:
    """Defaults of the interface above; subclasses define init, act, update, write. A subclass
    whose update composes several steps defines `_update` instead, and it is jitted whole."""

    # the AgentState parts (core.state.PARTS) the kind's phases read or write: a run's agent holds
    # those of its schedule's kinds. A checkpoint records its parts and is refused by a run with
    # others, so changing a kind's parts needs a new checkpoint format and its restore path
    parts: tuple[str, ...] = ()
    checkpoints_mid_phase = True
    # whether the loop runs log_every updates a jitted call on JAX-native envs (training.chunks)
    fuses = True

    def __init__(self, steps: RunSteps):
        self.steps, self.cfg = steps, steps.cfg
        if hasattr(self, "_update"):
            self.update = jax.jit(self._update)

    def begin(
        self, agent: AgentState, position: RunPosition, phase: Phase
    ) -> tuple[AgentState, RunPosition]:
        return agent, position

    def begun(self, agent: AgentState, phase: Phase) -> Record | None:
        return None

    # value(carry, obs) -> V for truncation bootstraps; None: the phase learns from no returns
    value = None

    def finish(self, carry: Any, agent: AgentState, position: RunPosition, phase: Phase):
        return self.write(carry, agent), position, None
