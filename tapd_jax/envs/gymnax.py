"""JAX-native MinAtar: gymnax's ports, vmapped over the envs, for rollouts under `lax.scan`.

Which games: those whose `Game` record names a gymnax port (`gymnax_id`, envs/games.py), their
trajectories identical to the reference implementation's for the same actions (checked step by
step: docs/fidelity.md, MinAtar) and faster in the training loop than the reference stepped from the
host (docs/benchmarks.md, MinAtar sources); the others step on the host (`envs.minatar`). Made to
match the reference: the full 6 actions, sticky actions at `sticky_action_prob`, no time limit but
`max_episode_steps` (a truncation), a game's own timer (`own_timer`: Freeway's 2500 steps) a
terminal; observations as the host path gives them, bool [N, 10, 10, 10] channels first, padded
with zeros.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from tapd_jax.envs.games import GAMES, MINATAR_CHANNELS, MINATAR_SPEC, game, is_jax_native
from tapd_jax.envs.minatar import rendering_imports_held_back


@struct.dataclass
class EnvState:
    inner: Any  # the vmapped gymnax states (with the sticky-action wrapper's last action)
    key: jax.Array
    score: jax.Array  # [N] raw score of the running episode
    length: jax.Array  # [N] its length in agent steps


@struct.dataclass
class StepOut:
    obs: jax.Array  # [N, C, 10, 10] bool, a new game's first frame where an episode ended
    reward: jax.Array  # [N] float32 raw reward
    terminal: jax.Array  # [N] bool
    truncated: jax.Array  # [N] bool: cut by max_episode_steps, bootstrap from final_obs
    final_obs: jax.Array  # [N, C, 10, 10] the last frame of the episode that ended (else the frame)
    ended: jax.Array  # [N] bool: a real episode ended here
    score: jax.Array  # [N] its raw score where ended
    length: jax.Array  # [N] its length where ended


@dataclasses.dataclass(frozen=True)
class JaxMinAtar:
    """`num_envs` games of one task; `reset(seed)` and `step(state, actions)` are pure and
    jittable."""

    task: str
    num_envs: int
    sticky_action_prob: float
    max_episode_steps: int

    def __post_init__(self):
        if not is_jax_native(self.task):
            native = ", ".join(name for name in GAMES if is_jax_native(name))
            raise ValueError(f"{self.task} has no JAX-native source here (those are {native})")

    @property
    def spec(self):
        return MINATAR_SPEC

    def _env(self):
        with rendering_imports_held_back():  # a host-only run never imports gymnax (slow)
            import gymnax
            from gymnax.wrappers.purerl import StickyActionWrapper

        record = game(self.task)
        env, params = gymnax.make(record.gymnax_id, use_minimal_action_set=False)
        steps = min(self.max_episode_steps, record.own_timer or self.max_episode_steps)
        return StickyActionWrapper(env, self.sticky_action_prob), params.replace(
            max_steps_in_episode=steps
        )

    @staticmethod
    def _frames(obs: jax.Array) -> jax.Array:
        """gymnax's float [N, 10, 10, C] -> bool [N, 10, 10, 10] channels first, channels in
        place."""
        x = jnp.moveaxis(obs > 0.5, -1, 1)
        return jnp.pad(x, ((0, 0), (0, MINATAR_CHANNELS - x.shape[1]), (0, 0), (0, 0)))

    def reset(self, seed: int) -> tuple[EnvState, jax.Array]:
        env, params = self._env()
        key, sub = jax.random.split(jax.random.PRNGKey(seed))
        obs, inner = jax.vmap(env.reset, in_axes=(0, None))(
            jax.random.split(sub, self.num_envs), params
        )
        # strongly typed, as step returns them: a weakly typed leaf (gymnax's resets make one) would
        # give the rollout a second signature, so its second call would compile it again
        inner = jax.tree.map(
            lambda x: jax.lax.convert_element_type(x, x.dtype) if hasattr(x, "dtype") else x, inner
        )
        zeros = jnp.zeros(self.num_envs)
        return EnvState(inner, key, zeros, zeros.astype(jnp.int32)), self._frames(obs)

    def step(self, state: EnvState, actions: jax.Array) -> tuple[EnvState, StepOut]:
        env, params = self._env()
        key, sub = jax.random.split(state.key)
        obs, inner, reward, terminated, truncated, info = jax.vmap(
            env.step, in_axes=(0, 0, 0, None)
        )(jax.random.split(sub, self.num_envs), state.inner, actions, params)
        timer = game(self.task).own_timer
        if timer is not None and self.max_episode_steps >= timer:
            # the game's own end: a terminal, as the reference has it
            terminated, truncated = terminated | truncated, jnp.zeros_like(truncated)
        truncated = truncated & ~terminated
        ended = terminated | truncated
        reward = reward.astype(jnp.float32)
        score, length = state.score + reward, state.length + 1
        out = StepOut(
            self._frames(obs),
            reward,
            terminated,
            truncated,
            self._frames(info["final_observation"]),
            ended,
            score,
            length,
        )
        keep = ~ended
        return EnvState(inner, key, jnp.where(keep, score, 0.0), jnp.where(keep, length, 0)), out
