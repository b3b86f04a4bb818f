"""What keeps the intrinsic reward's scale out of the task-agnostic phase's products.

The normalisations against hand-computed numbers, their statistics through a checkpoint, the
Fisher's advantage normalisation against a plain loop, the KB value options, eq. 10's gamma. (The
two scale experiments, run under the defaults and the paper-literal settings, are the study
studies/scale_leak/, with its tests.)
"""

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapd_jax.core import reward_norm
from tapd_jax.core.fisher import sample_objective
from tapd_jax.core.spec import EnvSpec
from tapd_jax.core.state import RunPosition, make_column
from tapd_jax.experiment import methods
from tapd_jax.experiment.config import PAPER_LITERAL, Config
from tapd_jax.experiment.methods import Phase
from tapd_jax.training import checkpoint as ckpt
from tapd_jax.training.learners import (
    CompressLearner,
    FisherLearner,
    ProgressLearner,
    RunSteps,
)
from tapd_jax.training.learners.base import ewc_switch
from tapd_jax.training.phases import fresh_agent, restore_agent
from tapd_jax.training.settings import hyperparams

REWARDS = np.array([[-4.0, -6.0], [-5.0, -3.0], [-2.0, -8.0]], np.float32)  # [T=3, N=2]
MORE = np.array([[-1.0, -9.0]], np.float32)
NO_CUTS = np.zeros((3, 2), bool)


def test_standardise_hand_numbers():
    """Mean and population variance of every reward seen, the rewards standardised with them."""
    stats = reward_norm.update(
        reward_norm.init_stats(2), REWARDS, NO_CUTS, norm="standardise", gamma=0.99
    )
    # the six rewards: mean -28/6, var = mean(r^2) - mean^2 = 154/6 - (28/6)^2
    np.testing.assert_allclose(
        [stats.count, stats.mean, stats.var], [6, -28 / 6, 154 / 6 - (28 / 6) ** 2], rtol=1e-6
    )
    out = reward_norm.normalise(stats, REWARDS, norm="standardise")
    np.testing.assert_allclose(
        out, (REWARDS + 28 / 6) / np.sqrt(154 / 6 - (28 / 6) ** 2 + 1e-8), rtol=1e-5
    )
    # a second rollout merges: the statistics of all eight rewards
    stats = reward_norm.update(stats, MORE, np.zeros((1, 2), bool), norm="standardise", gamma=0.99)
    every = np.concatenate([REWARDS.ravel(), MORE.ravel()])
    np.testing.assert_allclose(
        [stats.count, stats.mean, stats.var], [8, every.mean(), every.var()], rtol=1e-5
    )


def test_batch_centre_hand_numbers():
    """Each rollout centred on its own mean, over the running std of every centred reward so far."""
    stats = reward_norm.update(
        reward_norm.init_stats(2), REWARDS, NO_CUTS, norm="batch_centre", gamma=0.99
    )
    centred = REWARDS - REWARDS.mean()  # the mean is -28/6
    np.testing.assert_allclose([stats.mean, stats.var], [0.0, centred.var()], atol=1e-6, rtol=1e-6)
    np.testing.assert_allclose(
        reward_norm.normalise(stats, REWARDS, norm="batch_centre"),
        centred / np.sqrt(centred.var() + 1e-8),
        rtol=1e-5,
    )
    # a drifting stream: the second rollout 100 lower is centred on its own mean, not on a lagging
    # one
    later = REWARDS - 100.0
    stats = reward_norm.update(stats, later, NO_CUTS, norm="batch_centre", gamma=0.99)
    out = reward_norm.normalise(stats, later, norm="batch_centre")
    np.testing.assert_allclose(float(np.mean(out)), 0.0, atol=1e-5)
    np.testing.assert_allclose(stats.var, centred.var(), rtol=1e-5)  # the same deviations twice


