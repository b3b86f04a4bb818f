"""Jitted act and update steps of the networks. Each update is `update(state, ..., batch) -> (state, metrics)`.

`laterals` is a static (Python bool) argument: switching laterals on compiles a second version
once, never one per call. `kb_params` is the KB the active column reads through its laterals;
None where laterals are off. The learners (`learners.py`) compose these inside their own jits.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import optax

from tapd_jax.core import reward_norm
from tapd_jax.core.batch import Rollout
from tapd_jax.core.losses import (
    a2c_loss,
    distill_kl,
    ewc_penalty,
    forward_loss,
    intrinsic_reward,
    nstep_returns,
)
from tapd_jax.core.networks import Column, ForwardModel, column_forward, progressive_forward
from tapd_jax.core.reward_norm import RewardStats
from tapd_jax.core.state import TrainState, make_column, make_optimizer


@dataclasses.dataclass(frozen=True)
class A2CSteps:
    """The jitted functions of the active column for one network architecture and config."""

    act: Callable[..., tuple[jax.Array, jax.Array, jax.Array]]
    act_keeping_kb: Callable[
        ..., tuple[jax.Array, jax.Array, jax.Array, Any]
    ]  # act with laterals, + KB activations
    value: Callable[..., jax.Array]
    advantages: Callable[..., jax.Array]
    update: Callable[..., tuple[TrainState, dict[str, jax.Array]]]
    update_ewc: Callable[
        ..., tuple[TrainState, dict[str, jax.Array]]
    ]  # the Online EWC baseline's step


def a2c_step(
    forward: Callable, state: TrainState, batch: Rollout, tx, cfg, penalty: Callable | None = None
):
    """One A2C step (un-jitted, to compose): `forward(params, obs) -> (logits, values)` is the
    network being trained; `penalty(params)` an extra loss term (online EWC). -> (state, metrics)."""
    steps, envs = batch.actions.shape

    def loss_fn(params):
        obs = batch.obs.reshape((steps + 1) * envs, *batch.obs.shape[2:])
        logits, values = forward(params, obs)
        values = values.reshape(steps + 1, envs)
        returns = nstep_returns(
            batch.rewards,
            batch.terminals,
            batch.truncations,
            batch.truncation_values,
            jax.lax.stop_gradient(values[-1]),
            gamma=cfg.gamma,
        )
        loss, metrics = a2c_loss(
            logits[: steps * envs],
            values[:-1].reshape(-1),
            batch.actions.reshape(-1),
            returns.reshape(-1),
            value_coef=cfg.value_loss_coef,
            entropy_coef=cfg.entropy_coef,
        )
        if penalty is not None:
            extra = penalty(params)
            loss = loss + extra
            metrics = {**metrics, "loss": loss, "ewc": extra}
        return loss, metrics

    grads, metrics = jax.grad(loss_fn, has_aux=True)(state.params)
    metrics["grad_norm"] = optax.global_norm(grads)
    state = state.apply_gradients(grads, tx)
    metrics["param_norm"] = optax.global_norm(state.params)  # non-finite iff a parameter is
    return state, metrics


def make_a2c_steps(column: Column, cfg) -> A2CSteps:
    gamma = cfg.gamma
    tx = make_optimizer(cfg)

    @partial(jax.jit, static_argnames=("laterals", "greedy"))
    def act(
        params: Any,
        kb_params: Any,
        obs: jax.Array,
        key: jax.Array,
        *,
        laterals: bool,
        greedy: bool = False,
    ):
        """Actions [N] (sampled, or argmax when greedy) and values [N]; returns the next key."""
        logits, values, _ = column_forward(column, params, kb_params, obs, laterals)
        actions, key = _choose(logits, key, greedy)
        return actions, values, key

    @jax.jit
    def act_keeping_kb(params: Any, kb_params: Any, obs: jax.Array, key: jax.Array):
        """`act` with laterals, also returning the KB's activations on obs (for `Rollout.kb_activations`)."""
        kb_acts = column.apply(kb_params, obs)[2]
        logits, values, _ = column.apply(params, obs, [kb_acts])
        actions, key = _choose(logits, key, False)
        return actions, values, key, kb_acts

    @partial(jax.jit, static_argnames=("laterals",))
    def value(params: Any, kb_params: Any, obs: jax.Array, *, laterals: bool) -> jax.Array:
        return column_forward(column, params, kb_params, obs, laterals)[1]

    @partial(jax.jit, static_argnames=("laterals",))
    def advantages(params: Any, kb_params: Any, batch: Rollout, *, laterals: bool) -> jax.Array:
        """n-step advantages R_t - V(s_t) [T, N] of a rollout under these parameters."""
        steps, envs = batch.actions.shape
        obs = batch.obs.reshape((steps + 1) * envs, *batch.obs.shape[2:])
        values = column_forward(column, params, kb_params, obs, laterals)[1].reshape(
            steps + 1, envs
        )
        returns = nstep_returns(
            batch.rewards,
            batch.terminals,
            batch.truncations,
            batch.truncation_values,
            values[-1],
            gamma=gamma,
        )
        return returns - values[:-1]

    def forward_reading_kb(
        params: Any, kb_params: Any, obs: jax.Array, batch: Rollout, laterals: bool
    ):
        if not laterals or batch.kb_activations is None:
            return column_forward(column, params, kb_params, obs, laterals)[:2]
        # the KB activations kept while acting cover obs[:T]; only the bootstrap obs[T] is new
        last = column.apply(kb_params, batch.obs[-1])[2]
        kb_acts = jax.tree.map(
            lambda kept, new: jnp.concatenate([kept.reshape(-1, *new.shape[1:]), new]),
            batch.kb_activations,
            last,
        )
        return column.apply(params, obs, [kb_acts])[:2]

    @partial(jax.jit, static_argnames=("laterals",))
    def update(state: TrainState, kb_params: Any, batch: Rollout, *, laterals: bool):
        """One A2C step on a rollout; the KB is read (under stop_gradient) but never moved."""
        return a2c_step(
            lambda params, obs: forward_reading_kb(params, kb_params, obs, batch, laterals),
            state,
            batch,
            tx,
            cfg,
        )

    @jax.jit
    def update_ewc(
        state: TrainState, batch: Rollout, fisher: Any, anchor: Any, ewc_lambda: jax.Array
    ):
        """Online EWC (the baseline): A2C of one plain column (no laterals) plus (lambda/2) sum F (theta - theta*)^2."""
        forward = lambda params, obs: column.apply(params, obs)[:2]  # noqa: E731
        penalty = lambda params: ewc_penalty(params, anchor, fisher, ewc_lambda=ewc_lambda)  # noqa: E731
        return a2c_step(forward, state, batch, tx, cfg, penalty)

    return A2CSteps(
        act=act,
        act_keeping_kb=act_keeping_kb,
        value=value,
        advantages=advantages,
        update=update,
        update_ewc=update_ewc,
    )


