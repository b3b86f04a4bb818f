"""Losses as plain functions of network outputs: n-step returns, A2C, forward model.

Shapes: rollouts are time-major [T, N]; losses take flat batches [B] (B = T * N).
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp


def nstep_returns(
    rewards: jax.Array,
    terminals: jax.Array,
    truncations: jax.Array,
    truncation_values: jax.Array,
    bootstrap_value: jax.Array,
    *,
    gamma: float,
) -> jax.Array:
    """Bootstrapped n-step returns [T, N], cut at terminals, re-bootstrapped at truncations.

    R_t = r_t + gamma * (1 - terminal_t) * (truncated_t ? V(final obs_t) : R_{t+1}),
    R_T = bootstrap_value (the value of the observation after the rollout).
    """
    chex.assert_rank(
        [rewards, terminals, truncations, truncation_values, bootstrap_value], [2, 2, 2, 2, 1]
    )
    chex.assert_equal_shape([rewards, terminals, truncations, truncation_values])

    def back(next_return, xs):
        r, term, trunc, v_trunc = xs
        following = jnp.where(trunc, v_trunc, next_return)
        ret = r + gamma * jnp.where(term, 0.0, following)
        return ret, ret

    _, returns = jax.lax.scan(
        back,
        bootstrap_value.astype(jnp.float32),
        (
            rewards.astype(jnp.float32),
            terminals,
            truncations,
            truncation_values.astype(jnp.float32),
        ),
        reverse=True,
    )
    return returns


def entropy(logits: jax.Array) -> jax.Array:
    """Per-row entropy of a categorical given by logits [B, A] -> [B]."""
    logp = jax.nn.log_softmax(logits)
    return -jnp.sum(jnp.exp(logp) * logp, axis=-1)


def a2c_loss(
    logits: jax.Array,
    values: jax.Array,
    actions: jax.Array,
    returns: jax.Array,
    *,
    value_coef: float,
    entropy_coef: float,
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """-mean(sg(A) log pi(a|s)) + value_coef * mean(A^2) - entropy_coef * mean(H), A = R - V.

    logits [B, A], values [B], actions [B] int, returns [B] (treated as constants).
    """
    chex.assert_rank([logits, values, actions, returns], [2, 1, 1, 1])
    returns = jax.lax.stop_gradient(returns)
    advantages = returns - values
    logp = jnp.take_along_axis(
        jax.nn.log_softmax(logits), actions[:, None].astype(jnp.int32), axis=-1
    )[:, 0]
    policy_loss = -jnp.mean(jax.lax.stop_gradient(advantages) * logp)
    value_loss = jnp.mean(advantages**2)
    ent = jnp.mean(entropy(logits))
    loss = policy_loss + value_coef * value_loss - entropy_coef * ent
    return loss, {
        "loss": loss,
        "policy_loss": policy_loss,
        "value_loss": value_loss,
        "entropy": ent,
        "value_mean": jnp.mean(values),
        "return_mean": jnp.mean(returns),
    }


def forward_loss(phi_next: jax.Array, phi_next_pred: jax.Array) -> jax.Array:
    """L_forward per sample: ||phi(s_{t+1}) - F(phi(s_t), a_t)||_2^2, [B, 288] -> [B]."""
    chex.assert_equal_shape([phi_next, phi_next_pred])
    return jnp.sum((phi_next - phi_next_pred) ** 2, axis=-1)


def distill_kl(
    teacher_logits: jax.Array, student_logits: jax.Array, *, temperature: float = 1.0
) -> jax.Array:
    """mean over the batch of KL(pi_teacher || pi_student), both softmax(logits / temperature).

    teacher = the active column, student = the KB (paper eq. Distill: D_KL(pi_active || pi_kb)).
    [B, A], [B, A] -> scalar. The teacher is a constant.
    """
    chex.assert_equal_shape([teacher_logits, student_logits])
    log_p = jax.nn.log_softmax(jax.lax.stop_gradient(teacher_logits) / temperature)
    log_q = jax.nn.log_softmax(student_logits / temperature)
    return jnp.mean(jnp.sum(jnp.exp(log_p) * (log_p - log_q), axis=-1))


def ewc_penalty(params, anchor, fisher, *, ewc_lambda: float | jax.Array) -> jax.Array:
    """(lambda / 2) * sum_i F_i (theta_i - theta*_i)^2 over every parameter of the tree."""
    terms = jax.tree.map(
        lambda p, a, f: jnp.sum(f * (p - jax.lax.stop_gradient(a)) ** 2), params, anchor, fisher
    )
    return 0.5 * ewc_lambda * sum(jax.tree.leaves(terms))


def intrinsic_reward(l_forward: jax.Array, *, eps: float) -> jax.Array:
    """r_i = log(L_forward + eps) per sample (paper Section 4.3); a constant for the policy."""
    return jnp.log(jax.lax.stop_gradient(l_forward) + eps)
