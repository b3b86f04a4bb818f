"""Chunks: runs of rollout + update cycles, the unit the phase loop drives.

On JAX-native envs with `cfg.fused` (`rollout.DeviceCollector`), a chunk of up to `log_every`
cycles is one jitted program: a `lax.fori_loop` over the learner's rollout (a `lax.scan` of its act
and the env step) and its update, so nothing returns to Python between updates. Its per-update
metrics and episodes come back stacked, once a chunk. Elsewhere (host envs, or `fused: false`, the
reference the fused path is tested against) a chunk is one collect and one update, as the loop ran
them before. Both drivers take the learner's same pure act, value and update.

The compiled chunk takes its cycle count as an argument, so the short chunks (a phase's last, the
first after a resume) run the same program as the full ones: one compilation per learner kind and
env. Every chunk runs the full count in sequence: the result does not depend on where chunks end.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from tapd_jax.envs.gymnax import JaxMinAtar
from tapd_jax.experiment.config import Config
from tapd_jax.training.learners import Learner
from tapd_jax.training.rollout import (
    Act,
    DeviceCollector,
    Episode,
    HostCollector,
    Value,
    episodes_of,
    rollout_scan,
)


@dataclasses.dataclass
class ChunkOut:
    """What the updates of one chunk left: their metrics and the real episodes that ended."""

    metrics: dict[str, np.ndarray]  # per update [n], in order
    episodes: list[list[Episode]]  # per update, time-major as the collectors list them

    def rows(self) -> list[dict[str, float]]:
        """The metrics of each update, in order, as the numbers a training-log row holds."""
        return [
            {k: float(v[i]) for k, v in self.metrics.items()} for i in range(len(self.episodes))
        ]


def chunk_length(cfg: Config, collector: HostCollector | DeviceCollector, learner: Learner) -> int:
    """Updates a chunk holds: log_every where the collector and the learner fuse them (so every
    training-log row ends a chunk), else 1."""
    fuses = isinstance(collector, DeviceCollector) and cfg.fused and learner.fuses
    return cfg.log_every if fuses else 1


def run_chunk(
    collector: HostCollector | DeviceCollector,
    learner: Learner,
    carry: Any,
    n: int,
    length: int,
) -> tuple[Any, ChunkOut]:
    """n (<= length) cycles of rollout + update from carry -> (carry, ChunkOut)."""
    if n < 1 or n > length:
        raise ValueError(f"a chunk runs 1 to {length} updates, got {n}")
    if length == 1:
        carry, batch, episodes = collector.collect(learner.act, learner.value, carry)
        carry, metrics = learner.update(carry, batch)
        stacked = {k: np.asarray(v)[None] for k, v in jax.device_get(metrics).items()}
        return carry, ChunkOut(stacked, [episodes])
    fn = _chunk_fn(
        collector.env,
        collector.num_steps,
        collector.clip_rewards,
        learner.act,
        learner.value,
        learner.update,
        length,
    )
    carry, collector.state, collector.obs, (metrics, ended) = fn(
        carry, collector.state, collector.obs, jnp.int32(n)
    )
    metrics, ended = jax.device_get((metrics, ended))
    metrics = {k: np.asarray(v)[:n] for k, v in metrics.items()}
    return carry, ChunkOut(metrics, [episodes_of(*(e[i] for e in ended)) for i in range(n)])


@functools.cache
def _chunk_fn(
    env: JaxMinAtar,
    num_steps: int,
    clip_rewards: bool,
    act: Act,
    value: Value,
    update: Any,
    length: int,
):
    """The jitted chunk: `(carry, env state, obs, n) -> (carry, env state, obs, (metrics,
    episodes))`, metrics and (ended, scores, lengths) stacked [length, ...], rows from n on
    zeros."""
    cycle = functools.partial(_cycle, env, num_steps, clip_rewards, act, value, update)

    def chunk(carry, state, obs, n):
        shapes = jax.eval_shape(cycle, (carry, state, obs))[1]
        outs = jax.tree.map(lambda s: jnp.zeros((length, *s.shape), s.dtype), shapes)

        def body(i, c):
            inner, outs = c
            inner, ys = cycle(inner)
            return inner, jax.tree.map(lambda buf, y: buf.at[i].set(y), outs, ys)

        (carry, state, obs), outs = jax.lax.fori_loop(0, n, body, ((carry, state, obs), outs))
        return carry, state, obs, outs

    return jax.jit(chunk)


def _cycle(env, num_steps, clip_rewards, act, value, update, inner):
    """One rollout and one update: the fused loop's body over (carry, env state, obs)."""
    carry, state, obs = inner
    carry, state, obs, batch, episodes = rollout_scan(
        env, num_steps, clip_rewards, act, value, carry, state, obs
    )
    carry, metrics = update(carry, batch)
    return (carry, state, obs), (metrics, episodes)
