"""The evaluate kind: the phase's networks as acting functions, one per task."""

from __future__ import annotations

from tapd_jax.core.state import (
    AgentState,
    RunPosition,
)
from tapd_jax.experiment.methods import Phase
from tapd_jax.training.evaluation import Policy, make_act
from tapd_jax.training.learners.base import (
    RunSteps,
)


class Evaluator:
    """evaluate: no learning; the phase's networks (active with its laterals, kb, or each task's
    own Progressive column) on every task of the run, as acting functions (`evaluation.Policy`:
    a pure policy and its params, so a device evaluation reuses its compiled program) for
    `evaluation.evaluate`."""

    def __init__(self, steps: RunSteps):
        self.steps, self.cfg = steps, steps.cfg

    def acts(
        self, agent: AgentState, position: RunPosition, phase: Phase
    ) -> list[tuple[str, str, Policy]]:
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
