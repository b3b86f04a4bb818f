"""The device evaluation (training/evaluation.py): on a JAX-native game with `minatar_source: auto`
and an agent-step budget, one jitted `lax.scan` gives what a Python loop over the same env gives,
its program compiles once for every evaluation of the same policy kind and shapes, and every other
evaluation stays on the host envs."""

import dataclasses
import math
from pathlib import Path
from types import SimpleNamespace

import jax
import jax.monitoring
import numpy as np
import pytest

from tapd_jax.core.state import networks, new_column_state
from tapd_jax.core.steps import make_a2c_steps
from tapd_jax.envs.games import derive_seed, run_spec
from tapd_jax.envs.gymnax import JaxMinAtar
from tapd_jax.experiment import config as config_lib
from tapd_jax.training import evaluation
from tapd_jax.training.settings import hyperparams

TINY = Path(__file__).resolve().parent / "minatar_tiny.yaml"
GAME = "MinAtar/Breakout"
ENVS, AGENT_STEPS, SEED = 3, 3 * 120, 5


@pytest.fixture(scope="module")
def setup():
    """The tiny config on the device, its A2C steps, and two agents: active columns of the real
    shapes with random weights. Only what make_act reads of an AgentState, built without
    compiling an init (the networks' inits would be most of this file's time)."""
    cfg = config_lib.load(TINY, {"minatar_source": "auto"})
    spec = run_spec(tuple(cfg.tasks))
    a2c = make_a2c_steps(networks(hyperparams(cfg).network, spec)[0], hyperparams(cfg))
    shapes = jax.eval_shape(
        lambda k: new_column_state(hyperparams(cfg), spec, k).params, jax.random.key(0)
    )
    agents = [
        SimpleNamespace(active=SimpleNamespace(params=_random_params(shapes, s)), lateral_kb=None)
        for s in (0, 1)
    ]
    return cfg, a2c, agents


def _random_params(shapes, seed: int):
    rng = np.random.default_rng(seed)
    return jax.tree.map(
        lambda x: (rng.normal(size=x.shape) / math.sqrt(math.prod(x.shape[:-1]))).astype(x.dtype),
        shapes,
    )


def _env(cfg) -> JaxMinAtar:
    return JaxMinAtar(GAME, ENVS, cfg.sticky_action_prob, cfg.max_episode_frames)


def _python_loop(env: JaxMinAtar, act, num_steps: int, seed: int):
    """The same evaluation stepped from Python: (scores env by env, ended [T, N], score [T, N])."""
    state, obs = jax.jit(env.reset)(derive_seed(seed, 0xE7A1))
    key = jax.random.PRNGKey(derive_seed(seed, 0xAC7))
    step = jax.jit(env.step)
    scores = [[] for _ in range(env.num_envs)]
    ended, score = [], []
    for _ in range(num_steps):
        actions, key = act(obs, key)
        state, out = step(state, actions)
        ended.append(np.asarray(out.ended))
        score.append(np.asarray(out.score))
        for i in np.flatnonzero(ended[-1]):
            scores[i].append(float(score[-1][i]))
        obs = out.obs
    return [s for env_scores in scores for s in env_scores], np.stack(ended), np.stack(score)


def test_device_evaluation_equals_a_python_loop(setup):
    cfg, a2c, agents = setup
    act = evaluation.make_act(a2c, agents[0], "active", laterals=False, greedy=False)
    num_steps = math.ceil(AGENT_STEPS / ENVS)
    want, ended, score = _python_loop(_env(cfg), act, num_steps, SEED)
    assert len(want) >= ENVS  # the comparison covers episodes that ended, and resets

    got = evaluation.evaluate(cfg, act, GAME, agent_steps=AGENT_STEPS, num_envs=ENVS, seed=SEED)
    assert got.scores == want
    assert got.agent_steps == num_steps * ENVS
    # step by step, every env: the program's own outputs are the loop's
    program = evaluation.evaluation_program(_env(cfg), num_steps, act.fn)
    key = jax.random.PRNGKey(derive_seed(SEED, 0xAC7))
    dev_ended, dev_score = program(act.params, derive_seed(SEED, 0xE7A1), key)
    np.testing.assert_array_equal(np.asarray(dev_ended), ended)
    np.testing.assert_array_equal(np.asarray(dev_score)[ended], score[ended])


def test_device_evaluation_compiles_once_for_new_params(setup):
    cfg, a2c, agents = setup
    first, second = (
        evaluation.make_act(a2c, agent, "active", laterals=False, greedy=False) for agent in agents
    )

    def run(act):
        return evaluation.evaluate(
            cfg, act, GAME, agent_steps=AGENT_STEPS, num_envs=ENVS, seed=SEED
        ).scores

    a = run(first)  # compiles (or reuses the program of the test above)
    events = []

    def listen(event, duration, **kw):
        if event.startswith("/jax/core/compile/"):  # a trace, a lowering or a compilation
            events.append(event)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        b = run(second)
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert events == []  # the other agent's params ran the compiled program as it was
    assert a != b  # and the program acted with them, not with the first params
    program = evaluation.evaluation_program(_env(cfg), math.ceil(AGENT_STEPS / ENVS), second.fn)
    assert program._cache_size() == 1


def test_host_path_for_host_games_and_episode_budgets(setup, monkeypatch):
    cfg, a2c, agents = setup
    act = evaluation.make_act(a2c, agents[0], "active", laterals=False, greedy=False)
    calls = []
    real = evaluation.evaluate_on_device
    monkeypatch.setattr(
        evaluation, "evaluate_on_device", lambda *a: calls.append(a[0].task) or real(*a)
    )
    host = dataclasses.replace(cfg, minatar_source="host")
    for c, game, budget in (
        (cfg, "MinAtar/Asterix", {"agent_steps": 60}),  # no JAX-native source
        (cfg, GAME, {"episodes": ENVS}),  # bin/evaluate --episodes
        (host, GAME, {"agent_steps": 60}),
    ):
        result = evaluation.evaluate(c, act, game, **budget, num_envs=ENVS, seed=SEED)
        assert result.agent_steps > 0
    evaluation.evaluate(cfg, None, GAME, agent_steps=60, num_envs=ENVS)  # random: the host's
    evaluation.evaluate(cfg, act, GAME, agent_steps=AGENT_STEPS, num_envs=ENVS)
    assert calls == [GAME]  # only the last: a Policy, Breakout, auto, an agent-step budget
