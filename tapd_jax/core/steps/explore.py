"""The task-agnostic phase's jitted steps: intrinsic rewards from the forward model's error, and
the joint explore update (A2C of the active column on them, one step of the forward model)."""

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
from tapd_jax.core.hparams import Explore, Hyperparams
from tapd_jax.core.losses import forward_loss, intrinsic_reward
from tapd_jax.core.networks import Column, ForwardModel
from tapd_jax.core.reward_norm import RewardStats
from tapd_jax.core.state import TrainState, make_optimizer
from tapd_jax.core.steps.a2c import A2CSteps

FORWARD_TARGETS = ("stop_gradient", "gradient", "frozen")


@dataclasses.dataclass(frozen=True)
class ExploreSteps:
    """Jitted steps of the task-agnostic phase: intrinsic rewards and the joint explore update."""

    # (forward params, batch) -> (L_forward, per-sample parts)
    forward_loss: Callable[..., tuple[jax.Array, Any]]
    # raw r_i = log(L_forward + eps), [T, N]
    rewards: Callable[..., tuple[jax.Array, dict[str, jax.Array]]]
    # the rollout as the explore A2C sees it
    intrinsic_batch: Callable[..., tuple[Rollout, dict[str, jax.Array]]]
    update: Callable[..., tuple[TrainState, TrainState, RewardStats, dict[str, jax.Array]]]


def make_explore_steps(
    column: Column, forward_model: ForwardModel, hp: Hyperparams, a2c: A2CSteps
) -> ExploreSteps:
    """A2C of the active column on r_i = log(L_forward + eps) alone, and the forward model's step.

    L_forward = ||phi(s_{t+1}) - F(phi(s_t), a_t)||^2 per transition. Target features are under
    stop_gradient ("stop_gradient", default), trained through ("gradient", the reference code), or
    the encoder is never trained ("frozen": random features, Burda et al. 2018). Transitions across
    a game reset (the next frame belongs to a new game) are left out of L_forward and get the
    batch-mean reward. The rewards are then normalised as hp.explore.reward_norm says
    (`reward_norm.py`; statistics updated with each explore rollout). The intrinsic return is
    non-episodic unless hp.explore.episodic: a log reward is mostly negative, and cutting
    returns at terminals would pay the agent to die. The rollout's extrinsic rewards are never read.
    The functions below are bound to the modules and these hyperparameters and jitted here, once.
    """
    ex = hp.explore
    if ex.forward_target not in FORWARD_TARGETS:
        raise ValueError(
            f"forward_target must be one of {FORWARD_TARGETS}, got {ex.forward_target!r}"
        )
    loss_fn = partial(forward_loss_fn, forward_model, ex.forward_target)
    jitted_rewards = jax.jit(partial(rewards, loss_fn, ex.eps))
    intrinsic = partial(intrinsic_batch, jitted_rewards, ex.episodic, ex.reward_norm)
    explore_update = partial(update, loss_fn, a2c, make_optimizer(hp.optimiser), ex, hp.a2c.gamma)
    return ExploreSteps(
        forward_loss=loss_fn,
        rewards=jitted_rewards,
        intrinsic_batch=jax.jit(intrinsic),
        update=jax.jit(explore_update, static_argnames=("laterals",)),
    )


def forward_loss_fn(forward_model: ForwardModel, target: str, params: Any, batch: Rollout):
    """-> (L_forward, (per-sample L_forward [T N], valid [T N], phi(s_t) [T N, features])):
    the mean over the transitions that stay in one game (`valid`, not across a reset)."""
    steps, envs = batch.actions.shape
    phi = forward_model.apply(params, batch.flat_obs(), method=ForwardModel.encode)
    phi = phi.reshape(steps + 1, envs, -1)
    phi_t, phi_next = phi[:-1].reshape(steps * envs, -1), phi[1:].reshape(steps * envs, -1)
    if target != "gradient":
        phi_next = jax.lax.stop_gradient(phi_next)
    actions = batch.actions.reshape(-1)
    pred = forward_model.apply(params, phi_t, actions, method=ForwardModel.predict)
    per_sample = forward_loss(phi_next, pred)
    valid = ~batch.resets.reshape(-1)
    loss = jnp.sum(jnp.where(valid, per_sample, 0.0)) / jnp.maximum(jnp.sum(valid), 1)
    return loss, (per_sample, valid, phi_t)


