"""The phase kinds: each kind of phase a schedule names (experiment.methods) and the learner that
runs it.

A new kind of phase is a learner in training/learners/ and one row here.
"""

from __future__ import annotations

from tapd_jax.core.spec import EnvSpec
from tapd_jax.core.state import AgentState, AgentStateV5, new_agent
from tapd_jax.experiment.config import Config
from tapd_jax.experiment.methods import schedule
from tapd_jax.training import checkpoint as ckpt
from tapd_jax.training.learners import (
    ColumnLearner,
    CompressLearner,
    Evaluator,
    ExploreLearner,
    FisherLearner,
    Learner,
    OnlineEWCLearner,
    ProgressLearner,
    RunSteps,
)
from tapd_jax.training.learners.l2_init import L2InitLearner
from tapd_jax.training.settings import hyperparams

PHASE_KINDS: dict[str, type[Learner] | type[Evaluator]] = {
    "progress": ProgressLearner,  # A2C of a fresh active column reading the KB
    "progress_ewc": OnlineEWCLearner,  # A2C of Online EWC's one network under its penalty
    "progress_column": ColumnLearner,  # A2C of the task's Progressive column
    "progress_l2": L2InitLearner,  # A2C of L2-init's one network, pulled toward its start
    "explore": ExploreLearner,  # A2C on the intrinsic reward (task-agnostic phase)
    "compress": CompressLearner,  # distillation of the active column into the KB under online EWC
    "fisher": FisherLearner,  # the KB's per-sample Fisher, online update, anchor
    "evaluate": Evaluator,  # scores of the phase's networks on every task
}


def build_learners(cfg: Config, spec: EnvSpec, kinds: set[str]) -> dict[str, Learner | Evaluator]:
    """One learner for each kind a schedule uses, sharing one set of jitted steps."""
    unknown = sorted(kinds - set(PHASE_KINDS))
    if unknown:
        raise ValueError(f"unknown phase kinds {unknown} (known: {', '.join(PHASE_KINDS)})")
    steps = RunSteps.build(cfg, spec)
    return {kind: PHASE_KINDS[kind](steps) for kind in sorted(kinds)}


def agent_parts(kinds: set[str]) -> frozenset[str]:
    """The AgentState parts a schedule of these phase kinds has: those its learners use."""
    return frozenset(p for kind in kinds for p in PHASE_KINDS[kind].parts)


def fresh_agent(
    cfg: Config, spec: EnvSpec, progressive_columns: int = 0, kinds: set[str] = frozenset()
) -> AgentState:
    """The run's agent before any update, from its seed, with the parts its method's phases use
    and those of `kinds` (the phases of a schedule other than the method's, as bin/bench runs:
    `core.state.new_agent`)."""
    parts = agent_parts({p.kind for p in schedule(cfg)} | set(kinds))
    return new_agent(
        hyperparams(cfg), spec, cfg.seed, cfg.num_processes, parts, progressive_columns
    )


def restore_agent(
    path, cfg: Config, spec: EnvSpec, meta: dict, kinds: set[str] = frozenset()
) -> AgentState:
    """The agent of the checkpoint at `path` (its meta `meta`), a run of `cfg` (and of `kinds`, as
    `fresh_agent`): formats up to 5 through the full target those formats held
    (`checkpoint.restore`)."""
    columns = meta.get("progressive_columns", 0)
    return ckpt.restore(
        path,
        fresh_agent(cfg, spec, columns, kinds),
        legacy=lambda: AgentStateV5.full(
            hyperparams(cfg), spec, cfg.seed, cfg.num_processes, columns
        ),
    )
