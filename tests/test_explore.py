"""The task-agnostic phase: forward model, intrinsic reward, the explore update, draws and
variations."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapd_jax.core.losses import intrinsic_reward
from tapd_jax.core.networks import ForwardModel
from tapd_jax.core.state import networks
from tapd_jax.core.steps import make_a2c_steps, make_explore_steps
from tapd_jax.envs.games import ATARI_SPEC
from tapd_jax.experiment.config import Config
from tapd_jax.experiment.methods import agnostic_draws, schedule
from tapd_jax.training.phases import fresh_agent
from tapd_jax.training.settings import hyperparams


def _batch(T=3, N=2, seed=0, rewards=None):
    """A rollout whose env 0 starts a new game after step 1 (a reset: left out of L_forward)."""
    from helpers import rollout

    resets = np.zeros((T, N), bool)
    resets[1, 0] = True
    return rollout(
        T,
        N,
        seed=seed,
        rewards=np.zeros((T, N)) if rewards is None else rewards,
        terminals=resets,
        resets=resets,
    )


def _steps(**overrides):
    # TAPD's agent (it has the forward model); the made-up rollouts' 2 envs (return_std keeps a
    # return per env)
    cfg = Config(**{"method": "tapd", "agnostic_phase": True, "num_processes": 2, **overrides})
    column, model = networks(hyperparams(cfg).network, ATARI_SPEC)
    a2c = make_a2c_steps(column, hyperparams(cfg))
    return (
        cfg,
        model,
        make_explore_steps(column, model, hyperparams(cfg), a2c),
        fresh_agent(cfg, ATARI_SPEC),
    )


def test_intrinsic_reward_hand_numbers():
    np.testing.assert_allclose(
        intrinsic_reward(jnp.array([3.0, 0.0, np.e - 1e-6, 0.01]), eps=1e-6),
        [np.log(3.0), np.log(1e-6), 1.0, np.log(0.010001)],
        rtol=1e-5,
        atol=1e-6,
    )
    # the reward is a constant for the policy: no gradient flows back into the forward loss
    assert (
        float(jax.grad(lambda x: intrinsic_reward(x, eps=1e-6).sum())(jnp.array([2.0]))[0]) == 0.0
    )


def test_rewards_are_log_of_per_sample_forward_loss():
    cfg, model, explore, agent = _steps()
    batch = _batch()
    r, m = explore.rewards(agent.forward.params, batch)
    phi = model.apply(
        agent.forward.params, batch.obs.reshape(-1, 4, 84, 84), method=ForwardModel.encode
    ).reshape(4, 2, -1)
    pred = model.apply(
        agent.forward.params,
        phi[:-1].reshape(6, -1),
        batch.actions.reshape(-1),
        method=ForwardModel.predict,
    )
    loss = np.sum((np.asarray(phi[1:]).reshape(6, -1) - np.asarray(pred)) ** 2, axis=-1).reshape(
        3, 2
    )
    expected = np.log(loss + cfg.intrinsic_eps)
    valid = ~batch.resets
    np.testing.assert_allclose(np.asarray(r)[valid], expected[valid], rtol=1e-4)
    np.testing.assert_allclose(
        np.asarray(r)[1, 0], expected[valid].mean(), rtol=1e-4
    )  # a reset gets the mean


def test_forward_step_lowers_the_forward_loss_on_a_fixed_batch():
    cfg, model, explore, agent = _steps()
    batch = _batch()
    active, forward = agent.active, agent.forward
    losses = []
    for _ in range(10):
        active, forward, _, m = explore.update(
            active, forward, agent.intrinsic, None, batch, laterals=False
        )
        losses.append(float(m["forward_loss"]))
    assert losses[-1] < 0.5 * losses[0], losses
    assert set(m) >= {"intrinsic_reward", "forward_loss", "feature_std", "entropy", "policy_loss"}


def _encoder_grads(target, through_target: bool):
    """The encoder's gradient of the production forward loss (forward_target=target), against the
    same loss written here with the target phi(s_{t+1}) fixed or trained through."""
    from tapd_jax.core.losses import forward_loss

    cfg, model, explore, agent = _steps(forward_target=target)
    batch = _batch()
    obs = jnp.asarray(batch.obs.reshape(-1, 4, 84, 84))
    valid = ~batch.resets.reshape(-1)

    def by_hand(params):
        phi = model.apply(params, obs, method=ForwardModel.encode).reshape(4, 2, -1)
        nxt = phi[1:] if through_target else jax.lax.stop_gradient(phi[1:])
        pred = model.apply(
            params, phi[:-1].reshape(6, -1), batch.actions.reshape(-1), method=ForwardModel.predict
        )
        return jnp.sum(jnp.where(valid, forward_loss(nxt.reshape(6, -1), pred), 0.0)) / jnp.sum(
            valid
        )

    production = jax.grad(lambda p: explore.forward_loss(p, batch)[0])(agent.forward.params)[
        "params"
    ]["encoder"]
    hand = jax.grad(by_hand)(agent.forward.params)["params"]["encoder"]
    return production, hand


@pytest.mark.parametrize("target, through", [("stop_gradient", False), ("gradient", True)])
def test_forward_loss_target_gradient_per_option(target, through):
    production, same = _encoder_grads(target, through)
    jax.tree.map(
        lambda a, b: np.testing.assert_allclose(a, b, rtol=2e-4, atol=1e-7), production, same
    )
    _, other = _encoder_grads(target, not through)  # the other option's gradient is not the same
    assert any(
        not np.allclose(a, b, rtol=1e-3, atol=1e-6)
        for a, b in zip(jax.tree.leaves(production), jax.tree.leaves(other), strict=True)
    )


@pytest.mark.parametrize(
    "target, encoder_moves", [("stop_gradient", True), ("gradient", True), ("frozen", False)]
)
def test_encoder_training_per_option(target, encoder_moves):
    cfg, model, explore, agent = _steps(forward_target=target)
    _, forward, _, _ = explore.update(
        agent.active, agent.forward, agent.intrinsic, None, _batch(), laterals=False
    )
    before, after = agent.forward.params["params"], forward.params["params"]
    moved = [
        not np.array_equal(a, b)
        for a, b in zip(
            jax.tree.leaves(before["encoder"]), jax.tree.leaves(after["encoder"]), strict=True
        )
    ]
    assert any(moved) == encoder_moves and all(moved) == encoder_moves
    assert not np.array_equal(before["pred_out"]["kernel"], after["pred_out"]["kernel"])


def test_extrinsic_reward_is_never_used():
    cfg, model, explore, agent = _steps()
    zero = _batch(rewards=np.zeros((3, 2), np.float32))
    rand = _batch(rewards=np.random.default_rng(5).normal(size=(3, 2)).astype(np.float32) * 100)
    out_a = explore.update(
        agent.active, agent.forward, agent.intrinsic, agent.kb.params, zero, laterals=True
    )
    out_b = explore.update(
        agent.active, agent.forward, agent.intrinsic, agent.kb.params, rand, laterals=True
    )
    jax.tree.map(np.testing.assert_array_equal, out_a, out_b)


def test_draws_reproducible_and_cover_both_games():
    cfg = Config(num_samples_drawn=25)
    a, b = agnostic_draws(cfg), agnostic_draws(dataclasses.replace(cfg))
    assert a == b and len(a) == 25 and set(a) == {"SpaceInvaders", "BeamRider"}
    assert agnostic_draws(dataclasses.replace(cfg, seed=1)) != a


def _agnostic_part(cfg):
    return [(p.kind, p.task, p.visit, p.steps) for p in schedule(cfg) if p.agnostic]


def test_variation_schedules():
    base = dict(
        method="tapd",
        num_samples_drawn=3,
        num_env_steps_agnostic=30,
        num_env_steps_agnostic_compress=20,
        num_steps_fisher=2,
        batch_size_fisher=5,
    )
    v1 = Config(**base, variation=1)
    games = agnostic_draws(v1)
    assert _agnostic_part(v1) == [
        x
        for d, g in enumerate(games)
        for x in (("explore", g, d, 30), ("compress", g, d, 20), ("fisher", g, d, 10))
    ]
    v2 = Config(**base, variation=2)
    assert _agnostic_part(v2) == [
        x
        for d in range(3)
        for x in (
            ("explore", "SpaceInvaders", d, 30),
            ("compress", "SpaceInvaders", d, 20),
            ("fisher", "SpaceInvaders", d, 10),
        )
    ]
    v3 = Config(**base, variation=3)
    assert _agnostic_part(v3) == [
        ("explore", "SpaceInvaders", 0, 30),
        ("compress", "SpaceInvaders", 0, 20),
        ("fisher", "SpaceInvaders", 0, 10),
    ]
    for cfg in (v1, v2, v3):  # then Progress & Compress over the five tasks, three visits
        rest = [p for p in schedule(cfg) if not p.agnostic]
        assert [(p.kind, p.task, p.visit) for p in rest[:4]] == [
            ("progress", "Pong", 0),
            ("compress", "Pong", 0),
            ("fisher", "Pong", 0),
            ("evaluate", "Pong", 0),
        ]
        assert len(rest) == 5 * 3 * 4


def test_method_tapd_and_agnostic_phase_agree():
    from tapd_jax.experiment.config import ConfigError, from_dict

    assert from_dict({"method": "tapd"}).agnostic_phase is True
    assert from_dict({"agnostic_phase": True}).method == "tapd"
    with pytest.raises(ConfigError, match="agnostic_phase"):
        from_dict({"agnostic_phase": True, "method": "a2c"})
