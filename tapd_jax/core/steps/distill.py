"""The compress step: the KB distilled from the active column, under the EWC penalty."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import optax

from tapd_jax.core.hparams import Hyperparams
from tapd_jax.core.losses import distill_kl, ewc_penalty
from tapd_jax.core.networks import Column, column_forward
from tapd_jax.core.state import TrainState, make_optimizer


def make_distill_step(column: Column, hp: Hyperparams):
    """Jitted compress step on the KB: KL(pi_active || pi_kb) + c (V_kb - V_active)^2 + EWC.

    `update(kb, active_params, teacher_kb_params, obs, fisher, anchor, ewc_lambda, value_coef, *,
    laterals)`. Besides the losses it reports the gradient norms of the distillation and of the EWC
    term apart, the mean of the running Fisher in force, and the KB's parameter norm before and
    after the update. The teacher is the active column reading `teacher_kb_params` (the KB as it was
    when the compress began) through its laterals, so it is a fixed policy; nothing here moves it.
    `ewc_lambda` and `value_coef` (c) are traced scalars (0 switches the penalty or the value
    regression off without a recompile).
    """
    temperature = hp.distill_temperature
    tx = make_optimizer(hp.optimiser)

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
        # the two terms' pulls apart: the EWC term's gradient is lambda F (theta - theta*), the
        # distillation's (KL and value regression) the rest of the sum
        ewc_grads = jax.tree.map(
            lambda p, a, f: ewc_lambda * f * (p - a), kb.params, anchor, fisher
        )
        metrics["grad_norm_distill"] = optax.global_norm(
            jax.tree.map(jnp.subtract, grads, ewc_grads)
        )
        metrics["grad_norm_ewc"] = optax.global_norm(ewc_grads)
        leaves = jax.tree.leaves(fisher)
        metrics["fisher_mean"] = sum(jnp.sum(f) for f in leaves) / sum(f.size for f in leaves)
        metrics["param_norm_before"] = optax.global_norm(kb.params)
        kb = kb.apply_gradients(grads, tx)
        metrics["param_norm"] = optax.global_norm(kb.params)
        return kb, metrics

    return update
