"""The compress step, the EWC switch, and the Progress & Compress schedule."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapd_jax.config import Config
from tapd_jax.envs import ATARI_SPEC
from tapd_jax.methods import Phase, schedule
from tapd_jax.phases import ewc_active
from tapd_jax.state import networks, new_agent
from tapd_jax.steps import make_distill_step


@pytest.fixture(scope="module")
def setup():
    cfg = Config()
    column, _ = networks(cfg, ATARI_SPEC)
    agent = new_agent(cfg, ATARI_SPEC)
    # a teacher far from the KB: a peaked policy (the init's actor gain 0.01 gives near-uniform ones)
    params = jax.tree_util.tree_map_with_path(lambda path, x: x * 300 if "actor" in str(path) else x, agent.active.params)
    agent = agent.replace(active=agent.active.replace(params=params))
    obs = np.random.default_rng(0).integers(0, 256, (16, 4, 84, 84), dtype=np.uint8)
    return cfg, column, make_distill_step(column, cfg), agent, obs


def test_distill_step_leaves_the_active_column_bit_identical_and_lowers_the_kl(setup):
    cfg, column, distill, agent, obs = setup
    active_before = jax.tree.map(np.array, agent.active.params)
    kb = agent.kb
    kls = []
    for _ in range(30):
        kb, m = distill(kb, agent.active.params, agent.lateral_kb, obs, agent.fisher, agent.anchor, jnp.float32(0.0), laterals=True)
        kls.append(float(m["kl"]))
    jax.tree.map(np.testing.assert_array_equal, active_before, jax.tree.map(np.array, agent.active.params))
    assert kls[-1] < 0.5 * kls[0], kls
    assert float(m["ewc"]) == 0.0
    assert distill._cache_size() == 1


def test_ewc_term_in_the_step_pulls_towards_the_anchor(setup):
    cfg, column, distill, agent, obs = setup
    fisher = jax.tree.map(lambda p: jnp.full_like(p, 10.0), agent.kb.params)
    anchor = jax.tree.map(lambda p: p + 0.01, agent.kb.params)  # theta - theta* = -0.01 everywhere
    n = sum(p.size for p in jax.tree.leaves(anchor))
    _, m = distill(agent.kb, agent.active.params, agent.lateral_kb, obs, fisher, anchor, jnp.float32(2.0), laterals=False)
    np.testing.assert_allclose(m["ewc"], 0.5 * 2.0 * 10.0 * 1e-4 * n, rtol=1e-3)
    assert distill._cache_size() == 2  # one per laterals setting; lambda is traced


def test_ewc_switch():
    cfg = Config(ewc_start=150_000)
    assert not ewc_active(cfg, fishers_done=0, phase_steps_done=10**7)  # never in the first compress
    assert not ewc_active(cfg, fishers_done=1, phase_steps_done=149_800)
    assert ewc_active(cfg, fishers_done=1, phase_steps_done=150_000)
    assert ewc_active(cfg, fishers_done=4, phase_steps_done=200_000)


def test_progress_compress_schedule_is_exact():
    cfg = Config(tasks=("Pong", "BeamRider"), num_visits=2, num_env_steps_progress=100, num_env_steps_compress=30,
                 num_steps_fisher=5, batch_size_fisher=4, eval_steps=7)
    expected = []
    for visit in (0, 1):
        for task in ("Pong", "BeamRider"):
            expected += [("progress", task, visit, 100), ("compress", task, visit, 30), ("fisher", task, visit, 20),
                         ("evaluate", task, visit, 7)]
    assert [(p.kind, p.task, p.visit, p.steps) for p in schedule(cfg)] == expected
    paper = schedule(Config())
    assert len(paper) == 5 * 3 * 4 and paper[0] == Phase("progress", "Pong", 0, 2_500_000)
    assert paper[2] == Phase("fisher", "Pong", 0, 3200) and paper[-1] == Phase("evaluate", "AirRaid", 2, 100_000)


def test_a2c_schedule_is_progress_only():
    cfg = Config(method="a2c", tasks=("Pong", "BeamRider"), num_visits=2, num_env_steps_progress=9)
    assert [(p.kind, p.task, p.visit, p.steps) for p in schedule(cfg)] == [
        ("progress", "Pong", 0, 9), ("progress", "BeamRider", 0, 9), ("progress", "Pong", 1, 9), ("progress", "BeamRider", 1, 9)
    ]
