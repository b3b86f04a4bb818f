"""The games of the Meta-Environment, in one registry: each game's `Game` record holds all the code
knows of it (its backend, action map, observation spec, sources, random score, published curve),
and every other module reads it from here. Also the seeds of a run's parts.

Adding a game: docs/usage.md, "Adding a game".
"""

from __future__ import annotations

import dataclasses

import gymnasium
import numpy as np

from tapd_jax.core.spec import EnvSpec

UNIFIED_ACTIONS = ("NOOP", "FIRE", "RIGHT", "LEFT")
ATARI_SPEC = EnvSpec((4, 84, 84), np.dtype(np.uint8), len(UNIFIED_ACTIONS))
MINATAR_CHANNELS = 10  # the most any MinAtar game has (Seaquest); every game is padded to it
# MinAtar's full action set (n, l, u, r, d, f), the same six for every game
MINATAR_SPEC = EnvSpec((MINATAR_CHANNELS, 10, 10), np.dtype(bool), 6)

ALE, MINATAR = "ale", "minatar"  # the backends


@dataclasses.dataclass(frozen=True)
class Game:
    """One game: what the envs, the networks and the reports need to know of it."""

    name: str  # the task name configs use
    backend: str  # ALE (ale-py's `ALE/<name>-v5`) or MINATAR (minatar's game, or gymnax's port)
    spec: EnvSpec  # one observation's shape and dtype, and the number of agent actions
    # agent action i -> the game's action: an index into ALE's minimal action set (the paper's
    # table "Action mapping"), MinAtar's full action set as it is
    action_map: tuple[int, ...]
    host_module: str | None = None  # MINATAR: minatar's game module (the reference, on the host)
    # MINATAR: gymnax's port, which `minatar_source: auto` steps on device (its trajectories equal
    # the reference's for the same actions: docs/fidelity.md); None: the host only
    gymnax_id: str | None = None
    own_timer: int | None = None  # the game's own end after this many steps, a terminal
    # raw score of a uniform random policy (100 episodes, sticky actions 0.1, docs/results.md,
    # Reference numbers); None: not measured
    random_score: float | None = None
    # the MinAtar paper's AC(lambda = 0.8) learning curve, (frames, score) points read off its
    # figure (../shared/anchors/MINATAR.md; one frame per agent step); empty: not read
    ac_lambda_curve: tuple[tuple[int, float], ...] = ()

    def __post_init__(self):
        if self.backend not in (ALE, MINATAR):
            raise ValueError(f"game {self.name!r}: backend {self.backend!r} is not {ALE}/{MINATAR}")
        if len(self.action_map) != self.spec.num_actions:
            raise ValueError(
                f"game {self.name!r}: {len(self.action_map)} actions in its map, "
                f"its spec has {self.spec.num_actions}"
            )
        if self.backend == MINATAR and self.host_module is None:
            raise ValueError(f"game {self.name!r}: a MinAtar game needs its host_module")


GAMES: dict[str, Game] = {}


def register(game: Game) -> Game:
    """Add `game` to the registry (a name given twice is an error)."""
    if game.name in GAMES:
        raise ValueError(f"game {game.name!r} is registered already")
    GAMES[game.name] = game
    return game


def _atari(name: str, action_map: tuple[int, ...]) -> Game:
    return register(Game(name, ALE, ATARI_SPEC, action_map))


def _minatar(name: str, **record) -> Game:
    return register(Game(f"MinAtar/{name}", MINATAR, MINATAR_SPEC, tuple(range(6)), **record))


_atari("Pong", (0, 1, 2, 3))
_atari("SpaceInvaders", (0, 1, 2, 3))
_atari("BeamRider", (0, 1, 3, 4))
_atari("DemonAttack", (0, 1, 2, 3))
_atari("AirRaid", (0, 1, 2, 3))  # absent from the authors' code; the paper's table gives it
# MinAtar (Young & Tian 2019), named MinAtar/<Game> as minatar's gymnasium namespace without a
# version. Asterix and Seaquest step on the host: gymnax's Asterix can overwrite an entity when 7
# of 8 rows are full, and its Seaquest (100-row entity buffers) is slower than the reference here.
_minatar(
    "Breakout",
    host_module="breakout",
    gymnax_id="Breakout-MinAtar",
    random_score=0.56,
    ac_lambda_curve=((200_000, 4.5), (1_000_000, 10.0), (5_000_000, 17.5)),
)
_minatar(
    "SpaceInvaders",
    host_module="space_invaders",
    gymnax_id="SpaceInvaders-MinAtar",
    random_score=2.85,
    ac_lambda_curve=((200_000, 17.5), (1_000_000, 50.0), (5_000_000, 185.0)),
)
_minatar(
    "Freeway", host_module="freeway", gymnax_id="Freeway-MinAtar", own_timer=2500, random_score=0.06
)
_minatar(
    "Asterix",
    host_module="asterix",
    random_score=0.59,
    ac_lambda_curve=((200_000, 0.5), (500_000, 0.5), (1_000_000, 0.7), (5_000_000, 19.0)),
)
_minatar(
    "Seaquest",
    host_module="seaquest",
    random_score=0.10,
    ac_lambda_curve=((200_000, 0.5), (500_000, 0.7), (1_000_000, 0.9), (5_000_000, 15.0)),
)

# the paper's five Atari games, its downstream tasks in order (the config's default `tasks`)
PAPER_TASKS = tuple(name for name, g in GAMES.items() if g.backend == ALE)


def game(task: str) -> Game | None:
    """The registered game of that name; None for any other task (a gymnasium id)."""
    return GAMES.get(task)


def games(backend: str) -> tuple[str, ...]:
    """The names of the registered games of one backend, in registration order."""
    return tuple(name for name, g in GAMES.items() if g.backend == backend)


def is_atari(task: str) -> bool:
    return (g := GAMES.get(task)) is not None and g.backend == ALE


def is_minatar(task: str) -> bool:
    return (g := GAMES.get(task)) is not None and g.backend == MINATAR


def is_jax_native(task: str) -> bool:
    """A game with a gymnax port that `minatar_source: auto` steps on device."""
    return (g := GAMES.get(task)) is not None and g.gymnax_id is not None


def random_scores() -> dict[str, float]:
    """game -> its random-policy raw score, for the registered games that have one."""
    return {name: g.random_score for name, g in GAMES.items() if g.random_score is not None}


def env_spec(task: str) -> EnvSpec:
    """A registered game's spec; else the gymnasium env's (a discrete action space and vector
    observations, or ValueError)."""
    if task in GAMES:
        return GAMES[task].spec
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
