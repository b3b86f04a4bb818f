"""L2-init's penalty by hand, and its pull in one update against finetune's."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapd_jax.core.state import RunPosition
from tapd_jax.envs.games import run_spec
from tapd_jax.experiment.config import load
from tapd_jax.experiment.methods import run_tasks, schedule
from tapd_jax.training.learners import RunSteps
from tapd_jax.training.learners.l2_init import L2InitLearner, l2_init_penalty
from tapd_jax.training.phases import fresh_agent

TINY = Path(__file__).resolve().parent / "minatar_tiny.yaml"


def test_the_penalty_and_its_gradient_by_hand():
    """(c/2) sum (theta - theta_0)^2 with c = 0.5: theta - theta_0 = (1, 2, 2) -> 0.25 * 9 = 2.25;
    its gradient c (theta - theta_0) = (0.5, 1, 1); theta_0 gets none."""
    params = {"a": jnp.array([1.0, 2.0]), "b": jnp.array([[3.0]])}
    initial = {"a": jnp.array([0.0, 0.0]), "b": jnp.array([[1.0]])}
    assert float(l2_init_penalty(params, initial, 0.5)) == pytest.approx(2.25)
    grad_params, grad_initial = jax.grad(lambda p, p0: l2_init_penalty(p, p0, 0.5), (0, 1))(
        params, initial
    )
    np.testing.assert_allclose(grad_params["a"], [0.5, 1.0])
    np.testing.assert_allclose(grad_params["b"], [[1.0]])
    assert all(float(jnp.abs(g).sum()) == 0.0 for g in jax.tree.leaves(grad_initial))
    assert float(l2_init_penalty(params, params, 0.5)) == 0.0


def test_theta_0_is_what_the_first_phase_began_with_in_every_phase():
    """theta_0 is drawn again in each phase (no state holds it): in every progress_l2 phase of the
    schedule, every task and visit, it is bit for bit the network the first phase's begin built."""
    cfg = load(TINY, {"method": "l2-init", "num_visits": 2})
    spec = run_spec(run_tasks(cfg))
    learner = L2InitLearner(RunSteps.build(cfg, spec))
    phases = [p for p in schedule(cfg) if p.kind == "progress_l2"]
    assert len({(p.task, p.visit) for p in phases}) == 4
    agent, _ = learner.begin(fresh_agent(cfg, spec), RunPosition(), phases[0])
    for phase in phases:
        initial = learner.initial_params(phase)
        assert all(
            np.array_equal(a, b)
            for a, b in zip(
                jax.tree.leaves(initial), jax.tree.leaves(agent.network.params), strict=True
            )
        ), phase
