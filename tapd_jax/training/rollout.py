"""Rollouts: the `Rollout` type, and the collectors that step envs with a learner's act.

Two collectors, one interface: `HostCollector` steps Python vector envs (ALE, the reference
MinAtar, gymnasium) from the host; `DeviceCollector` runs a whole rollout of JAX-native envs
(`envs.gymnax`) as one jitted `lax.scan` (`rollout_scan`), the learner's act inside it, and
`training.chunks` fuses that scan with updates. `make_collector` picks.

The host owns the envs; the device acts. `collect(act, value, carry)` runs `num_steps` steps of
`act(carry, obs) -> (actions, carry, extras)` (extras: the KB activations a learner keeps, or
None) and returns the new carry, a `Rollout` and the real
episodes that ended. Every rollout is built in new numpy arrays, so the caller may keep it (or
hand it to an update that is still running) while the next one is collected. Observations go to
`act` as the env gives them (uint8 frames for Atari); scaling happens inside the jitted network.
"""

from __future__ import annotations

import dataclasses
import functools
import pickle
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from tapd_jax.core.batch import Rollout
from tapd_jax.envs.games import is_jax_native
from tapd_jax.envs.gymnax import EnvState, JaxMinAtar
from tapd_jax.experiment.config import Config
from tapd_jax.training.settings import make_env, make_jax_env


@dataclasses.dataclass
class Episode:
    score: float  # raw game score of a real episode (all lives)
    length: int  # agent steps


# act(carry, obs [N, ...]) -> (actions [N], carry, extras); value(carry, obs) -> values [N], or None
Act = Callable[[Any, np.ndarray], tuple[jax.Array, Any, Any]]
Value = Callable[[Any, np.ndarray], jax.Array] | None


class HostCollector:
    """Steps one vector env (`MetaEnv`) across rollouts, keeping its current observation between
    them. Its state (`snapshot`: the envs' and the current observation) goes into a mid-phase
    checkpoint where the envs can be read out (all but Atari), and a collector made from it goes
    on exactly where that one was."""

    def __init__(
        self,
        env,
        num_steps: int,
        *,
        clip_rewards: bool = True,
        snapshot: HostEnvSnapshot | None = None,
    ):
        self.env, self.num_steps, self.clip_rewards = env, num_steps, clip_rewards
        if snapshot is None:
            self._current = env.reset()
        else:
            envs, self._current = pickle.loads(snapshot.blob.tobytes())
            env.restore(envs)

    def snapshot(self) -> HostEnvSnapshot | None:
        """The envs and the current observation, or None where the envs cannot be saved."""
        if not self.env.can_snapshot:
            return None
        blob = pickle.dumps((self.env.snapshot(), self._current), protocol=5)
        return HostEnvSnapshot(np.frombuffer(blob, np.uint8).copy())

    def close(self) -> None:
        self.env.close()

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
            episodes.extend(
                Episode(s, k) for s, k in zip(out.episode_scores, out.episode_lengths, strict=True)
            )
            self._current = out.obs
        obs[-1] = self._current
        stacked = (
            None if extras[0] is None else jax.tree.map(lambda *xs: jnp.stack(xs), *extras)
        )  # stays on the device
        batch = Rollout(
            obs=obs,
            actions=actions,
            rewards=rewards,
            terminals=terminals,
            truncations=truncations,
            truncation_values=truncation_values,
            resets=resets,
            kb_activations=stacked,
        )
        return carry, batch, episodes


class DeviceCollector:
    """Rollouts of a JAX-native vector env, each one jitted `lax.scan` of `act` and the env step.
    Gives what `HostCollector` gives for the same policy. The compiled rollout is shared by every
    phase with the same env, rollout length and act (`_rollout_fn`), so a phase compiles nothing
    new. Its state (`snapshot`: the envs' state and current frames) goes into a mid-phase
    checkpoint, and a collector made from it goes on exactly where that one was."""

    def __init__(
        self,
        env: JaxMinAtar,
        seed: int,
        num_steps: int,
        *,
        clip_rewards: bool = True,
        snapshot: EnvSnapshot | None = None,
    ):
        self.env, self.num_steps, self.clip_rewards = env, num_steps, clip_rewards
        if snapshot is None:
            self.state, self.obs = _reset_fn(env)(seed)
        else:
            self.state, self.obs = snapshot.state, snapshot.obs

    def collect(self, act: Act, value: Value, carry: Any) -> tuple[Any, Rollout, list[Episode]]:
        fn = _rollout_fn(self.env, self.num_steps, self.clip_rewards, act, value)
        carry, self.state, self.obs, batch, ended = fn(carry, self.state, self.obs)
        return carry, batch, episodes_of(*jax.device_get(ended))

    def snapshot(self) -> EnvSnapshot:
        return EnvSnapshot(self.state, self.obs)

    def close(self) -> None:
        pass


