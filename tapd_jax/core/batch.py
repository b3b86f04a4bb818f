"""The batch every update step takes: one rollout of T steps of N envs, time-major."""

from __future__ import annotations

from typing import Any

import jax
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

    def flat_obs(self) -> jax.Array:
        """obs as one batch [(T + 1) N, ...], time-major: the bootstrap observations last."""
        steps, envs = self.actions.shape
        return self.obs.reshape((steps + 1) * envs, *self.obs.shape[2:])