def rewards_and_metrics(eps: float, per_sample, valid, phi_t, shape):
    """Raw intrinsic rewards of `shape` [T, N] (a reset's the batch mean of the others) and their
    metrics."""
    r = intrinsic_reward(per_sample, eps=eps)
    mean_valid = jnp.sum(jnp.where(valid, r, 0.0)) / jnp.maximum(jnp.sum(valid), 1)
    r = jnp.where(valid, r, mean_valid).reshape(shape)
    metrics = {
        "intrinsic_reward": jnp.mean(r),
        "forward_loss_per_sample": jnp.mean(per_sample),
        "feature_std": jnp.mean(jnp.std(phi_t, axis=0)),
    }
    return r, metrics


def rewards(loss_fn: Callable, eps: float, forward_params: Any, batch: Rollout):
    """Raw intrinsic rewards [T, N] of a rollout under the current forward model (no update, no
    normalisation)."""
    _, (per_sample, valid, phi_t) = loss_fn(forward_params, batch)
    return rewards_and_metrics(eps, per_sample, valid, phi_t, batch.actions.shape)


def with_intrinsic_rewards(episodic: bool, batch: Rollout, r: jax.Array) -> Rollout:
    """The rollout with rewards r; terminals and truncations cleared unless episodic."""
    if episodic:
        return batch.replace(rewards=r)
    none = jnp.zeros_like(batch.terminals)
    return batch.replace(rewards=r, terminals=none, truncations=none)


def return_cuts(episodic: bool, batch: Rollout) -> jax.Array:
    """Where the intrinsic return is cut [T, N]: never, unless episodic."""
    return (batch.terminals | batch.truncations) if episodic else jnp.zeros_like(batch.terminals)


def intrinsic_batch(
    rewards_fn: Callable,
    episodic: bool,
    norm: str,
    forward_params: Any,
    stats: RewardStats,
    batch: Rollout,
) -> tuple[Rollout, dict[str, jax.Array]]:
    """The rollout with intrinsic rewards under the current forward model, normalised with
    `stats` as they are (not updated), terminals and truncations cleared unless
    intrinsic_episodic (what the task-agnostic Fisher learns from)."""
    r, metrics = rewards_fn(forward_params, batch)
    r = reward_norm.normalise(stats, r, norm=norm)
    return with_intrinsic_rewards(episodic, batch, r), metrics


def update(
    loss_fn: Callable,
    a2c: A2CSteps,
    tx,
    ex: Explore,
    gamma: float,
    active: TrainState,
    forward: TrainState,
    stats: RewardStats,
    kb_params: Any,
    batch: Rollout,
    *,
    laterals: bool,
):
    """Rewards from the forward model before its step, the statistics updated with them and the
    rewards normalised, then one A2C step and one forward step -> (active, forward, stats,
    metrics)."""
    norm, episodic = ex.reward_norm, ex.episodic
    (loss, (per_sample, valid, phi_t)), grads = jax.value_and_grad(loss_fn, has_aux=True)(
        forward.params, batch
    )
    if ex.forward_target == "frozen":
        grads = jax.tree_util.tree_map_with_path(
            lambda path, g: jnp.zeros_like(g) if "encoder" in jax.tree_util.keystr(path) else g,
            grads,
        )
    r, metrics = rewards_and_metrics(ex.eps, per_sample, valid, phi_t, batch.actions.shape)
    stats = reward_norm.update(stats, r, return_cuts(episodic, batch), norm=norm, gamma=gamma)
    r_learned = reward_norm.normalise(stats, r, norm=norm)
    active, a2c_metrics = a2c.update(
        active, kb_params, with_intrinsic_rewards(episodic, batch, r_learned), laterals=laterals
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
