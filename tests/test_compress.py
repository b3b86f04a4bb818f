"""The compress step, the EWC switch, and the Progress & Compress schedule."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapd_jax.core.state import networks
from tapd_jax.core.steps import make_distill_step
from tapd_jax.envs.games import ATARI_SPEC
from tapd_jax.experiment.config import Config
from tapd_jax.experiment.methods import Phase, schedule
from tapd_jax.training.learners.base import ewc_switch
from tapd_jax.training.phases import fresh_agent
from tapd_jax.training.settings import hyperparams

VALUE_COEF = jnp.float32(Config().distill_value_coef)


@pytest.fixture(scope="module")
def setup():
    cfg = Config()
    column, _ = networks(hyperparams(cfg).network, ATARI_SPEC)
    agent = fresh_agent(cfg, ATARI_SPEC)
    # a teacher far from the KB: a peaked policy (the init's actor gain 0.01 gives near-uniform
    # ones)
    params = jax.tree_util.tree_map_with_path(
        lambda path, x: x * 300 if "actor" in str(path) else x, agent.active.params
    )
    agent = agent.replace(active=agent.active.replace(params=params))
    obs = np.random.default_rng(0).integers(0, 256, (16, 4, 84, 84), dtype=np.uint8)
    return cfg, column, make_distill_step(column, hyperparams(cfg)), agent, obs


def test_distill_step_lowers_the_kl_to_the_teacher_reading_its_kb(setup):
    cfg, column, distill, agent, obs = setup
    kb = agent.kb
    kls = []
    for _ in range(30):
        kb, m = distill(
            kb,
            agent.active.params,
            agent.lateral_kb,
            obs,
            agent.fisher,
            agent.anchor,
            jnp.float32(0.0),
            VALUE_COEF,
            laterals=True,
        )
        kls.append(float(m["kl"]))
    assert kls[-1] < 0.5 * kls[0], kls
    # the teacher is the active column reading teacher_kb_params: another KB there is another
    # teacher
    other_kb = jax.tree.map(lambda p: p * 3.0, agent.lateral_kb)
    _, m_other = distill(
        kb,
        agent.active.params,
        other_kb,
        obs,
        agent.fisher,
        agent.anchor,
        jnp.float32(0.0),
        VALUE_COEF,
        laterals=True,
    )
    assert abs(float(m_other["kl"]) - kls[-1]) > 1e-3
    assert float(m["ewc"]) == 0.0
    assert distill._cache_size() == 1


def test_ewc_term_in_the_step_pulls_towards_the_anchor(setup):
    cfg, column, distill, agent, obs = setup
    fisher = jax.tree.map(lambda p: jnp.full_like(p, 10.0), agent.kb.params)
    anchor = jax.tree.map(lambda p: p + 0.01, agent.kb.params)  # theta - theta* = -0.01 everywhere
    n = sum(p.size for p in jax.tree.leaves(anchor))
    _, m = distill(
        agent.kb,
        agent.active.params,
        agent.lateral_kb,
        obs,
        fisher,
        anchor,
        jnp.float32(2.0),
        VALUE_COEF,
        laterals=False,
    )
    np.testing.assert_allclose(m["ewc"], 0.5 * 2.0 * 10.0 * 1e-4 * n, rtol=1e-3)
    # the terms' gradients apart: EWC's is lambda F (theta - theta*) = -0.2 in every parameter;
    # the distillation's is the step's gradient without the penalty
    np.testing.assert_allclose(m["grad_norm_ewc"], 0.2 * np.sqrt(n), rtol=1e-3)
    np.testing.assert_allclose(m["fisher_mean"], 10.0, rtol=1e-6)
    kb_norm = np.sqrt(sum(float(jnp.sum(p**2)) for p in jax.tree.leaves(agent.kb.params)))
    np.testing.assert_allclose(m["param_norm_before"], kb_norm, rtol=1e-5)
    args = (agent.active.params, agent.lateral_kb, obs, fisher, anchor)
    _, plain = distill(agent.kb, *args, jnp.float32(0.0), VALUE_COEF, laterals=False)
    np.testing.assert_allclose(m["grad_norm_distill"], plain["grad_norm"], rtol=1e-4)
    assert float(plain["grad_norm_ewc"]) == 0.0 and plain["grad_norm_distill"] == plain["grad_norm"]
    assert distill._cache_size() == 2  # one per laterals setting; lambda is traced


def test_ewc_switch():
    cfg = Config(ewc_start=150_000, ewc_lambda=2.0)

    def switch(possible, done):
        on, lam = ewc_switch(cfg, jnp.bool_(possible), jnp.int32(done))
        return bool(on), float(lam)

    assert switch(False, 10**7) == (False, 0.0)  # never before a Fisher exists (the first compress)
    assert switch(True, 149_800) == (False, 0.0)
    assert switch(True, 150_000) == (True, 2.0)
    assert switch(True, 200_000) == (True, 2.0)


def test_progress_compress_schedule_is_exact():
    cfg = Config(
        tasks=("Pong", "BeamRider"),
        num_visits=2,
        num_env_steps_progress=100,
        num_env_steps_compress=30,
        num_steps_fisher=5,
        batch_size_fisher=4,
        eval_steps=7,
    )
    expected = []
    for visit in (0, 1):
        for task in ("Pong", "BeamRider"):
            expected += [
                ("progress", task, visit, 100),
                ("compress", task, visit, 30),
                ("fisher", task, visit, 20),
                ("evaluate", task, visit, 7),
            ]
    assert [(p.kind, p.task, p.visit, p.steps) for p in schedule(cfg)] == expected
    paper = schedule(Config())
    assert len(paper) == 5 * 3 * 4 and paper[0] == Phase("progress", "Pong", 0, 2_500_000)
    assert paper[2] == Phase("fisher", "Pong", 0, 3200)
    assert paper[-1] == Phase("evaluate", "AirRaid", 2, 100_000, networks="active+kb")


def test_a2c_schedule_is_progress_and_its_evaluation_only():
    cfg = Config(method="a2c", tasks=("Pong", "BeamRider"), num_visits=2, num_env_steps_progress=9)
    e = cfg.eval_steps
    assert [(p.kind, p.task, p.visit, p.steps, p.networks) for p in schedule(cfg)] == [
        ("progress", "Pong", 0, 9, ""),
        ("evaluate", "Pong", 0, e, "active"),
        ("progress", "BeamRider", 0, 9, ""),
        ("evaluate", "BeamRider", 0, e, "active"),
        ("progress", "Pong", 1, 9, ""),
        ("evaluate", "Pong", 1, e, "active"),
        ("progress", "BeamRider", 1, 9, ""),
        ("evaluate", "BeamRider", 1, e, "active"),
    ]


def _budgets(cfg):
    return [(p.kind, p.task, p.steps) for p in schedule(cfg) if p.kind in ("progress", "compress")]


def test_compress_as_progress_gives_each_compress_its_tasks_progress_budget():
    cfg = Config(
        method="progress-compress",
        tasks=("Pong", "BeamRider"),
        num_visits=1,
        num_env_steps_progress=600,
        task_env_steps_progress=(("BeamRider", 1000),),
        num_env_steps_compress=200,
    )
    pong, beam = ("progress", "Pong", 600), ("progress", "BeamRider", 1000)
    assert _budgets(cfg) == [pong, ("compress", "Pong", 200), beam, ("compress", "BeamRider", 200)]
    long = dataclasses.replace(cfg, compress_as_progress=True)
    assert _budgets(long) == [
        pong,
        ("compress", "Pong", 600),
        beam,
        ("compress", "BeamRider", 1000),
    ]
