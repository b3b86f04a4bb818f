import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapd_jax.core.state import networks
from tapd_jax.core.steps import make_a2c_steps
from tapd_jax.envs.games import ATARI_SPEC
from tapd_jax.experiment.config import Config
from tapd_jax.training.phases import fresh_agent
from tapd_jax.training.settings import hyperparams


@pytest.fixture(scope="module")
def setup():
    cfg = Config(num_processes=3, num_steps=4)
    column, _ = networks(hyperparams(cfg).network, ATARI_SPEC)
    return cfg, column, make_a2c_steps(column, hyperparams(cfg)), fresh_agent(cfg, ATARI_SPEC)


def test_progress_update_moves_every_active_parameter_with_laterals(setup, make_rollout):
    cfg, column, steps, agent = setup
    new_active, metrics = steps.update(agent.active, agent.kb.params, make_rollout(), laterals=True)
    assert set(metrics) >= {"loss", "policy_loss", "value_loss", "entropy", "grad_norm"}
    assert int(new_active.step) == 1
    moved = jax.tree.leaves(
        jax.tree.map(lambda a, b: not np.array_equal(a, b), agent.active.params, new_active.params)
    )
    assert all(moved)  # with laterals on, every parameter (adaptors included) gets a gradient


def test_no_gradient_reaches_the_kb_through_laterals(setup, make_rollout):
    cfg, column, steps, agent = setup
    from tapd_jax.core.networks import column_forward

    obs = jnp.asarray(make_rollout().obs[0])

    def out(kb_params):
        logits, value, _ = column_forward(
            column, agent.active.params, kb_params, obs, laterals=True
        )
        return jnp.sum(logits) + jnp.sum(value)

    grads = jax.grad(out)(agent.kb.params)
    assert all(float(jnp.abs(g).max()) == 0.0 for g in jax.tree.leaves(grads))


def test_adaptors_get_no_update_with_laterals_off(setup, make_rollout):
    cfg, column, steps, agent = setup
    new_active, _ = steps.update(agent.active, agent.kb.params, make_rollout(), laterals=False)
    p0, p1 = agent.active.params["params"], new_active.params["params"]
    for name in ("lat0_conv1", "lat0_hidden", "lat0_value"):
        jax.tree.map(np.testing.assert_array_equal, p0[name], p1[name])
    assert not np.array_equal(p0["conv1"]["kernel"], p1["conv1"]["kernel"])


def test_switching_laterals_compiles_once_per_setting():
    cfg = Config(num_processes=2)
    column, _ = networks(hyperparams(cfg).network, ATARI_SPEC)
    steps = make_a2c_steps(column, hyperparams(cfg))
    agent = fresh_agent(cfg, ATARI_SPEC)
    obs = np.zeros((2, 4, 84, 84), np.uint8)
    key = agent.key
    for i in range(6):
        _, _, key = steps.act(agent.active.params, agent.kb.params, obs, key, laterals=bool(i % 2))
    assert steps.act._cache_size() == 2
    # a fresh agent (a new visit) has the same tree structure: no new trace
    other = fresh_agent(Config(num_processes=2, seed=5), ATARI_SPEC)
    steps.act(other.active.params, other.kb.params, obs, key, laterals=True)
    assert steps.act._cache_size() == 2


def test_greedy_act_is_the_argmax(setup, make_rollout):
    cfg, column, steps, agent = setup
    obs = make_rollout().obs[0]
    actions, values, _ = steps.act(
        agent.active.params, agent.kb.params, obs, agent.key, laterals=False, greedy=True
    )
    logits, v, _ = column.apply(agent.active.params, obs)
    np.testing.assert_array_equal(actions, np.argmax(logits, -1))
    np.testing.assert_allclose(values, v, rtol=1e-6)


def test_kb_activations_kept_while_acting_give_the_same_update(setup, make_rollout):
    """Rollout.kb_activations (from act_keeping_kb, step by step) stand in for the KB forward of
    the update."""
    cfg, column, steps, agent = setup
    batch = make_rollout(seed=3)
    # a KB that differs from the active column's init, so swapped or misplaced activations show
    kb = jax.tree.map(lambda p: p * 1.5 + 0.01, agent.kb.params)
    key, kept = jax.random.PRNGKey(0), []
    for t in range(batch.actions.shape[0]):
        ref_actions, ref_values, _ = steps.act(
            agent.active.params, kb, batch.obs[t], key, laterals=True
        )
        actions, values, key, kb_acts = steps.act_keeping_kb(
            agent.active.params, kb, batch.obs[t], key
        )
        np.testing.assert_array_equal(actions, ref_actions)  # the same policy, the same key
        np.testing.assert_allclose(values, ref_values, rtol=1e-5, atol=1e-6)
        kept.append(kb_acts)
    stacked = jax.tree.map(lambda *a: jnp.stack(a), *kept)
    with_kept, m_kept = steps.update(
        agent.active, kb, batch.replace(kb_activations=stacked), laterals=True
    )
    recomputed, m = steps.update(agent.active, kb, batch, laterals=True)
    np.testing.assert_allclose(m_kept["loss"], m["loss"], rtol=1e-5)
    jax.tree.map(
        lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6),
        with_kept.params,
        recomputed.params,
    )
    # and they are really used: wrong activations give a different update
    wrong = jax.tree.map(lambda a: a[::-1], stacked)  # time reversed
    _, m_wrong = steps.update(agent.active, kb, batch.replace(kb_activations=wrong), laterals=True)
    assert abs(float(m_wrong["loss"]) - float(m["loss"])) > 1e-6
