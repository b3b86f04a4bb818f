"""JAX-native MinAtar: gymnax's ports, vmapped over the envs, for rollouts under `lax.scan`.

Which games (docs/fidelity.md, MinAtar; the speeds in docs/benchmarks.md, MinAtar sources):
Breakout, SpaceInvaders and Freeway step here, their trajectories being identical to the reference
implementation's for the same actions (checked step by step), and faster in the training loop than
the reference stepped from the host; Asterix (gymnax's spawn sampling can overwrite an entity when
7 of 8 rows are full) and Seaquest (100-row entity buffers, slower than the reference on the host)
stay on the host path (`envs.minatar.MinAtarVector`). Made to match the reference: the full 6
actions, sticky actions at `sticky_action_prob`, no time limit but `max_episode_steps`
(a truncation), Freeway's 2500-step timer a terminal; observations as the host path gives them,
bool [N, 10, 10, 10] channels first, padded with zeros.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from tapd_jax.envs.games import MINATAR_CHANNELS, MINATAR_SPEC
from tapd_jax.envs.minatar import rendering_imports_held_back

GYMNAX_IDS = {
    "MinAtar/Breakout": "Breakout-MinAtar",
    "MinAtar/SpaceInvaders": "SpaceInvaders-MinAtar",
    "MinAtar/Freeway": "Freeway-MinAtar",
}
FREEWAY_STEPS = 2500  # Freeway's own game timer (the reference ends the game there as a terminal)


def is_jax_native(task: str) -> bool:
    return task in GYMNAX_IDS


def make_jax_env(cfg, task: str, num_envs: int | None = None) -> JaxMinAtar:
    """`task`'s JAX-native vector env as a config sets it up: num_envs (default
    cfg.num_processes) games, the config's sticky actions and episode cut."""
    return JaxMinAtar(
        task, num_envs or cfg.num_processes, cfg.sticky_action_prob, cfg.max_episode_frames
    )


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
            raise ValueError(
                f"{self.task} has no JAX-native source here (those are {', '.join(GYMNAX_IDS)})"
            )

    @property
    def spec(self):
        return MINATAR_SPEC

    def _env(self):
        with rendering_imports_held_back():
            import gymnax
            from gymnax.wrappers.purerl import StickyActionWrapper

        env, params = gymnax.make(GYMNAX_IDS[self.task], use_minimal_action_set=False)
        steps = (
            min(self.max_episode_steps, FREEWAY_STEPS)
            if self.task == "MinAtar/Freeway"
            else self.max_episode_steps
        )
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
        if self.task == "MinAtar/Freeway" and self.max_episode_steps >= FREEWAY_STEPS:
            terminated, truncated = (
                terminated | truncated,
                jnp.zeros_like(truncated),
            )  # the game's own end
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