def _choose(logits: jax.Array, key: jax.Array, greedy: bool) -> tuple[jax.Array, jax.Array]:
    key, sub = jax.random.split(key)
    actions = jnp.argmax(logits, -1) if greedy else jax.random.categorical(sub, logits)
    return actions.astype(jnp.int32), key


@dataclasses.dataclass(frozen=True)
class ProgressiveSteps:
    """Progressive Nets: act with a column (reading every earlier one), update the last column only."""

    columns: Callable[[int], list[Column]]
    act: Callable[..., tuple[jax.Array, jax.Array, jax.Array]]
    update: Callable[..., tuple[TrainState, dict[str, jax.Array]]]


def make_progressive_steps(num_actions: int, cfg) -> ProgressiveSteps:
    """Column k (0-based) has adaptors from the k columns before it; `params` tuples hold columns
    0..k. The tuple length fixes the architecture, so each column count compiles once."""
    tx = make_optimizer(cfg)

    def columns(n: int) -> list[Column]:
        return [make_column(cfg, num_actions, lateral_columns=k) for k in range(n)]

    @partial(jax.jit, static_argnames=("greedy",))
    def act(params: tuple, obs: jax.Array, key: jax.Array, *, greedy: bool = False):
        logits, values, _ = progressive_forward(columns(len(params)), params, obs)
        actions, key = _choose(logits, key, greedy)
        return actions, values, key

    @jax.jit
    def update(state: TrainState, frozen: tuple, batch: Rollout):
        """A2C on the newest column (`state`), reading the frozen earlier columns."""
        cols = columns(len(frozen) + 1)
        forward = lambda params, obs: progressive_forward(cols, (*frozen, params), obs)[:2]  # noqa: E731
        return a2c_step(forward, state, batch, tx, cfg)

    return ProgressiveSteps(columns=columns, act=act, update=update)


