"""Running statistics of the intrinsic reward, and the normalisations built on them.

r_i = log(L_forward + eps) is -2 to -8 per step: an offset that, left in, drives the explore policy
to a deterministic one within a few updates and fits the KB's value to hundreds. The options
(config `intrinsic_reward_norm`):

- none:        r as it is (the paper);
- return_std:  r / std(G), G_t = gamma G_{t-1} + r_t the running discounted intrinsic return of
               each env (Burda et al. 2018, RND's reward filter); scales, keeps the offset's sign;
- standardise: (r - mean(r)) / std(r) over every reward seen: unit scale, and no offset while the
               reward is stationary; it is not: the forward model learns, r falls (about -0.4 to
               -3.6 over a 40k-step MinAtar explore), the running mean lags behind and leaves an
               offset of about -0.8 std, enough to collapse the policy again (docs/notebook.md);
- batch_centre: (r - mean of the rollout's r) / std, the std a running one of those centred
               rewards: no offset whatever the drift (each rollout's novelty relative to its own
               mean; a constant shift of a non-episodic reward changes no policy's ranking);
- centred_return_std: (r - mean of the rollout's r) / std(G), G the running discounted return of
               those centred rewards: batch_centre's zero offset at return_std's scale (a unit
               of reward is a unit of return, not of one step's reward, so the signal does not
               outweigh the entropy bonus by an order of magnitude).

The statistics (count, mean, var of what they track; each env's G) run over the whole
task-agnostic phase, are updated with each rollout before it is normalised, and are part of the
checkpoint (`AgentState.intrinsic`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

NORMS = ("none", "return_std", "standardise", "batch_centre", "centred_return_std")
VAR_EPS = 1e-8  # under the square root: a constant stream divides by 1e-4, not by 0


@struct.dataclass
class RewardStats:
    count: jax.Array  # float32: values merged so far
    mean: jax.Array
    var: jax.Array  # population variance of the values merged
    discounted: jax.Array  # [N] each env's running discounted return G (return_std)


def init_stats(num_envs: int) -> RewardStats:
    return RewardStats(
        count=jnp.float32(0.0),
        mean=jnp.float32(0.0),
        var=jnp.float32(1.0),
        discounted=jnp.zeros((num_envs,), jnp.float32),
    )


def merge(stats: RewardStats, values: jax.Array) -> RewardStats:
    """Count, mean and variance of everything merged so far and `values` (Chan et al.'s parallel
    update)."""
    values = values.reshape(-1).astype(jnp.float32)
    n = jnp.float32(values.size)
    batch_mean = jnp.mean(values)
    batch_var = jnp.mean((values - batch_mean) ** 2)
    total = stats.count + n
    delta = batch_mean - stats.mean
    mean = stats.mean + delta * n / total
    m2 = stats.var * stats.count + batch_var * n + delta**2 * stats.count * n / total
    return stats.replace(count=total, mean=mean, var=m2 / total)


def discounted_returns(
    start: jax.Array, rewards: jax.Array, dones: jax.Array, gamma: float
) -> jax.Array:
    """G_t = r_t + gamma (1 - done_{t-1}) G_{t-1} per env, from G_{-1} = start; rewards [T, N]
    -> [T, N]."""

    def step(g, xs):
        r, done_before = xs
        g = r + gamma * jnp.where(done_before, 0.0, g)
        return g, g

    dones_before = jnp.concatenate([jnp.zeros_like(dones[:1]), dones[:-1]])
    _, out = jax.lax.scan(step, start, (rewards.astype(jnp.float32), dones_before))
    return out


def update(
    stats: RewardStats, rewards: jax.Array, dones: jax.Array, *, norm: str, gamma: float
) -> RewardStats:
    """The statistics after a rollout's rewards [T, N] (dones [T, N]: where a return is cut; all
    False for a non-episodic return). `none` tracks nothing."""
    if norm == "standardise":
        return merge(stats, rewards)
    if norm == "return_std":
        g = discounted_returns(stats.discounted, rewards, dones, gamma)
        return merge(stats, g).replace(discounted=g[-1])
    if norm == "batch_centre":
        return merge(stats, rewards - jnp.mean(rewards))
    if norm == "centred_return_std":
        g = discounted_returns(stats.discounted, rewards - jnp.mean(rewards), dones, gamma)
        return merge(stats, g).replace(discounted=g[-1])
    if norm == "none":
        return stats
    raise ValueError(f"intrinsic_reward_norm must be one of {NORMS}, got {norm!r}")


def normalise(stats: RewardStats, rewards: jax.Array, *, norm: str) -> jax.Array:
    """The rewards as the learner gets them under `norm`, with these statistics."""
    if norm == "standardise":
        return (rewards - stats.mean) / jnp.sqrt(stats.var + VAR_EPS)
    if norm == "return_std":
        return rewards / jnp.sqrt(stats.var + VAR_EPS)
    if norm in ("batch_centre", "centred_return_std"):
        return (rewards - jnp.mean(rewards)) / jnp.sqrt(stats.var + VAR_EPS)
    if norm == "none":
        return rewards
    raise ValueError(f"intrinsic_reward_norm must be one of {NORMS}, got {norm!r}")