def test_return_std_hand_numbers():
    """G_t = r_t + gamma G_{t-1} per env, continued across rollouts; rewards / std(every G)."""
    g = 0.5
    stats = reward_norm.update(
        reward_norm.init_stats(2), REWARDS, NO_CUTS, norm="return_std", gamma=g
    )
    env0 = [-4.0, -4.0 * g - 5.0, (-4.0 * g - 5.0) * g - 2.0]  # -4, -7, -5.5
    env1 = [-6.0, -6.0 * g - 3.0, (-6.0 * g - 3.0) * g - 8.0]  # -6, -6, -11
    returns = np.array(env0 + env1)
    np.testing.assert_allclose(stats.discounted, [env0[-1], env1[-1]], rtol=1e-6)
    np.testing.assert_allclose([stats.mean, stats.var], [returns.mean(), returns.var()], rtol=1e-5)
    np.testing.assert_allclose(
        reward_norm.normalise(stats, REWARDS, norm="return_std"),
        REWARDS / np.sqrt(returns.var() + 1e-8),
        rtol=1e-5,
    )
    stats = reward_norm.update(stats, MORE, np.zeros((1, 2), bool), norm="return_std", gamma=g)
    every = np.concatenate([returns, [env0[-1] * g - 1.0, env1[-1] * g - 9.0]])
    np.testing.assert_allclose(stats.discounted, every[-2:], rtol=1e-6)
    np.testing.assert_allclose(stats.var, every.var(), rtol=1e-5)
    # an episodic return is cut after a terminal: env 0's G starts again at step 2
    cuts = NO_CUTS.copy()
    cuts[1, 0] = True
    cut = reward_norm.discounted_returns(jnp.zeros(2), REWARDS, cuts, g)
    np.testing.assert_allclose(cut[:, 0], [-4.0, -7.0, -2.0], rtol=1e-6)


def test_centred_return_std_hand_numbers():
    """Rollout-centred rewards over the std of their running discounted return (per env)."""
    g = 0.5
    stats = reward_norm.update(
        reward_norm.init_stats(2), REWARDS, NO_CUTS, norm="centred_return_std", gamma=g
    )
    c = REWARDS - REWARDS.mean()  # mean -28/6
    env0 = [c[0, 0], c[0, 0] * g + c[1, 0], (c[0, 0] * g + c[1, 0]) * g + c[2, 0]]
    env1 = [c[0, 1], c[0, 1] * g + c[1, 1], (c[0, 1] * g + c[1, 1]) * g + c[2, 1]]
    returns = np.array(env0 + env1)
    np.testing.assert_allclose(stats.discounted, [env0[-1], env1[-1]], rtol=1e-5)
    np.testing.assert_allclose(stats.var, returns.var(), rtol=1e-5)
    np.testing.assert_allclose(
        reward_norm.normalise(stats, REWARDS, norm="centred_return_std"),
        c / np.sqrt(returns.var() + 1e-8),
        rtol=1e-5,
    )
    # an offset of the whole stream changes nothing
    shifted = reward_norm.update(
        reward_norm.init_stats(2), REWARDS - 50.0, NO_CUTS, norm="centred_return_std", gamma=g
    )
    np.testing.assert_allclose(shifted.var, stats.var, rtol=1e-5)


def test_none_leaves_rewards_and_statistics_alone():
    stats = reward_norm.init_stats(2)
    assert reward_norm.update(stats, REWARDS, NO_CUTS, norm="none", gamma=0.99) is stats
    np.testing.assert_array_equal(reward_norm.normalise(stats, REWARDS, norm="none"), REWARDS)
    with pytest.raises(ValueError, match="intrinsic_reward_norm"):
        reward_norm.normalise(stats, REWARDS, norm="whiten")


def test_statistics_restore_bit_exact_and_version_2_checkpoints_restore(tmp_path):
    spec = EnvSpec((4,), np.dtype(np.float32), 2)
    cfg = Config(num_processes=2, tasks=("CartPole-v1",), method="tapd", agnostic_phase=True)
    stats = reward_norm.update(
        reward_norm.init_stats(2), REWARDS / 3.0, NO_CUTS, norm="return_std", gamma=0.99
    )
    agent = fresh_agent(cfg, spec).replace(intrinsic=stats)
    saver = ckpt.Checkpointer(tmp_path)
    path = saver.save(7, agent, {"config": cfg.to_dict()}, permanent=True)
    saver.close()
    restored = ckpt.restore(path, fresh_agent(cfg, spec)).intrinsic
    for a, b in zip(jax.tree.leaves(restored), jax.tree.leaves(stats), strict=True):
        assert np.asarray(a).tobytes() == np.asarray(b).tobytes()
    # a checkpoint written by the code before the statistics existed (format 2, commit 7bfe89a):
    # restored with fresh ones
    old = Path(__file__).parent / "data" / "checkpoint_v2" / "checkpoints" / "7"
    assert ckpt.read_meta(old)["format_version"] == 2
    old_cfg = dataclasses.replace(cfg, mlp_hidden=(4,))
    back = restore_agent(old, old_cfg, spec, ckpt.read_meta(old))
    assert float(back.intrinsic.count) == 0.0 and back.intrinsic.discounted.shape == (2,)
    made = fresh_agent(
        old_cfg, EnvSpec((4,), np.dtype(np.float32), 2)
    )  # what that code saved (same seed, same init)
    # equal to float32 rounding, not bit for bit: the init's arithmetic differs in the last bit
    # between CPUs (a kernel drawn from another key differs in every element, by ~1e-2)
    np.testing.assert_allclose(
        back.kb.params["params"]["actor"]["kernel"],
        made.kb.params["params"]["actor"]["kernel"],
        rtol=1e-6,
        atol=1e-9,
    )