@struct.dataclass
class EnvSnapshot:
    """A JAX-native vector env between two rollouts: what a collector needs to go on exactly."""

    state: EnvState
    obs: jax.Array


@struct.dataclass
class HostEnvSnapshot:
    """Host envs between two rollouts, as the bytes of a pickle (`HostCollector.snapshot`): a
    checkpoint keeps them as an array of uint8, its length in the checkpoint's meta."""

    blob: np.ndarray  # [num bytes] uint8


# what a collector of either kind saves into a checkpoint inside a phase
Snapshot = EnvSnapshot | HostEnvSnapshot


def snapshot_target(cfg: Config, task: str, host_bytes: int | None = None) -> Snapshot:
    """A snapshot of the shapes and dtypes a run's collector on `task` holds (a restore target):
    a JAX-native one's, or with `host_bytes` a host one's of that many bytes."""
    if host_bytes is not None:
        return HostEnvSnapshot(np.zeros(host_bytes, np.uint8))
    state, obs = _reset_fn(make_jax_env(cfg, task))(0)
    return EnvSnapshot(state, obs)


def episodes_of(ended: np.ndarray, scores: np.ndarray, lengths: np.ndarray) -> list[Episode]:
    """The episodes that ended in one rollout ([T, N] each), time-major as the host lists them."""
    t, i = np.nonzero(np.asarray(ended))
    return [Episode(float(scores[a, b]), int(lengths[a, b])) for a, b in zip(t, i, strict=True)]


@functools.cache
def _reset_fn(env: JaxMinAtar):
    return jax.jit(env.reset)


def rollout_scan(
    env: JaxMinAtar, num_steps: int, clip_rewards: bool, act: Act, value: Value, carry, state, obs
):
    """One rollout of `num_steps` steps of every env, the learner's act inside a `lax.scan`
    (un-jitted, to compose) -> (carry, env state, obs, Rollout, (ended, scores, lengths) [T, N])."""

    def step(c, _):
        carry, state, obs = c
        actions, carry, extras = act(carry, obs)
        state, out = env.step(state, actions)
        zeros = jnp.zeros(out.reward.shape, jnp.float32)
        if value is None:
            bootstrap = zeros
        else:  # V of the final frame where an episode was cut, computed only when one was
            bootstrap = jax.lax.cond(
                out.truncated.any(),
                lambda: jnp.where(out.truncated, value(carry, out.final_obs), 0.0),
                lambda: zeros,
            )
        reward = jnp.sign(out.reward) if clip_rewards else out.reward
        ys = (
            obs,
            actions.astype(jnp.int32),
            reward,
            out.terminal,
            out.truncated,
            bootstrap,
            out.ended,
            extras,
            (out.ended, out.score, out.length),
        )
        return (carry, state, out.obs), ys

    (carry, state, last), ys = jax.lax.scan(step, (carry, state, obs), None, length=num_steps)
    frames, actions, rewards, terminals, truncations, bootstrap, resets, extras, episodes = ys
    batch = Rollout(
        obs=jnp.concatenate([frames, last[None]]),
        actions=actions,
        rewards=rewards,
        terminals=terminals,
        truncations=truncations,
        truncation_values=bootstrap,
        resets=resets,
        kb_activations=extras,
    )
    return carry, state, last, batch, episodes


@functools.cache
def _rollout_fn(env: JaxMinAtar, num_steps: int, clip_rewards: bool, act: Act, value: Value):
    """The jitted rollout:
    `(carry, env state, obs) -> (carry, env state, obs, Rollout, (ended, scores, lengths))`."""
    return jax.jit(functools.partial(rollout_scan, env, num_steps, clip_rewards, act, value))


def make_collector(
    cfg: Config, task: str, seed: int, snapshot: Snapshot | None = None
) -> HostCollector | DeviceCollector:
    """The device collector for JAX-native tasks when cfg.minatar_source allows, else the host one,
    going on from `snapshot` (of the same kind) where one is given."""
    device = is_jax_native(task) and cfg.minatar_source == "auto"
    if snapshot is not None and isinstance(snapshot, EnvSnapshot) != device:
        where = "on the device" if device else "on the host"
        raise ValueError(f"{task} steps {where} here: the snapshot is of the other kind of envs")
    if device:
        return DeviceCollector(
            make_jax_env(cfg, task),
            seed,
            cfg.num_steps,
            clip_rewards=cfg.clip_rewards,
            snapshot=snapshot,
        )
    return HostCollector(
        make_env(cfg, task, seed), cfg.num_steps, clip_rewards=cfg.clip_rewards, snapshot=snapshot
    )
