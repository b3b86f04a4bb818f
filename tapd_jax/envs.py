"""The Meta-Environment: games, the unified action map, vector envs, task sampling, episode scores.

Observations are uint8 [N, 4, 84, 84] for Atari (scaled inside the network), bool [N, 10, 10, 10]
for MinAtar (channels first like Atari's frames, every game's channels padded with zeros to
Seaquest's 10, so one network reads every game), and float32 [N, D] for any other gymnasium env
with a discrete action space and vector observations. Atari games share the paper's 4 unified
actions; MinAtar games the full 6 (n, l, u, r, d, f).

Per step the learner gets the *training* terminal (a game over, or a lost life when
`episodic_life`), the truncation flag, the last observation of a truncated episode (to bootstrap
from), and the raw reward. Raw game scores are summed per *real* episode (game over or
truncation), so a lost life never cuts a logged score.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import sys
import types

import gymnasium
import numpy as np

from tapd_jax.config import ATARI_GAMES, MINATAR_GAMES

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


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    """What the networks need to know about a task's observations and actions."""

    obs_shape: tuple[int, ...]  # one observation, without the env axis
    obs_dtype: np.dtype
    num_actions: int

    @property
    def is_image(self) -> bool:
        return len(self.obs_shape) == 3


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
            raise ValueError(f"task {t!r} has observations/actions {s}, unlike {tasks[0]!r} ({first})")
    return first


@dataclasses.dataclass
class StepOut:
    obs: np.ndarray  # [N, ...] next observation (the reset observation where an episode ended)
    reward: np.ndarray  # [N] float32 raw reward
    terminal: np.ndarray  # [N] bool: training terminal, no bootstrap (game over or lost life)
    truncated: np.ndarray  # [N] bool: episode cut by a time limit, bootstrap from final_obs
    final_obs: np.ndarray | None  # [N, ...] last observation where truncated (else rows undefined)
    episode_envs: list[int]  # envs whose real episode (game over or truncation) ended on this step
    episode_scores: list[float]  # their raw scores
    episode_lengths: list[int]  # their lengths in agent steps


