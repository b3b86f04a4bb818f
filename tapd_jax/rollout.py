"""The host loop: steps a vector env with a jitted policy and fills numpy rollout buffers.

The host owns envs and buffers; the device only acts. Observations go to the policy as they come
from the env (uint8 frames for Atari); scaling happens inside the jitted network.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from tapd_jax.envs import MetaEnv
from tapd_jax.steps import Rollout

# policy(obs [N, ...]) -> (actions [N], values [N]) or (actions, values, KB activations on obs);
# value_fn(obs [N, ...]) -> values [N]
Policy = Callable[[np.ndarray], tuple]
ValueFn = Callable[[np.ndarray], np.ndarray]


@dataclasses.dataclass
class Episode:
    score: float  # raw game score of a real episode (all lives)
    length: int  # agent steps


class RolloutCollector:
    """Keeps the env's current observation between rollouts of `num_steps` steps."""

    def __init__(self, env: MetaEnv, num_steps: int, *, clip_rewards: bool = True):
        self.env, self.num_steps, self.clip_rewards = env, num_steps, clip_rewards
        n = env.num_envs
        self.obs = np.zeros((num_steps + 1, n, *env.spec.obs_shape), env.spec.obs_dtype)
        self.actions = np.zeros((num_steps, n), np.int32)
        self.rewards = np.zeros((num_steps, n), np.float32)
        self.terminals = np.zeros((num_steps, n), bool)
        self.truncations = np.zeros((num_steps, n), bool)
        self.truncation_values = np.zeros((num_steps, n), np.float32)
        self.resets = np.zeros((num_steps, n), bool)
        self._current = env.reset()

    def collect(self, policy: Policy, value_fn: ValueFn) -> tuple[Rollout, list[Episode]]:
        """One rollout; `value_fn` gives V(final observation) of truncated episodes."""
        episodes: list[Episode] = []
        kb_activations = []
        for t in range(self.num_steps):
            self.obs[t] = self._current
            actions, _, *kept = policy(self._current)
            kb_activations.extend(kept)
            out = self.env.step(np.asarray(actions))
            self.actions[t] = actions
            self.rewards[t] = np.sign(out.reward) if self.clip_rewards else out.reward
            self.terminals[t] = out.terminal
            self.truncations[t] = out.truncated
            self.truncation_values[t] = 0.0
            self.resets[t] = False
            self.resets[t, out.episode_envs] = True
            if out.truncated.any():
                idx = np.flatnonzero(out.truncated)
                self.truncation_values[t, idx] = np.asarray(value_fn(out.final_obs))[idx]
            episodes.extend(Episode(s, n) for s, n in zip(out.episode_scores, out.episode_lengths, strict=True))
            self._current = out.obs
        self.obs[-1] = self._current
        batch = Rollout(
            obs=self.obs,
            actions=self.actions,
            rewards=self.rewards,
            terminals=self.terminals,
            truncations=self.truncations,
            truncation_values=self.truncation_values,
            resets=self.resets,
            # stacked on the device, [T, N, ...] per layer: they never visit the host
            kb_activations=jax.tree.map(lambda *steps: jnp.stack(steps), *kb_activations) if kb_activations else None,
        )
        return batch, episodes
