"""Rollouts: the `Rollout` type, and the host collector that steps a vector env with a learner's act.

The host owns the envs; the device acts. `collect(act, value, carry)` runs `num_steps` steps of
`act(carry, obs) -> (actions, carry, extras)` (extras: the KB activations a learner keeps, or
None) and returns the new carry, a `Rollout` and the real
episodes that ended. Every rollout is built in new numpy arrays, so the caller may keep it (or
hand it to an update that is still running) while the next one is collected. Observations go to
`act` as the env gives them (uint8 frames for Atari); scaling happens inside the jitted network.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct


@struct.dataclass
class Rollout:
    """One rollout of T steps of N envs, time-major."""

    obs: jax.Array  # [T + 1, N, ...] observations, the last one to bootstrap from
    actions: jax.Array  # [T, N] int32 agent actions
    rewards: jax.Array  # [T, N] float32 rewards as the learner sees them (clipped)
    terminals: jax.Array  # [T, N] bool training terminals
    truncations: jax.Array  # [T, N] bool time-limit truncations
    truncation_values: jax.Array  # [T, N] value of the final observation where truncated, else 0
    resets: jax.Array  # [T, N] bool: a real episode ended here, so obs[t + 1] starts a new game
    # the extras `act` returned, stacked over time: the frozen KB's activations on obs[:T]
    # ([T, N, ...] per layer) when the active column reads the KB, so the update need not compute
    # them again; None when act returns none
    kb_activations: Any = None


@dataclasses.dataclass
class Episode:
    score: float  # raw game score of a real episode (all lives)
    length: int  # agent steps


# act(carry, obs [N, ...]) -> (actions [N], carry, extras); value(carry, obs) -> values [N], or None
Act = Callable[[Any, np.ndarray], tuple[jax.Array, Any, Any]]
Value = Callable[[Any, np.ndarray], jax.Array] | None


class HostCollector:
    """Steps one vector env (`MetaEnv`) across rollouts, keeping its current observation between them."""

    def __init__(self, env, num_steps: int, *, clip_rewards: bool = True):
        self.env, self.num_steps, self.clip_rewards = env, num_steps, clip_rewards
        self._current = env.reset()

    def collect(self, act: Act, value: Value, carry: Any) -> tuple[Any, Rollout, list[Episode]]:
        """One rollout. `value` gives V(final observation) of truncated episodes (None: zeros, for
        learners that use no returns)."""
        env, steps, n = self.env, self.num_steps, self.env.num_envs
        obs = np.empty((steps + 1, n, *env.spec.obs_shape), env.spec.obs_dtype)
        actions = np.empty((steps, n), np.int32)
        rewards = np.empty((steps, n), np.float32)
        terminals, truncations, resets = (np.zeros((steps, n), bool) for _ in range(3))
        truncation_values = np.zeros((steps, n), np.float32)
        episodes: list[Episode] = []
        extras = []
        for t in range(steps):
            obs[t] = self._current
            a, carry, extra = act(carry, self._current)
            extras.append(extra)
            actions[t] = np.asarray(a)
            out = env.step(actions[t])
            rewards[t] = np.sign(out.reward) if self.clip_rewards else out.reward
            terminals[t], truncations[t] = out.terminal, out.truncated
            resets[t, out.episode_envs] = True
            if out.truncated.any() and value is not None:
                idx = np.flatnonzero(out.truncated)
                truncation_values[t, idx] = np.asarray(value(carry, out.final_obs))[idx]
            episodes.extend(Episode(s, k) for s, k in zip(out.episode_scores, out.episode_lengths, strict=True))
            self._current = out.obs
        obs[-1] = self._current
        stacked = None if extras[0] is None else jax.tree.map(lambda *xs: jnp.stack(xs), *extras)  # stays on the device
        batch = Rollout(obs=obs, actions=actions, rewards=rewards, terminals=terminals, truncations=truncations,
                        truncation_values=truncation_values, resets=resets, kb_activations=stacked)
        return carry, batch, episodes
