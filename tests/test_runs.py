"""Whole runs (tiny CartPole schedules, the real runner, loop and learners) checked against what the
paper's method says each phase does. Spies wrap the real learners and record what they saw."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapd_jax.core import reward_norm
from tapd_jax.core.fisher import sample_objective
from tapd_jax.core.losses import distill_kl
from tapd_jax.core.networks import column_forward
from tapd_jax.core.state import make_optimizer, networks
from tapd_jax.experiment.config import Config
from tapd_jax.training.runner import Runner
from tapd_jax.training.settings import hyperparams

TINY = dict(
    tasks=("CartPole-v1",),
    agnostic_tasks=("CartPole-v1",),
    num_visits=2,
    num_env_steps_progress=400,
    num_env_steps_compress=400,
    num_env_steps_agnostic=400,
    num_env_steps_agnostic_compress=400,
    num_samples_drawn=2,
    num_steps_fisher=2,
    eval_steps=100,
    eval_envs=1,
    ewc_start=200,
    log_every=1,
    checkpoint_every=10**9,
)


class Spy:
    """A real learner, recording every init (phase, position, agent, carry), act (carry, obs,
    actions) and update (carry before, batch, carry after, metrics); `phase_updates(k)` are the
    updates of the k-th phase it ran."""

    def __init__(self, learner):
        self.learner, self.inits, self.acts, self.updates, self._of = learner, [], [], [], []

    def __getattr__(self, name):
        return getattr(self.learner, name)

    def init(self, agent, position, phase):
        carry = self.learner.init(agent, position, phase)
        self.inits.append((phase, position, agent, carry))
        return carry

    def act(self, carry, obs):
        actions, new, extras = self.learner.act(carry, obs)
        self.acts.append((carry, obs, np.asarray(actions)))
        return actions, new, extras

    def update(self, carry, batch):
        new, metrics = self.learner.update(carry, batch)
        self.updates.append((carry, batch, new, metrics))
        self._of.append(len(self.inits) - 1)
        return new, metrics

    def phase_updates(self, k):
        return [u for u, of in zip(self.updates, self._of, strict=True) if of == k]


def spied_run(tmp_path, **overrides):
    cfg = Config(**{**TINY, **overrides})
    runner = Runner(cfg, tmp_path, progress_bar=False, tensorboard=False)
    spies = {kind: Spy(learner) for kind, learner in runner.learners.items() if kind != "evaluate"}
    runner.learners.update(spies)
    runner.run()
    return cfg, runner, spies


def _equal(a, b) -> bool:
    return all(
        np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
    )


@pytest.fixture(scope="module")
def pc(tmp_path_factory):
    return spied_run(tmp_path_factory.mktemp("pc"), method="progress-compress")


@pytest.fixture(scope="module")
def tapd(tmp_path_factory):
    return spied_run(tmp_path_factory.mktemp("tapd"), method="tapd")


def test_laterals_off_until_the_first_compress_has_finished_then_on(pc, tapd):
    _, _, spies = pc
    seen = [
        (phase.visit, carry.laterals, carry.kb_params is None)
        for phase, _, _, carry in spies["progress"].inits
    ]
    assert seen == [(0, False, True), (1, True, False)]
    _, _, spies = tapd  # two task-agnostic draws, then the task: laterals from the second draw on
    assert [carry.laterals for *_, carry in spies["explore"].inits] == [False, True]
    assert [carry.laterals for *_, carry in spies["progress"].inits] == [True, True]
    for carry, batch, *_ in spies[
        "progress"
    ].updates:  # the KB activations kept while acting reach the update
        assert (batch.kb_activations is not None) == carry.laterals


def test_compress_teacher_reads_the_kb_of_the_progress_phase(pc):
    cfg, runner, spies = pc
    column = networks(hyperparams(cfg).network, runner.spec)[0]
    kb_in_progress = (
        spies["progress"].inits[1][3].kb_params
    )  # the second visit's progress, laterals on
    updates = [u for u in spies["compress"].updates if u[0].laterals]
    assert len(updates) == 2
    distinguished = False
    for carry, batch, _, metrics in updates:
        obs = jnp.asarray(batch.obs[:-1].reshape(-1, 4))
        student = column.apply(carry.kb.params, obs)[0]
        teacher = column_forward(column, carry.teacher, kb_in_progress, obs, True)[0]
        np.testing.assert_allclose(metrics["kl"], distill_kl(teacher, student), rtol=1e-5)
        moving_teacher = column_forward(column, carry.teacher, carry.kb.params, obs, True)[0]
        distinguished |= (
            abs(float(distill_kl(moving_teacher, student)) - float(metrics["kl"])) > 1e-6
        )
    assert distinguished  # the KB being trained would have been another teacher


def _loop_fisher(cfg, runner, spy):
    """F_new of each Fisher phase by a plain loop of single-sample gradients of log pi_kb(a|s) A
    (A over its rollout's root mean square where fisher_advantage_norm, the default)."""
    column = networks(hyperparams(cfg).network, runner.spec)[0]
    a2c = runner.learners["fisher"].steps.a2c
    out = []
    for k, (phase, _, _, carry) in enumerate(spy.inits):
        batches = [b for _, b, *_ in spy.phase_updates(k)]
        obs = np.concatenate([b.obs[:-1].reshape(-1, 4) for b in batches])[: phase.steps]
        actions = np.concatenate([b.actions.reshape(-1) for b in batches])[: phase.steps]
        per_rollout = [
            np.asarray(a2c.advantages(carry.params, None, b, laterals=False)).reshape(-1)
            for b in batches
        ]
        if cfg.fisher_advantage_norm:
            per_rollout = [a / np.sqrt(np.mean(a**2) + 1e-12) for a in per_rollout]
        adv = np.concatenate(per_rollout)[: phase.steps]
        grads = [
            jax.grad(sample_objective, argnums=1)(
                column, carry.params, obs[i], actions[i], adv[i], cfg.fisher_target
            )
            for i in range(phase.steps)
        ]
        out.append(
            jax.tree.map(
                lambda *g: np.mean(np.stack([np.asarray(x) ** 2 for x in g]), axis=0), *grads
            )
        )
    return out


@pytest.mark.parametrize(
    "method, trained_by", [("progress-compress", "compress"), ("online-ewc", "progress_ewc")]
)
def test_the_fisher_is_the_kbs_and_the_anchor_is_the_kb_after_its_training(
    tmp_path, pc, method, trained_by
):
    cfg, runner, spies = pc if method == "progress-compress" else spied_run(tmp_path, method=method)
    fisher = spies["fisher"]
    assert len(fisher.inits) == 2
    for k, (_, _, _, carry) in enumerate(fisher.inits):
        # the Fisher phase's network is the KB as its compress (Online EWC: its task's progress)
        # left it
        last = spies[trained_by].phase_updates(k)[-1][2]
        trained = last.kb if method == "progress-compress" else last.network
        assert _equal(carry.params, trained.params)
    f1, f2 = _loop_fisher(cfg, runner, fisher)
    expected = jax.tree.map(lambda a, b: cfg.ewc_gamma * a + b, f1, f2)  # F <- gamma F_old + F_new
    jax.tree.map(
        lambda a, b: np.testing.assert_allclose(a, b, rtol=2e-4, atol=1e-9),
        runner.agent.fisher,
        expected,
    )
    assert _equal(
        runner.agent.anchor, fisher.inits[1][3].params
    )  # theta* <- the KB at the last Fisher
    assert not _equal(runner.agent.anchor, fisher.inits[0][3].params)


def test_every_task_visit_starts_a_fresh_active_column_adaptors_and_optimiser(pc, tapd):
    """Each visit's active column starts at step 0 with a new optimiser state and new weights: new
    against the previous visit's initial weights (a column re-made from the same key would differ
    from the previous visit's trained weights only), and against its trained ones."""
    for _, runner, spies in (pc, tapd):
        tx = make_optimizer(hyperparams(runner.cfg).optimiser)
        inits = spies["progress"].inits
        ends = [spies["progress"].phase_updates(k)[-1][2].active for k in range(len(inits))]
        assert len(inits) == 2
        for k, (_, _, _, carry) in enumerate(inits):
            assert int(carry.active.step) == 0
            assert _equal(carry.active.opt_state, tx.init(carry.active.params))
            if k:
                # every weight matrix new, the adaptors' too (biases start at zero in every column,
                # and the scalar value adaptor's orthogonal init is +1 or -1)
                kernels = [
                    (jax.tree_util.keystr(p), fresh, before, trained)
                    for (p, fresh), before, trained in zip(
                        jax.tree_util.tree_leaves_with_path(carry.active.params),
                        jax.tree.leaves(inits[k - 1][3].active.params),
                        jax.tree.leaves(ends[k - 1].params),
                        strict=True,
                    )
                    if "kernel" in jax.tree_util.keystr(p) and fresh.size > 1
                ]
                assert any("lat0_" in name for name, *_ in kernels)
                for name, fresh, before, trained in kernels:
                    assert not np.array_equal(fresh, before), f"{name}: the previous visit's init"
                    assert not np.array_equal(fresh, trained), name


@pytest.mark.parametrize("episodic", [False, True])
def test_the_explore_return_is_not_cut_at_terminals_unless_episodic(tmp_path, tapd, episodic):
    cfg, runner, spies = (
        tapd
        if not episodic
        else spied_run(
            tmp_path, method="tapd", intrinsic_episodic=True, num_samples_drawn=1, num_visits=1
        )
    )
    steps = runner.learners["explore"].steps
    carry, batch, after, _ = spies["explore"].updates[0]
    assert batch.terminals.any()  # CartPole episodes end inside a rollout
    rewards, _ = steps.explore.rewards(carry.forward.params, batch)
    # normalised as the run's config says (reward_norm: its own tests), returns cut only where
    # episodic
    cuts = (batch.terminals | batch.truncations) if episodic else np.zeros_like(batch.terminals)
    stats = reward_norm.update(
        carry.intrinsic, rewards, cuts, norm=cfg.intrinsic_reward_norm, gamma=cfg.gamma
    )
    rewards = reward_norm.normalise(stats, rewards, norm=cfg.intrinsic_reward_norm)
    cleared = np.zeros_like(batch.terminals)
    a2c_batch = (
        batch.replace(rewards=rewards)
        if episodic
        else batch.replace(rewards=rewards, terminals=cleared, truncations=cleared)
    )
    expected, _ = steps.a2c.update(
        carry.active, carry.kb_params, a2c_batch, laterals=carry.laterals
    )
    jax.tree.map(
        lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7),
        after.active.params,
        expected.params,
    )
    other = (
        batch.replace(rewards=rewards, terminals=cleared, truncations=cleared)
        if episodic
        else batch.replace(rewards=rewards)
    )
    wrong, _ = steps.a2c.update(carry.active, carry.kb_params, other, laterals=carry.laterals)
    assert not _equal(wrong.params, expected.params)


@pytest.mark.parametrize("actor", ["kb", "active"])
def test_the_kb_acts_in_compress_by_default(tmp_path, pc, actor):
    cfg, runner, spies = (
        pc
        if actor == "kb"
        else spied_run(tmp_path, method="progress-compress", compress_actor="active", num_visits=1)
    )
    a2c = runner.learners["compress"].steps.a2c
    differs = False
    for carry, obs, actions in spies["compress"].acts:
        by_kb = np.asarray(a2c.act(carry.kb.params, None, obs, carry.key, laterals=False)[0])
        by_teacher = np.asarray(
            a2c.act(carry.teacher, carry.teacher_kb, obs, carry.key, laterals=carry.laterals)[0]
        )
        np.testing.assert_array_equal(actions, by_kb if actor == "kb" else by_teacher)
        differs |= not np.array_equal(by_kb, by_teacher)
    assert differs  # the two policies are told apart on these frames
