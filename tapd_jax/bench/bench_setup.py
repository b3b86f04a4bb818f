"""The config `bin/bench` measures, shared by the benchmark and the fused reference it is timed
against: a config file's rollout shape and learner settings, on one game."""

from __future__ import annotations

from pathlib import Path

from tapd_jax.envs.games import is_atari
from tapd_jax.experiment.config import Config, ConfigError, load

# the config every shipped MinAtar run trains with (16 envs x 20 steps): a MinAtar game's default
MINATAR_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "minatar.yaml"


def bench_config(game: str, config: str | Path | None = None) -> Config:
    """`config`'s settings (default: the paper's for an Atari game, configs/minatar.yaml for any
    other) with `game` as its one task and its one task-agnostic game."""
    if config is None and is_atari(game):
        return Config()
    if config is None:
        config = MINATAR_CONFIG
        if not config.is_file():  # an installed wheel has no configs/
            raise ConfigError(f"no {config}: give --config FILE for {game}")
    return load(str(config), {"tasks": [game], "agnostic_tasks": [game]})
