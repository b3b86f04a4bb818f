"""The active column's A2C: the step itself (`a2c_step`), the action choice, and `make_a2c_steps`,
which jits acting, values, advantages and the two updates (P&C / TAPD's, Online EWC's) once.

`laterals` is a static (Python bool) argument: switching laterals on compiles a second version
once, never one per call. `kb_params` is the KB the active column reads through its laterals;
None where laterals are off.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import optax

from tapd_jax.core import hparams
from tapd_jax.core.batch import Rollout
from tapd_jax.core.losses import a2c_loss, ewc_penalty, nstep_returns
from tapd_jax.core.networks import Column, column_forward
from tapd_jax.core.state import TrainState, make_optimizer


@dataclasses.dataclass(frozen=True)
class A2CSteps:
    """The jitted functions of the active column for one network architecture and its
    hyperparameters."""

    act: Callable[..., tuple[jax.Array, jax.Array, jax.Array]]
    # act with laterals, + KB activations
    act_keeping_kb: Callable[..., tuple[jax.Array, jax.Array, jax.Array, Any]]
    value: Callable[..., jax.Array]
    advantages: Callable[..., jax.Array]
    update: Callable[..., tuple[TrainState, dict[str, jax.Array]]]
    # the Online EWC baseline's step
    update_ewc: Callable[..., tuple[TrainState, dict[str, jax.Array]]]


def a2c_step(
    forward: Callable,
    state: TrainState,
    batch: Rollout,
    tx,
    loss: hparams.A2C,
    penalty: Callable | None = None,
):
    """One A2C step (un-jitted, to compose): `forward(params, obs) -> (logits, values)` is the
    network being trained; `penalty(params)` an extra loss term (online EWC).
    -> (state, metrics)."""
    steps, envs = batch.actions.shape

    def loss_fn(params):
        logits, values = forward(params, batch.flat_obs())
        values = values.reshape(steps + 1, envs)
        returns = rollout_returns(batch, jax.lax.stop_gradient(values[-1]), loss.gamma)
        total, metrics = a2c_loss(
            logits[: steps * envs],
            values[:-1].reshape(-1),
            batch.actions.reshape(-1),
            returns.reshape(-1),
            value_coef=loss.value_coef,
            entropy_coef=loss.entropy_coef,
        )
        if penalty is not None:
            extra = penalty(params)
            total = total + extra
            metrics = {**metrics, "loss": total, "ewc": extra}
        return total, metrics

    grads, metrics = jax.grad(loss_fn, has_aux=True)(state.params)
    metrics["grad_norm"] = optax.global_norm(grads)
    state = state.apply_gradients(grads, tx)
    metrics["param_norm"] = optax.global_norm(state.params)  # non-finite iff a parameter is
    return state, metrics


def rollout_returns(batch: Rollout, bootstrap_value: jax.Array, gamma: float) -> jax.Array:
    """The rollout's n-step returns [T, N], bootstrapped from V(obs[T]) = bootstrap_value [N]."""
    return nstep_returns(
        batch.rewards,
        batch.terminals,
        batch.truncations,
        batch.truncation_values,
        bootstrap_value,
        gamma=gamma,
    )


def make_a2c_steps(column: Column, hp: hparams.Hyperparams) -> A2CSteps:
    """The functions below, each bound to `column` (and the A2C loss and optimiser of `hp`) and
    jitted here, once: every call of a returned step runs the same compiled program."""
    tx, loss = make_optimizer(hp.optimiser), hp.a2c
    return A2CSteps(
        act=jax.jit(partial(act, column), static_argnames=("laterals", "greedy")),
        act_keeping_kb=jax.jit(partial(act_keeping_kb, column)),
        value=jax.jit(partial(value, column), static_argnames=("laterals",)),
        advantages=jax.jit(partial(advantages, column, loss.gamma), static_argnames=("laterals",)),
        update=jax.jit(partial(update, column, tx, loss), static_argnames=("laterals",)),
        update_ewc=jax.jit(partial(update_ewc, column, tx, loss)),
    )


def choose_action(logits: jax.Array, key: jax.Array, greedy: bool) -> tuple[jax.Array, jax.Array]:
    """Actions [N] int32 from logits [N, A]: sampled, or argmax when greedy.
    -> (actions, next key)."""
    key, sub = jax.random.split(key)
    actions = jnp.argmax(logits, -1) if greedy else jax.random.categorical(sub, logits)
    return actions.astype(jnp.int32), key


def act(
    column: Column,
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
    actions, key = choose_action(logits, key, greedy)
    return actions, values, key


def act_keeping_kb(column: Column, params: Any, kb_params: Any, obs: jax.Array, key: jax.Array):
    """`act` with laterals, also returning the KB's activations on obs (for
    `Rollout.kb_activations`)."""
    kb_acts = column.apply(kb_params, obs)[2]
    logits, values, _ = column.apply(params, obs, [kb_acts])
    actions, key = choose_action(logits, key, False)
    return actions, values, key, kb_acts


def value(column: Column, params: Any, kb_params: Any, obs: jax.Array, *, laterals: bool):
    """Values [N] of obs."""
    return column_forward(column, params, kb_params, obs, laterals)[1]


def advantages(
    column: Column, gamma: float, params: Any, kb_params: Any, batch: Rollout, *, laterals: bool
) -> jax.Array:
    """n-step advantages R_t - V(s_t) [T, N] of a rollout under these parameters."""
    steps, envs = batch.actions.shape
    values = column_forward(column, params, kb_params, batch.flat_obs(), laterals)[1]
    values = values.reshape(steps + 1, envs)
    return rollout_returns(batch, values[-1], gamma) - values[:-1]


def forward_reading_kb(
    column: Column, params: Any, kb_params: Any, obs: jax.Array, batch: Rollout, laterals: bool
):
    """(logits, values) of the active column on obs [(T + 1) N, ...], reusing the KB activations
    the rollout kept while acting where it has them."""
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


def update(
    column: Column,
    tx,
    loss: hparams.A2C,
    state: TrainState,
    kb_params: Any,
    batch: Rollout,
    *,
    laterals: bool,
):
    """One A2C step on a rollout; the KB is read (under stop_gradient) but never moved."""
    return a2c_step(
        lambda params, obs: forward_reading_kb(column, params, kb_params, obs, batch, laterals),
        state,
        batch,
        tx,
        loss,
    )


def update_ewc(
    column: Column,
    tx,
    loss: hparams.A2C,
    state: TrainState,
    batch: Rollout,
    fisher: Any,
    anchor: Any,
    ewc_lambda: jax.Array,
):
    """Online EWC (the baseline): A2C of one plain column (no laterals) plus
    (lambda/2) sum F (theta - theta*)^2."""

    def forward(params, obs):
        return column.apply(params, obs)[:2]

    def penalty(params):
        return ewc_penalty(params, anchor, fisher, ewc_lambda=ewc_lambda)

    return a2c_step(forward, state, batch, tx, loss, penalty)