# ---------------------------------------------------------------- the Fisher, the KB value, eq. 10
SPEC = EnvSpec((5,), np.dtype(np.float32), 3)


def _steps(**overrides):
    cfg = Config(
        tasks=("CartPole-v1",), mlp_hidden=(8, 8), num_processes=4, num_steps=4, **overrides
    )
    return cfg, RunSteps.build(cfg, SPEC)


@pytest.mark.parametrize("normalised", [True, False])
def test_fisher_advantage_norm_against_a_plain_loop(make_rollout, normalised):
    """F = mean_i (d/dtheta log pi(a_i|s_i) * A_i / s)^2 with s = rms of the rollout's A (1 when
    off)."""
    cfg, steps = _steps(fisher_advantage_norm=normalised)
    agent = fresh_agent(cfg, SPEC)
    batch = make_rollout(4, 4, (5,), seed=3, num_actions=3)
    batch = batch.replace(rewards=batch.rewards * 40.0 - 7.0)  # a large, offset reward scale
    learner = FisherLearner(steps)
    phase = Phase("fisher", "CartPole-v1", 0, 16)
    carry, _ = learner.update(learner.init(agent, RunPosition(), phase), batch)
    adv = np.asarray(steps.a2c.advantages(agent.kb.params, None, batch, laterals=False)).reshape(-1)
    scale = np.sqrt(np.mean(adv**2)) if normalised else 1.0
    obs = batch.obs[:-1].reshape(16, 5)
    column = make_column(hyperparams(cfg).network, SPEC, lateral_columns=0)  # the KB's
    grads = [
        jax.grad(sample_objective, argnums=1)(
            column,
            agent.kb.params,
            obs[i],
            batch.actions.reshape(-1)[i],
            adv[i] / scale,
            "log_pi_advantage",
        )
        for i in range(16)
    ]
    loop = jax.tree.map(
        lambda *g: np.sum(np.stack([np.asarray(x) ** 2 for x in g]), axis=0), *grads
    )
    jax.tree.map(
        lambda a, b: np.testing.assert_allclose(
            a, b, rtol=2e-4, atol=1e-9 * float(np.max(b)) + 1e-30
        ),
        carry.sums,
        loop,
    )
    # free of the reward scale: about the same Fisher from rewards 10x larger (A = R - V, V fixed)
    if normalised:
        louder = batch.replace(rewards=batch.rewards * 10.0)
        big, _ = learner.update(learner.init(agent, RunPosition(), phase), louder)
        adv_big = np.asarray(steps.a2c.advantages(agent.kb.params, None, louder, laterals=False))
        assert np.sqrt(np.mean(adv_big**2)) > 5 * scale  # the raw advantages did grow
        total = lambda tree: sum(float(np.sum(x)) for x in jax.tree.leaves(tree))  # noqa: E731
        np.testing.assert_allclose(total(big.sums), total(carry.sums), rtol=0.1)


@pytest.mark.parametrize("option, coef", [("none", 0.0), ("regress", 0.5), ("reset", 0.5)])
def test_agnostic_compress_value_regression_per_option(option, coef):
    cfg, steps = _steps(agnostic_kb_value=option, method="tapd")
    agent = fresh_agent(cfg, SPEC)
    learner = CompressLearner(steps)
    agnostic = learner.init(
        agent, RunPosition(), Phase("compress", "CartPole-v1", 0, 16, agnostic=True)
    )
    task = learner.init(agent, RunPosition(), Phase("compress", "CartPole-v1", 0, 16))
    assert float(agnostic.value_coef) == coef and float(task.value_coef) == 0.5