def make_distill_step(column: Column, cfg):
    """Jitted compress step on the KB: KL(pi_active || pi_kb) + c (V_kb - V_active)^2 + EWC.

    `update(kb, active_params, teacher_kb_params, obs, fisher, anchor, ewc_lambda, value_coef, *, laterals)`.
    The teacher is the active column reading `teacher_kb_params` (the KB as it was when the
    compress began) through its laterals, so it is a fixed policy; nothing here moves it.
    `ewc_lambda` and `value_coef` (c) are traced scalars (0 switches the penalty or the value
    regression off without a recompile).
    """
    temperature = cfg.distill_temperature
    tx = make_optimizer(cfg)

    @partial(jax.jit, static_argnames=("laterals",))
    def update(
        kb: TrainState,
        active_params,
        teacher_kb_params,
        obs,
        fisher,
        anchor,
        ewc_lambda,
        value_coef,
        *,
        laterals: bool,
    ):
        teacher_logits, teacher_values, _ = column_forward(
            column, active_params, teacher_kb_params, obs, laterals
        )

        def loss_fn(params):
            logits, values, _ = column.apply(params, obs)
            kl = distill_kl(teacher_logits, logits, temperature=temperature)
            value_loss = jnp.mean((values - jax.lax.stop_gradient(teacher_values)) ** 2)
            ewc = ewc_penalty(params, anchor, fisher, ewc_lambda=ewc_lambda)
            loss = kl + value_coef * value_loss + ewc
            return loss, {
                "loss": loss,
                "kl": kl,
                "value_loss": value_loss,
                "ewc": ewc,
                "kb_value_abs_mean": jnp.mean(jnp.abs(values)),
                "teacher_value_abs_mean": jnp.mean(jnp.abs(teacher_values)),
            }

        grads, metrics = jax.grad(loss_fn, has_aux=True)(kb.params)
        metrics["grad_norm"] = optax.global_norm(grads)
        kb = kb.apply_gradients(grads, tx)
        metrics["param_norm"] = optax.global_norm(kb.params)
        return kb, metrics

    return update


FORWARD_TARGETS = ("stop_gradient", "gradient", "frozen")


@dataclasses.dataclass(frozen=True)
class ExploreSteps:
    """Jitted steps of the task-agnostic phase: intrinsic rewards and the joint explore update."""

    forward_loss: Callable[
        ..., tuple[jax.Array, Any]
    ]  # (forward params, batch) -> (L_forward, per-sample parts)
    rewards: Callable[
        ..., tuple[jax.Array, dict[str, jax.Array]]
    ]  # raw r_i = log(L_forward + eps), [T, N]
    intrinsic_batch: Callable[
        ..., tuple[Rollout, dict[str, jax.Array]]
    ]  # the rollout as the explore A2C sees it
    update: Callable[..., tuple[TrainState, TrainState, RewardStats, dict[str, jax.Array]]]


