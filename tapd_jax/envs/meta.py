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

import dataclasses

import gymnasium
import numpy as np

from tapd_jax.envs.games import derive_seed, env_spec, game, is_atari, is_minatar
from tapd_jax.envs.minatar import MinAtarVector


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
            # the emulator and its ROMs: a MinAtar or gymnasium run never imports them
            # (tests/test_minatar.py, the imports a training process starts without)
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
            self._action_map = np.asarray(game(task).action_map, dtype=np.int64)
        elif is_minatar(task):
            self._env = MinAtarVector(
                task,
                num_envs,
                sticky_action_prob=sticky_action_prob,
                max_episode_steps=max_episode_frames,
            )
            self._action_map = np.asarray(game(task).action_map, dtype=np.int64)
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
        return StepOut(
            self._cast(obs), reward, terminal, truncated, final_obs, envs, scores, lengths
        )

    @property
    def can_snapshot(self) -> bool:
        """Whether `snapshot` can read the envs out: every kind but Atari. ale-py's vector env
        (`ALEVectorInterface`: reset, send, recv) gives no access to its emulators, so their state,
        RNG included, cannot be saved (docs/usage.md, resuming)."""
        return not self.atari

    def snapshot(self) -> tuple:
        """Everything the envs hold between two steps, as one picklable tuple: each game's state,
        its numpy RNG and sticky action, the steps of its episode, and this vector's score and
        length counters. `restore` of it on a MetaEnv of the same task goes on exactly; pickle it
        in one call, so that shared objects stay shared (minatar's game and its Environment hold
        one RandomState)."""
        if not self.can_snapshot:
            raise ValueError(f"{self.task}: ale-py's vector env cannot be saved")
        # gymnasium's sync vector keeps the generator of its env makers, used only to build it and
        # unpicklable
        vector = {k: v for k, v in vars(self._env).items() if k != "env_fns"}
        return vector, self._scores, self._lengths, self._lives

    def restore(self, snapshot: tuple) -> None:
        """The envs as `snapshot` (an unpickled one of this task's MetaEnv) holds them, in place of
        this one's."""
        vector, self._scores, self._lengths, self._lives = snapshot
        self._env.close()
        vars(self._env).update(vector)

    def _cast(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(obs, dtype=self.spec.obs_dtype)

    def close(self) -> None:
        self._env.close()


class TaskSampler:
    """Tasks for a run: a fixed sequence, or uniform draws from a set, reproducible from the
    seed."""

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