class MetaEnv:
    """A vector env of one task of the Meta-Environment, in the unified action space.

    training=True: a lost life is a terminal for the learner (without a game reset: ale-py's own
    `episodic_life` resets the whole game) and FIRE is pressed at reset. training=False: neither.
    """

    def __init__(
        self,
        task: str,
        num_envs: int,
        seed: int,
        *,
        training: bool = True,
        sticky_action_prob: float = 0.0,
        noop_max: int = 30,
        max_episode_frames: int = 108_000,
    ):
        self.task, self.num_envs, self.training = task, num_envs, training
        self.atari = is_atari(task)
        if self.atari:
            import ale_py

            gymnasium.register_envs(ale_py)
            self._env = gymnasium.make_vec(
                f"ALE/{task}-v5",
                num_envs=num_envs,
                vectorization_mode=None,  # ale-py's native multithreaded AtariVectorEnv
                repeat_action_probability=sticky_action_prob,
                full_action_space=False,
                autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP,
                noop_max=noop_max,
                max_num_frames_per_episode=max_episode_frames,
                episodic_life=False,
                reward_clipping=False,
                use_fire_reset=training,
            )
            self._action_map = np.asarray(ACTION_MAPS[task], dtype=np.int64)
        elif is_minatar(task):
            self._env = MinAtarVector(task, num_envs, sticky_action_prob=sticky_action_prob,
                                      max_episode_steps=max_episode_frames)
            self._action_map = np.arange(MINATAR_SPEC.num_actions, dtype=np.int64)
        else:
            self._env = gymnasium.make_vec(
                task,
                num_envs=num_envs,
                vectorization_mode="sync",
                vector_kwargs={"autoreset_mode": gymnasium.vector.AutoresetMode.SAME_STEP},
            )
            self._action_map = np.arange(env_spec(task).num_actions, dtype=np.int64)
        self.spec = env_spec(task)
        self._seed = seed
        self._scores = np.zeros(num_envs, np.float64)
        self._lengths = np.zeros(num_envs, np.int64)
        self._lives: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        obs, info = self._env.reset(seed=self._seed)
        self._scores[:] = 0.0
        self._lengths[:] = 0
        self._lives = np.asarray(info["lives"]).copy() if self.atari else None
        return self._cast(obs)

    def step(self, actions: np.ndarray) -> StepOut:
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,):
            raise ValueError(f"expected {self.num_envs} actions, got shape {actions.shape}")
        obs, reward, term, trunc, info = self._env.step(self._action_map[actions])
        if self.atari and not np.array_equal(info["env_id"], np.arange(self.num_envs)):
            raise RuntimeError("ale-py returned envs out of order; batch_size must equal num_envs")
        reward = np.asarray(reward, np.float32)
        term, trunc = np.asarray(term, bool), np.asarray(trunc, bool)
        ended = term | trunc
        self._scores += reward
        self._lengths += 1
        scores = self._scores[ended].tolist()
        lengths = self._lengths[ended].tolist()
        self._scores[ended] = 0.0
        self._lengths[ended] = 0

        terminal = term.copy()
        if self.atari:
            lives = np.asarray(info["lives"])
            if self.training:
                # A life lost mid-game (not at a reset, where lives jump back up) ends the
                # training episode; the game goes on.
                terminal |= (lives < self._lives) & ~ended
            self._lives = lives.copy()

        final_obs = None
        if trunc.any():
            final_obs = np.zeros((self.num_envs, *self.spec.obs_shape), self.spec.obs_dtype)
            for i in np.flatnonzero(trunc):
                final_obs[i] = info["final_obs"][i]
        truncated = trunc & ~term
        envs = np.flatnonzero(ended).tolist()
        return StepOut(self._cast(obs), reward, terminal, truncated, final_obs, envs, scores, lengths)

    def _cast(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(obs, dtype=self.spec.obs_dtype)

    def close(self) -> None:
        self._env.close()


class _ImportedOnFirstUse(types.ModuleType):
    """Stands in for a module until one of its attributes is read, then imports the real one."""

    def __getattr__(self, name: str):
        return getattr(importlib.import_module(self.__name__), name)


@contextlib.contextmanager
def rendering_imports_held_back():
    """minatar's and gymnax's game modules import matplotlib.pyplot and seaborn (with scipy and
    pandas) at the top, for rendering only: 1.1 s of every process start here, each. Inside this,
    an import of them binds a stand-in that imports the real module when first read; anything
    importing them after it gets the real modules."""
    held = [name for name in ("seaborn", "matplotlib.pyplot") if name not in sys.modules]
    for name in held:
        sys.modules[name] = _ImportedOnFirstUse(name)
    try:
        yield
    finally:
        for name in held:
            if isinstance(sys.modules.get(name), _ImportedOnFirstUse):
                del sys.modules[name]


def import_minatar():
    """The reference `minatar` package (its gym module too), without its rendering imports."""
    with rendering_imports_held_back():
        import minatar
        import minatar.gym  # noqa: F401  (registers nothing until register_envs())
    return minatar


def make_minatar_gym(task: str, **kwargs) -> gymnasium.Env:
    """The reference game's single gymnasium env, `MinAtar/<Game>-v0` (the full action set)."""
    import warnings

    minatar = import_minatar()
    with warnings.catch_warnings():  # register_envs registers every id again; v0 "is out of date"
        warnings.simplefilter("ignore")
        if f"{task}-v0" not in gymnasium.registry:
            minatar.gym.register_envs()
        return gymnasium.make(f"{task}-v0", **kwargs)


def minatar_frames(states: np.ndarray) -> np.ndarray:
    """MinAtar states [N, 10, 10, C] -> the Meta-Environment's frames [N, 10, 10, 10] bool: channels
    first, each game's channels where they were and zeros after."""
    frames = np.zeros((len(states), *MINATAR_SPEC.obs_shape), bool)
    frames[:, : states.shape[-1]] = np.asarray(states, bool).transpose(0, 3, 1, 2)
    return frames


class MinAtarVector:
    """N games of the reference MinAtar implementation (`minatar.Environment`) stepped in turn, with
    the gymnasium vector interface MetaEnv reads: SAME_STEP autoreset, `info["final_obs"]` where an
    episode was cut at `max_episode_steps` (a truncation; MinAtar itself has no time limit but
    Freeway's own 2500 steps, which end as a terminal). Each env is seeded with its own stream
    (minatar's one RandomState serves sticky actions and game randomness); resets continue it.
    """

    def __init__(self, task: str, num_envs: int, *, sticky_action_prob: float, max_episode_steps: int):
        Environment = import_minatar().Environment

        module = {"SpaceInvaders": "space_invaders"}.get(task.split("/")[1], task.split("/")[1].lower())
        self.num_envs, self.max_episode_steps = num_envs, max_episode_steps
        self.envs = [Environment(module, sticky_action_prob=sticky_action_prob) for _ in range(num_envs)]
        self.channels = self.envs[0].n_channels
        self._steps = np.zeros(num_envs, np.int64)

    def _obs(self) -> np.ndarray:
        return minatar_frames(np.stack([env.state() for env in self.envs]))  # one copy for all envs, not one each

    def reset(self, seed: int | None = None):
        for i, env in enumerate(self.envs):
            if seed is not None:
                env.seed(derive_seed(seed, i))
            env.reset()
        self._steps[:] = 0
        return self._obs(), {}

    def step(self, actions: np.ndarray):
        n = self.num_envs
        reward, term, trunc = np.zeros(n, np.float32), np.zeros(n, bool), np.zeros(n, bool)
        final = {}
        for i, (env, a) in enumerate(zip(self.envs, actions, strict=True)):
            reward[i], term[i] = env.act(int(a))
            self._steps[i] += 1
            trunc[i] = not term[i] and self._steps[i] >= self.max_episode_steps
            if trunc[i]:
                final[i] = minatar_frames(env.state()[None])[0]
            if term[i] or trunc[i]:
                env.reset()
                self._steps[i] = 0
        info = {"final_obs": final} if final else {}
        return self._obs(), reward, term, trunc, info

    def close(self) -> None:
        pass


def make_env(cfg, task: str, seed: int, *, training: bool = True, num_envs: int | None = None) -> MetaEnv:
    return MetaEnv(
        task,
        num_envs or cfg.num_processes,
        seed,
        training=training,
        sticky_action_prob=cfg.sticky_action_prob,
        noop_max=cfg.noop_max,
        max_episode_frames=cfg.max_episode_frames,
    )


def derive_seed(seed: int, *path: int) -> int:
    """A 31-bit seed for one part of a run (an env of phase k, an evaluation, ...)."""
    return int(np.random.SeedSequence([seed, *path]).generate_state(1)[0] & 0x7FFFFFFF)


class TaskSampler:
    """Tasks for a run: a fixed sequence, or uniform draws from a set, reproducible from the seed."""

    def __init__(self, tasks: tuple[str, ...], *, uniform: bool = False, seed: int = 0):
        if not tasks:
            raise ValueError("TaskSampler needs at least one task")
        self.tasks, self.uniform = tuple(tasks), uniform
        self._rng = np.random.default_rng(derive_seed(seed, 0x7A5C))

    def draw(self, n: int) -> list[str]:
        """n tasks: the sequence repeated (fixed) or n independent uniform draws."""
        if self.uniform:
            return [self.tasks[i] for i in self._rng.integers(0, len(self.tasks), size=n)]
        return [self.tasks[i % len(self.tasks)] for i in range(n)]