def test_distill_without_value_regression_leaves_the_kb_critic(make_rollout):
    cfg, steps = _steps()
    agent = fresh_agent(cfg, SPEC)
    obs = make_rollout(4, 4, (5,), seed=1, num_actions=3).obs[:-1].reshape(16, 5)
    zero = jnp.float32(0.0)
    kb, m = steps.distill(
        agent.kb,
        agent.active.params,
        None,
        obs,
        agent.fisher,
        agent.anchor,
        zero,
        zero,
        laterals=False,
    )
    np.testing.assert_array_equal(
        kb.params["params"]["critic"]["kernel"], agent.kb.params["params"]["critic"]["kernel"]
    )
    assert not np.array_equal(
        kb.params["params"]["actor"]["kernel"], agent.kb.params["params"]["actor"]["kernel"]
    )
    kb, _ = steps.distill(
        agent.kb,
        agent.active.params,
        None,
        obs,
        agent.fisher,
        agent.anchor,
        zero,
        jnp.float32(0.5),
        laterals=False,
    )
    assert not np.array_equal(
        kb.params["params"]["critic"]["kernel"], agent.kb.params["params"]["critic"]["kernel"]
    )


@pytest.mark.parametrize("option", ["reset", "regress"])
def test_kb_value_head_reset_when_the_agnostic_phase_ends(option):
    """reset: the first downstream progress (the phase the schedule marks after_agnostic)
    re-initialises the KB's critic (only it); no other progress phase does."""
    cfg, steps = _steps(
        agnostic_kb_value=option,
        method="tapd",
        variation=2,
        num_samples_drawn=2,
        agnostic_tasks=("CartPole-v1",),
    )
    phases = methods.schedule(cfg)
    marked = [i for i, p in enumerate(phases) if p.after_agnostic]
    first_downstream = next(i for i, p in enumerate(phases) if not p.agnostic)
    assert marked == [first_downstream] and phases[first_downstream].kind == "progress"
    later = [p for p in phases[first_downstream + 1 :] if p.kind == "progress"]
    agent = fresh_agent(cfg, SPEC)
    critic = jax.tree.map(lambda x: x + 3.0, agent.kb.params["params"]["critic"])
    agent = agent.replace(
        kb=agent.kb.replace(params={"params": {**agent.kb.params["params"], "critic": critic}})
    )
    learner = ProgressLearner(steps)
    cases = [(phases[first_downstream], option == "reset")] + [(p, False) for p in later]
    assert len(cases) >= 2
    for phase, expect_reset in cases:
        after, _ = learner.begin(agent, RunPosition(compresses_done=2), phase)
        kb, before = after.kb.params["params"], agent.kb.params["params"]
        reset = not np.array_equal(kb["critic"]["kernel"], before["critic"]["kernel"])
        assert reset == expect_reset, (phase, option)
        np.testing.assert_array_equal(kb["hidden"]["kernel"], before["hidden"]["kernel"])
        if reset:
            assert float(np.max(np.abs(kb["critic"]["bias"]))) == 0.0
            np.testing.assert_array_equal(
                after.lateral_kb["params"]["critic"]["kernel"], kb["critic"]["kernel"]
            )


def test_ewc_penalty_gamma_of_eq_10():
    for on, factor in ((False, 2.0), (True, 2.0 * 0.3)):
        cfg = dataclasses.replace(
            Config(), ewc_lambda=2.0, ewc_gamma=0.3, ewc_penalty_gamma=on, ewc_start=0
        )
        _, lam = ewc_switch(cfg, jnp.bool_(True), jnp.int32(5))
        np.testing.assert_allclose(float(lam), factor, rtol=1e-6)


def test_run_labels_name_the_scale_settings():
    from tapd_jax.analysis.runs import run_label

    today = Config(method="tapd", agnostic_phase=True).to_dict()
    assert run_label(today) == "tapd-v1"
    assert run_label({**today, **PAPER_LITERAL}) == "tapd-v1 (paper-literal)"
    old = {
        k: v for k, v in today.items() if k not in PAPER_LITERAL
    }  # a run from before the options existed
    assert run_label(old) == "tapd-v1 (paper-literal)"
    assert (
        run_label({**today, "intrinsic_reward_norm": "none"})
        == "tapd-v1 (intrinsic_reward_norm=none)"
    )
    pc = Config(method="progress-compress").to_dict()
    assert (
        run_label({**pc, "intrinsic_reward_norm": "none"}) == "progress-compress"
    )  # no intrinsic reward there
    assert run_label({**pc, **PAPER_LITERAL}) == "progress-compress (paper-literal)"
    assert run_label(Config(method="a2c").to_dict()) == "a2c"
