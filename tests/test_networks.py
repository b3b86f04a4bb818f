import chex
import jax
import jax.numpy as jnp
import numpy as np

from tapd_jax.core.networks import FEATURES, Column, ForwardModel, column_forward, init_column
from tapd_jax.core.state import new_column_state
from tapd_jax.envs.games import ATARI_SPEC, env_spec
from tapd_jax.experiment.config import Config
from tapd_jax.training.phases import fresh_agent
from tapd_jax.training.settings import hyperparams


def _obs(n=3, seed=0):
    return jnp.asarray(np.random.default_rng(seed).integers(0, 256, (n, 4, 84, 84), dtype=np.uint8))


def _plain_column(params, obs):
    """The Nature-CNN column written out without any adaptor, from the same parameters."""
    p = params["params"]
    x = jnp.transpose(obs, (0, 2, 3, 1)).astype(jnp.float32) / 255.0
    for name, stride in (("conv1", 4), ("conv2", 2), ("conv3", 1)):
        x = jax.lax.conv_general_dilated(
            x,
            p[name]["kernel"],
            (stride, stride),
            "VALID",
            dimension_numbers=("NHWC", "HWIO", "NHWC"),
        )
        x = jax.nn.relu(x + p[name]["bias"])
    x = jax.nn.relu(x.reshape(x.shape[0], -1) @ p["hidden"]["kernel"] + p["hidden"]["bias"])
    return x @ p["actor"]["kernel"] + p["actor"]["bias"], (
        x @ p["critic"]["kernel"] + p["critic"]["bias"]
    )[:, 0]


def test_column_shapes_and_init():
    column = Column(4)
    params = init_column(column, jax.random.PRNGKey(0), _obs(1))
    logits, value, acts = column.apply(params, _obs())
    chex.assert_shape([logits, value], [(3, 4), (3,)])
    assert {k: v.shape[1:] for k, v in acts.items()} == {
        "conv1": (20, 20, 32),
        "conv2": (9, 9, 64),
        "conv3": (7, 7, 32),
        "hidden": (512,),
        "value": (1,),
    }
    p = params["params"]
    assert set(p) >= {"lat0_conv1", "lat0_conv2", "lat0_conv3", "lat0_hidden", "lat0_value"}
    assert p["lat0_conv1"]["kernel"].shape == (1, 1, 32, 32)
    assert all(
        np.all(np.asarray(p[n]["bias"]) == 0) for n in ("conv1", "hidden", "actor", "critic")
    )
    assert np.abs(np.asarray(p["actor"]["kernel"])).max() < 0.05  # orthogonal, gain 0.01


def test_laterals_off_is_exactly_the_column_without_adaptors():
    column = Column(4)
    params = init_column(column, jax.random.PRNGKey(1), _obs(1))
    kb = init_column(column, jax.random.PRNGKey(2), _obs(1))
    logits, value, _ = column_forward(column, params, kb, _obs(), laterals=False)
    ref_logits, ref_value = _plain_column(params, _obs())
    np.testing.assert_allclose(logits, ref_logits, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(value, ref_value, rtol=1e-5, atol=1e-6)
    on_logits, on_value, _ = column_forward(column, params, kb, _obs(), laterals=True)
    assert not np.allclose(on_value, value)  # the adaptors do add something
    # and laterals off is bit-identical to the module called with no lateral input at all
    np.testing.assert_array_equal(logits, column.apply(params, _obs())[0])


def test_lateral_value_adaptor_is_a_scalar_linear_of_the_kb_value():
    column = Column(4)
    params = init_column(column, jax.random.PRNGKey(1), _obs(1))
    kb = init_column(column, jax.random.PRNGKey(2), _obs(1))
    _, v_off, _ = column_forward(column, params, kb, _obs(), laterals=True)
    kb_value = column.apply(kb, _obs())[1]
    lat = params["params"]["lat0_value"]
    # switching only the value adaptor's weight to zero removes exactly w * v_kb
    params0 = jax.tree_util.tree_map_with_path(
        lambda path, x: x * 0 if "lat0_value" in str(path) else x, params
    )
    _, v0, _ = column_forward(column, params0, kb, _obs(), laterals=True)
    np.testing.assert_allclose(
        v_off - v0, lat["kernel"][0, 0] * kb_value + lat["bias"][0], rtol=1e-4, atol=1e-5
    )


def test_mlp_column_for_vector_obs():
    spec = env_spec("CartPole-v1")
    state = new_column_state(hyperparams(Config()), spec, jax.random.PRNGKey(0))
    logits, value, acts = Column(2).apply(state.params, jnp.ones((5, 4)))
    chex.assert_shape([logits, value], [(5, 2), (5,)])
    assert set(acts) == {"h0", "hidden", "value"}


def test_forward_model_gives_288_features():
    model = ForwardModel(4)
    apply = jax.jit(model.apply)  # one program (op by op, the convolutions compile 3x slower)
    params = jax.jit(model.init)(jax.random.PRNGKey(0), _obs(1), jnp.zeros((1,), jnp.int32))
    phi, pred = apply(params, _obs(), jnp.array([0, 1, 3]))
    chex.assert_shape([phi, pred], [(3, FEATURES), (3, FEATURES)])
    assert FEATURES == 288
    # the prediction depends on the action
    _, pred2 = apply(params, _obs(), jnp.array([1, 1, 3]))
    assert not np.allclose(pred[0], pred2[0]) and np.allclose(pred[1:], pred2[1:])


def test_agent_networks_are_independent():
    agent = fresh_agent(Config(), ATARI_SPEC)
    a, k = (
        agent.active.params["params"]["conv1"]["kernel"],
        agent.kb.params["params"]["conv1"]["kernel"],
    )
    assert a.shape == k.shape and not np.allclose(a, k)
