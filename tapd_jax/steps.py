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

from tapd_jax.losses import a2c_loss, nstep_returns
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

    return A2CSteps(act=act, value=value, update=update)
