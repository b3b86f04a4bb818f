"""The config `bin/bench` measures, shared by the benchmark and the fused reference it is timed
against: the paper's for an Atari game, MinAtar scale for a MinAtar game."""

from __future__ import annotations

from tapd_jax.envs.games import ATARI_GAMES
from tapd_jax.experiment.config import Config


def bench_config(game: str) -> Config:
    """The paper's config for an Atari game; for a MinAtar game its shape at MinAtar scale: 64 envs
    x 5 steps, sticky actions 0.1 (the rest the paper's)."""
    if game in ATARI_GAMES:
        return Config()
    return Config(
        tasks=(game,), agnostic_tasks=(game,), num_processes=64, num_steps=5, sticky_action_prob=0.1
    )
