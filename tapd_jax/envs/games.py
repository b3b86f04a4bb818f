"""The games of the Meta-Environment: their names, the unified action map, what the networks
need to know of their observations and actions (`EnvSpec`), and the seeds of their parts."""

from __future__ import annotations

from pathlib import Path

import gymnasium
import numpy as np

from tapd_jax.core.spec import EnvSpec

ATARI_GAMES = ("Pong", "SpaceInvaders", "BeamRider", "DemonAttack", "AirRaid")
# MinAtar (Young & Tian 2019) tasks are named MinAtar/<Game>, as minatar's gymnasium namespace
# without a version
MINATAR_GAMES = tuple(
    f"MinAtar/{g}" for g in ("Breakout", "SpaceInvaders", "Freeway", "Asterix", "Seaquest")
)

# random-policy raw scores of the five MinAtar games (100 episodes each, sticky actions 0.1)
RANDOM_SCORES = Path(__file__).with_name("random_scores.json")

UNIFIED_ACTIONS = ("NOOP", "FIRE", "RIGHT", "LEFT")

# Paper Table "Action mapping": agent action i -> index into the game's minimal action set.
ACTION_MAPS: dict[str, tuple[int, ...]] = {
    "Pong": (0, 1, 2, 3),
    "SpaceInvaders": (0, 1, 2, 3),
    "BeamRider": (0, 1, 3, 4),
    "DemonAttack": (0, 1, 2, 3),
    "AirRaid": (0, 1, 2, 3),  # absent from the authors' code; the paper's table gives it
}
assert set(ACTION_MAPS) == set(ATARI_GAMES)


def is_atari(task: str) -> bool:
    return task in ATARI_GAMES


def is_minatar(task: str) -> bool:
    return task in MINATAR_GAMES


ATARI_SPEC = EnvSpec((4, 84, 84), np.dtype(np.uint8), len(UNIFIED_ACTIONS))
MINATAR_CHANNELS = 10  # the most any MinAtar game has (Seaquest)
MINATAR_SPEC = EnvSpec((MINATAR_CHANNELS, 10, 10), np.dtype(bool), 6)


def env_spec(task: str) -> EnvSpec:
    if is_atari(task):
        return ATARI_SPEC
    if is_minatar(task):
        return MINATAR_SPEC
    env = gymnasium.make(task)
    try:
        obs_space, act_space = env.observation_space, env.action_space
    finally:
        env.close()
    if not isinstance(act_space, gymnasium.spaces.Discrete):
        raise ValueError(f"task {task!r}: needs a discrete action space, has {act_space}")
    if not isinstance(obs_space, gymnasium.spaces.Box) or len(obs_space.shape) != 1:
        raise ValueError(f"task {task!r}: needs vector observations, has {obs_space}")
    return EnvSpec(tuple(obs_space.shape), np.dtype(np.float32), int(act_space.n))


def run_spec(tasks: tuple[str, ...]) -> EnvSpec:
    """The one spec every task of a run shares (one network serves them all)."""
    specs = {t: env_spec(t) for t in tasks}
    first = specs[tasks[0]]
    for t, s in specs.items():
        if s != first:
            raise ValueError(
                f"task {t!r} has observations/actions {s}, unlike {tasks[0]!r} ({first})"
            )
    return first


def derive_seed(seed: int, *path: int) -> int:
    """A 31-bit seed for one part of a run (an env of phase k, an evaluation, ...)."""
    return int(np.random.SeedSequence([seed, *path]).generate_state(1)[0] & 0x7FFFFFFF)
