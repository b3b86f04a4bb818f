"""The paper's baselines on the same code: Online EWC and Progressive Nets."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from tapd_jax.core.losses import ewc_penalty
from tapd_jax.core.networks import Column, progressive_forward
from tapd_jax.core.state import TrainState, new_progressive_column, param_count
from tapd_jax.core.steps import a2c_step, make_a2c_steps, make_progressive_steps
from tapd_jax.envs.games import ATARI_SPEC, env_spec
from tapd_jax.experiment.config import Config
from tapd_jax.experiment.methods import schedule
from tapd_jax.training.settings import hyperparams

CART = env_spec("CartPole-v1")


def _batch():
    from helpers import rollout

    return rollout(3, 2, (4,), num_actions=2, rewards=np.ones((3, 2)), terminals=np.zeros((3, 2)))


def test_online_ewc_penalty_and_gradient_hand_numbers():
    cfg = Config(tasks=("CartPole-v1",))
    column = Column(2, (64, 64))
    state = new_progressive_column(
        hyperparams(cfg), CART, 0, jax.random.PRNGKey(0)
    )  # a plain column
    state = TrainState.create(state.params, optax.sgd(1.0))
    fisher = jax.tree.map(lambda p: jnp.full_like(p, 3.0), state.params)
    anchor = jax.tree.map(lambda p: p - 0.1, state.params)  # theta - theta* = 0.1 everywhere
    n = param_count(state.params)
    forward = lambda p, o: column.apply(p, o)[:2]  # noqa: E731
    penalty = lambda p: ewc_penalty(p, anchor, fisher, ewc_lambda=2.0)  # noqa: E731
    with_pen, m = a2c_step(forward, state, _batch(), optax.sgd(1.0), hyperparams(cfg).a2c, penalty)
    without, m0 = a2c_step(forward, state, _batch(), optax.sgd(1.0), hyperparams(cfg).a2c)
    np.testing.assert_allclose(
        m["ewc"], 0.5 * 2.0 * 3.0 * 0.01 * n, rtol=1e-4
    )  # (lambda/2) sum F d^2
    np.testing.assert_allclose(m["loss"], m0["loss"] + m["ewc"], rtol=1e-5)
    # with SGD(1), the parameter difference is the penalty's gradient
    # lambda F (theta - theta*) = 0.6
    diff = jax.tree.map(lambda a, b: np.asarray(b - a), with_pen.params, without.params)
    for d in jax.tree.leaves(diff):
        np.testing.assert_allclose(d, 0.6, rtol=1e-3, atol=1e-5)


def test_online_ewc_update_is_the_plain_update_when_lambda_is_zero():
    cfg = Config(tasks=("CartPole-v1",))
    steps = make_a2c_steps(Column(2, (64, 64)), hyperparams(cfg))
    state = new_progressive_column(hyperparams(cfg), CART, 0, jax.random.PRNGKey(1))
    zeros = jax.tree.map(jnp.zeros_like, state.params)
    a, ma = steps.update_ewc(state, _batch(), zeros, zeros, jnp.float32(0.0))
    b, mb = steps.update(state, None, _batch(), laterals=False)
    jax.tree.map(np.testing.assert_array_equal, a.params, b.params)
    assert float(ma["ewc"]) == 0.0


@pytest.fixture(scope="module")
def three_columns():
    cfg = Config()
    cols = [
        new_progressive_column(hyperparams(cfg), ATARI_SPEC, k, jax.random.PRNGKey(k))
        for k in range(3)
    ]
    obs = np.random.default_rng(0).integers(0, 256, (4, 4, 84, 84), dtype=np.uint8)
    return cfg, cols, obs


def test_adding_a_column_leaves_earlier_outputs_bit_identical(three_columns):
    cfg, cols, obs = three_columns
    modules = [Column(4, lateral_columns=k) for k in range(3)]
    two = progressive_forward(modules[:2], [c.params for c in cols[:2]], obs)
    three = progressive_forward(modules, [c.params for c in cols], obs)
    for name in two[2][0]:
        np.testing.assert_array_equal(two[2][0][name], three[2][0][name])
        np.testing.assert_array_equal(two[2][1][name], three[2][1][name])


def test_gradients_reach_only_the_current_column(three_columns):
    cfg, cols, obs = three_columns
    modules = [Column(4, lateral_columns=k) for k in range(3)]

    def out(all_params):
        logits, value, _ = progressive_forward(modules, all_params, obs)
        return jnp.sum(logits) + jnp.sum(value)

    grads = jax.jit(jax.grad(out))([c.params for c in cols])  # one program: op by op is slower
    for k in (0, 1):
        assert all(float(jnp.abs(g).max()) == 0.0 for g in jax.tree.leaves(grads[k]))
    adaptor = grads[2]["params"]["lat0_value"]["kernel"]
    assert (
        float(jnp.abs(adaptor).max()) > 0
        and float(jnp.abs(grads[2]["params"]["conv1"]["kernel"]).max()) > 0
    )
    # and the update step moves column 3 only
    steps = make_progressive_steps(4, hyperparams(cfg))
    from helpers import rollout

    batch = rollout(2, 2).replace(obs=np.stack([obs[:2]] * 3))
    new, _ = steps.update(cols[2], (cols[0].params, cols[1].params), batch)
    assert not np.array_equal(
        new.params["params"]["conv1"]["kernel"], cols[2].params["params"]["conv1"]["kernel"]
    )


def test_column_k_reads_exactly_its_predecessors_and_param_counts(three_columns):
    cfg, cols, obs = three_columns
    for k, c in enumerate(cols):
        adaptor_sets = {name.split("_")[0] for name in c.params["params"] if name.startswith("lat")}
        assert adaptor_sets == {f"lat{j}" for j in range(k)}
    with pytest.raises(ValueError, match="reads 2 lateral columns, got 1"):
        Column(4, lateral_columns=2).apply(
            cols[2].params,
            obs,
            [progressive_forward([Column(4, lateral_columns=0)], [cols[0].params], obs)[2][0]],
        )
    base, second = param_count(cols[0].params), param_count(cols[1].params)
    per_adaptor_set = second - base
    # 1x1 convs 32/64/32 channels, a 512-512-512 MLP, a scalar linear (weights + biases)
    assert (
        per_adaptor_set
        == (32 * 32 + 32) + (64 * 64 + 64) + (32 * 32 + 32) + 2 * (512 * 512 + 512) + 2
    )
    assert param_count(cols[2].params) == base + 2 * per_adaptor_set
    total = [sum(param_count(c.params) for c in cols[: k + 1]) for k in range(3)]
    assert total == [
        base,
        2 * base + per_adaptor_set,
        3 * base + 3 * per_adaptor_set,
    ]  # quadratic in adaptors


def test_baseline_schedules():
    cfg = Config(
        tasks=("Pong", "BeamRider"),
        num_visits=2,
        num_env_steps_progress=10,
        num_steps_fisher=1,
        batch_size_fisher=4,
        eval_steps=3,
    )
    ewc = [
        (p.kind, p.task, p.visit, p.steps)
        for p in schedule(
            Config(
                **{
                    **cfg.to_dict(),
                    "tasks": cfg.tasks,
                    "agnostic_tasks": cfg.agnostic_tasks,
                    "mlp_hidden": cfg.mlp_hidden,
                    "method": "online-ewc",
                }
            )
        )
    ]
    assert ewc == [
        (k, t, v, s)
        for v in (0, 1)
        for t in ("Pong", "BeamRider")
        for k, s in (("progress_ewc", 10), ("fisher", 4), ("evaluate", 3))
    ]
    prog = [
        (p.kind, p.task, p.visit, p.steps)
        for p in schedule(
            Config(
                tasks=cfg.tasks,
                num_visits=2,
                num_env_steps_progress=10,
                eval_steps=3,
                method="progressive-nets",
            )
        )
    ]
    assert prog == [
        (k, t, v, s)
        for v in (0, 1)
        for t in ("Pong", "BeamRider")
        for k, s in (("progress_column", 10), ("evaluate", 3))
    ]
    assert {
        p.networks
        for p in schedule(Config(tasks=cfg.tasks, method="online-ewc"))
        if p.kind == "evaluate"
    } == {"kb"}
    # finetune: Online EWC's one network with no Fisher phase, so its penalty never turns on
    fine = schedule(
        Config(
            tasks=cfg.tasks,
            num_visits=2,
            num_env_steps_progress=10,
            eval_steps=3,
            method="finetune",
        )
    )
    assert [(p.kind, p.task, p.visit, p.steps) for p in fine] == [
        (k, t, v, s)
        for v in (0, 1)
        for t in ("Pong", "BeamRider")
        for k, s in (("progress_ewc", 10), ("evaluate", 3))
    ]
    assert {p.networks for p in fine if p.kind == "evaluate"} == {"kb"}
