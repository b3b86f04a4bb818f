"""The evaluate kind: the phase's networks as acting functions, one per task."""

from __future__ import annotations

from tapd_jax.core.state import AgentState, RunPosition
from tapd_jax.experiment.methods import Phase
from tapd_jax.training.evaluation import Policy, make_act
from tapd_jax.training.learners.base import RunSteps


class Evaluator:
    """evaluate: no learning; the phase's networks (active with its laterals, kb, or each task's
    own Progressive column) on every task of the run, as acting functions (`evaluation.Policy`:
    a pure policy and its params, so a device evaluation reuses its compiled program) for
    `evaluation.evaluate`."""

    parts = ()

    def __init__(self, steps: RunSteps):
        self.steps, self.cfg = steps, steps.cfg

    def act(
        self, agent: AgentState, laterals: bool, task: str, network: str, *, greedy: bool = True
    ) -> Policy | None:
        """The acting function of `network` on `task`: the one selector of the evaluate phases and
        bin/evaluate. active (reading the KB where `laterals`), kb, column (the task's own
        Progressive column: ValueError where it does not exist yet), or random (None)."""
        index = None
        if network == "column":
            index = self.cfg.tasks.index(task) if task in self.cfg.tasks else len(agent.columns)
        return make_act(
            self.steps.a2c,
            agent,
            network,
            laterals=laterals,
            greedy=greedy,
            progressive=self.steps.progressive,
            task_index=index,
        )

    def acts(
        self, agent: AgentState, position: RunPosition, phase: Phase
    ) -> list[tuple[str, str, Policy]]:
        """(task, network, act) in order; a Progressive column exists once its task was visited."""
        return [
            (task, network, self.act(agent, position.laterals, task, network))
            for j, task in enumerate(self.cfg.tasks)
            for network in phase.networks.split("+")
            if not (network == "column" and j >= len(agent.columns))
        ]
