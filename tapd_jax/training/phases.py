"""The phase kinds: each kind of phase a schedule names (experiment.methods) and the learner that
runs it.

A new kind of phase is a learner in training/learners/ and one row here.
"""

from __future__ import annotations

from tapd_jax.core.spec import EnvSpec
from tapd_jax.experiment.config import Config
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