def make_explore_steps(
    column: Column, forward_model: ForwardModel, cfg, a2c: A2CSteps
) -> ExploreSteps:
    """A2C of the active column on r_i = log(L_forward + eps) alone, and the forward model's step.

    L_forward = ||phi(s_{t+1}) - F(phi(s_t), a_t)||^2 per transition. Target features are under
    stop_gradient ("stop_gradient", default), trained through ("gradient", the reference code), or
    the encoder is never trained ("frozen": random features, Burda et al. 2018). Transitions across
    a game reset (the next frame belongs to a new game) are left out of L_forward and get the
    batch-mean reward. The rewards are then normalised as cfg.intrinsic_reward_norm says
    (`reward_norm.py`; statistics updated with each explore rollout). The intrinsic return is
    non-episodic unless cfg.intrinsic_episodic: a log reward is mostly negative, and cutting
    returns at terminals would pay the agent to die. The rollout's extrinsic rewards are never read.
    """
    if cfg.forward_target not in FORWARD_TARGETS:
        raise ValueError(
            f"forward_target must be one of {FORWARD_TARGETS}, got {cfg.forward_target!r}"
        )
    eps, target, episodic = cfg.intrinsic_eps, cfg.forward_target, cfg.intrinsic_episodic
    norm, gamma = cfg.intrinsic_reward_norm, cfg.gamma
    tx = make_optimizer(cfg)

    def forward_loss_fn(params: Any, batch: Rollout):
        steps, envs = batch.actions.shape
        obs = batch.obs.reshape((steps + 1) * envs, *batch.obs.shape[2:])
        phi = forward_model.apply(params, obs, method=ForwardModel.encode).reshape(
            steps + 1, envs, -1
        )
        phi_t, phi_next = phi[:-1].reshape(steps * envs, -1), phi[1:].reshape(steps * envs, -1)
        if target != "gradient":
            phi_next = jax.lax.stop_gradient(phi_next)
        pred = forward_model.apply(
            params, phi_t, batch.actions.reshape(-1), method=ForwardModel.predict
        )
        per_sample = forward_loss(phi_next, pred)
        valid = ~batch.resets.reshape(-1)
        loss = jnp.sum(jnp.where(valid, per_sample, 0.0)) / jnp.maximum(jnp.sum(valid), 1)
        return loss, (per_sample, valid, phi_t)

    def rewards_and_metrics(per_sample, valid, phi_t, shape):
        r = intrinsic_reward(per_sample, eps=eps)
        mean_valid = jnp.sum(jnp.where(valid, r, 0.0)) / jnp.maximum(jnp.sum(valid), 1)
        r = jnp.where(valid, r, mean_valid).reshape(shape)
        metrics = {
            "intrinsic_reward": jnp.mean(r),
            "forward_loss_per_sample": jnp.mean(per_sample),
            "feature_std": jnp.mean(jnp.std(phi_t, axis=0)),
        }
        return r, metrics

    @jax.jit
    def rewards(forward_params: Any, batch: Rollout):
        """Raw intrinsic rewards [T, N] of a rollout under the current forward model (no update, no normalisation)."""
        _, (per_sample, valid, phi_t) = forward_loss_fn(forward_params, batch)
        return rewards_and_metrics(per_sample, valid, phi_t, batch.actions.shape)

    def with_intrinsic_rewards(batch: Rollout, r: jax.Array) -> Rollout:
        if episodic:
            return batch.replace(rewards=r)
        none = jnp.zeros_like(batch.terminals)
        return batch.replace(rewards=r, terminals=none, truncations=none)

    def return_cuts(
        batch: Rollout,
    ) -> jax.Array:  # where the intrinsic return is cut (never, unless episodic)
        return (
            (batch.terminals | batch.truncations) if episodic else jnp.zeros_like(batch.terminals)
        )

    @jax.jit
    def intrinsic_batch(
        forward_params: Any, stats: RewardStats, batch: Rollout
    ) -> tuple[Rollout, dict[str, jax.Array]]:
        """The rollout with intrinsic rewards under the current forward model, normalised with
        `stats` as they are (not updated), terminals and truncations cleared unless
        intrinsic_episodic (what the task-agnostic Fisher learns from)."""
        r, metrics = rewards(forward_params, batch)
        return with_intrinsic_rewards(batch, reward_norm.normalise(stats, r, norm=norm)), metrics

    @partial(jax.jit, static_argnames=("laterals",))
    def update(
        active: TrainState,
        forward: TrainState,
        stats: RewardStats,
        kb_params: Any,
        batch: Rollout,
        *,
        laterals: bool,
    ):
        """Rewards from the forward model before its step, the statistics updated with them and the
        rewards normalised, then one A2C step and one forward step -> (active, forward, stats, metrics)."""
        (loss, (per_sample, valid, phi_t)), grads = jax.value_and_grad(
            forward_loss_fn, has_aux=True
        )(forward.params, batch)
        if target == "frozen":
            grads = jax.tree_util.tree_map_with_path(
                lambda path, g: jnp.zeros_like(g) if "encoder" in jax.tree_util.keystr(path) else g,
                grads,
            )
        r, metrics = rewards_and_metrics(per_sample, valid, phi_t, batch.actions.shape)
        stats = reward_norm.update(stats, r, return_cuts(batch), norm=norm, gamma=gamma)
        r_learned = reward_norm.normalise(stats, r, norm=norm)
        active, a2c_metrics = a2c.update(
            active, kb_params, with_intrinsic_rewards(batch, r_learned), laterals=laterals
        )
        forward = forward.apply_gradients(grads, tx)
        metrics = {
            **a2c_metrics,
            **metrics,
            "forward_loss": loss,
            "forward_grad_norm": optax.global_norm(grads),
            "forward_param_norm": optax.global_norm(forward.params),
            "intrinsic_reward_learned": jnp.mean(r_learned),
            "intrinsic_norm_mean": stats.mean,
            "intrinsic_norm_std": jnp.sqrt(stats.var),
        }
        return active, forward, stats, metrics

    return ExploreSteps(
        forward_loss=forward_loss_fn,
        rewards=rewards,
        intrinsic_batch=intrinsic_batch,
        update=update,
    )
