"""Jitted act and update steps. Each update is `update(state, ..., batch) -> (state, metrics)`.

`laterals` is a static (Python bool) argument: switching laterals on compiles a second version
once, never one per call.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from tapd_jax.losses import a2c_loss, distill_kl, ewc_penalty, nstep_returns
from tapd_jax.networks import Column, column_forward
from tapd_jax.state import TrainState, make_optimizer


@struct.dataclass
class Rollout:
    """One rollout of T steps of N envs, time-major."""

    obs: jax.Array  # [T + 1, N, ...] observations, the last one to bootstrap from
    actions: jax.Array  # [T, N] int32 agent actions
    rewards: jax.Array  # [T, N] float32 rewards as the learner sees them (clipped)
    terminals: jax.Array  # [T, N] bool training terminals
    truncations: jax.Array  # [T, N] bool time-limit truncations
    truncation_values: jax.Array  # [T, N] value of the final observation where truncated, else 0


@dataclasses.dataclass(frozen=True)
class A2CSteps:
    """The jitted functions of the active column for one network architecture and config."""

    act: Callable[..., tuple[jax.Array, jax.Array, jax.Array]]
    value: Callable[..., jax.Array]
    advantages: Callable[..., jax.Array]
    update: Callable[..., tuple[TrainState, dict[str, jax.Array]]]


def make_a2c_steps(column: Column, cfg) -> A2CSteps:
    gamma, value_coef, entropy_coef = cfg.gamma, cfg.value_loss_coef, cfg.entropy_coef
    tx = make_optimizer(cfg)

    @partial(jax.jit, static_argnames=("laterals", "greedy"))
    def act(params: Any, kb_params: Any, obs: jax.Array, key: jax.Array, *, laterals: bool, greedy: bool = False):
        """Actions [N] (sampled, or argmax when greedy) and values [N]; returns the next key."""
        logits, values, _ = column_forward(column, params, kb_params, obs, laterals)
        key, sub = jax.random.split(key)
        actions = jnp.argmax(logits, -1) if greedy else jax.random.categorical(sub, logits)
        return actions.astype(jnp.int32), values, key

    @partial(jax.jit, static_argnames=("laterals",))
    def value(params: Any, kb_params: Any, obs: jax.Array, *, laterals: bool) -> jax.Array:
        return column_forward(column, params, kb_params, obs, laterals)[1]

    @partial(jax.jit, static_argnames=("laterals",))
    def advantages(params: Any, kb_params: Any, batch: Rollout, *, laterals: bool) -> jax.Array:
        """n-step advantages R_t - V(s_t) [T, N] of a rollout under these parameters."""
        steps, envs = batch.actions.shape
        obs = batch.obs.reshape((steps + 1) * envs, *batch.obs.shape[2:])
        values = column_forward(column, params, kb_params, obs, laterals)[1].reshape(steps + 1, envs)
        returns = nstep_returns(
            batch.rewards, batch.terminals, batch.truncations, batch.truncation_values, values[-1], gamma=gamma
        )
        return returns - values[:-1]

    @partial(jax.jit, static_argnames=("laterals",))
    def update(state: TrainState, kb_params: Any, batch: Rollout, *, laterals: bool):
        """One A2C step on a rollout; the KB is read (under stop_gradient) but never moved."""
        steps, envs = batch.actions.shape

        def loss_fn(params):
            obs = batch.obs.reshape((steps + 1) * envs, *batch.obs.shape[2:])
            logits, values, _ = column_forward(column, params, kb_params, obs, laterals)
            values = values.reshape(steps + 1, envs)
            returns = nstep_returns(
                batch.rewards,
                batch.terminals,
                batch.truncations,
                batch.truncation_values,
                jax.lax.stop_gradient(values[-1]),
                gamma=gamma,
            )
            return a2c_loss(
                logits[: steps * envs],
                values[:-1].reshape(-1),
                batch.actions.reshape(-1),
                returns.reshape(-1),
                value_coef=value_coef,
                entropy_coef=entropy_coef,
            )

        grads, metrics = jax.grad(loss_fn, has_aux=True)(state.params)
        metrics["grad_norm"] = optax.global_norm(grads)
        return state.apply_gradients(grads, tx), metrics

    return A2CSteps(act=act, value=value, advantages=advantages, update=update)


def make_distill_step(column: Column, cfg):
    """Jitted compress step on the KB: KL(pi_active || pi_kb) + c (V_kb - V_active)^2 + EWC.

    `update(kb, active_params, teacher_kb_params, obs, fisher, anchor, ewc_lambda, *, laterals)`.
    The teacher is the active column reading `teacher_kb_params` (the KB as it was when the
    compress began) through its laterals, so it is a fixed policy; nothing here moves it.
    `ewc_lambda` is a traced scalar (0 switches the penalty off without a recompile).
    """
    temperature, value_coef = cfg.distill_temperature, cfg.distill_value_coef
    tx = make_optimizer(cfg)

    @partial(jax.jit, static_argnames=("laterals",))
    def update(kb: TrainState, active_params, teacher_kb_params, obs, fisher, anchor, ewc_lambda, *, laterals: bool):
        teacher_logits, teacher_values, _ = column_forward(column, active_params, teacher_kb_params, obs, laterals)

        def loss_fn(params):
            logits, values, _ = column.apply(params, obs)
            kl = distill_kl(teacher_logits, logits, temperature=temperature)
            value_loss = jnp.mean((values - jax.lax.stop_gradient(teacher_values)) ** 2)
            ewc = ewc_penalty(params, anchor, fisher, ewc_lambda=ewc_lambda)
            loss = kl + value_coef * value_loss + ewc
            return loss, {"loss": loss, "kl": kl, "value_loss": value_loss, "ewc": ewc}

        grads, metrics = jax.grad(loss_fn, has_aux=True)(kb.params)
        metrics["grad_norm"] = optax.global_norm(grads)
        return kb.apply_gradients(grads, tx), metrics

    return update
