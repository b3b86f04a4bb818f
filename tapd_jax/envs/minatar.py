"""The reference MinAtar (Young & Tian 2019) on the host: its import without the rendering
modules, its gymnasium env, the frames in the Meta-Environment's layout, and a vector of its
games."""

from __future__ import annotations

import contextlib
import importlib
import sys
import types

import gymnasium
import numpy as np

from tapd_jax.envs.games import MINATAR_SPEC, derive_seed, game


class _ImportedOnFirstUse(types.ModuleType):
    """Stands in for a module until one of its attributes is read, then imports the real one."""

    def __getattr__(self, name: str):
        return getattr(importlib.import_module(self.__name__), name)


@contextlib.contextmanager
def rendering_imports_held_back():
    """minatar's and gymnax's game modules import matplotlib.pyplot and seaborn (with scipy and
    pandas) at the top, for rendering only, and those imports are slow, so they are held back
    until first read: inside this, an import of them binds a stand-in that imports the real module
    when first read; anything importing them after it gets the real modules."""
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
    """The reference `minatar` package (its gym module too), without its rendering imports:
    imported on first use, so that a run of device (gymnax) or Atari games never imports it."""
    with rendering_imports_held_back():
        import minatar
        import minatar.gym  # noqa: F401  (its BaseEnv: make_minatar_gym)
    return minatar


def make_minatar_gym(task: str, *, max_episode_steps: int | None = None, **kwargs) -> gymnasium.Env:
    """The reference game's single gymnasium env (minatar's `BaseEnv`, the full action set), cut
    at `max_episode_steps` where given; kwargs go to it (sticky_action_prob, render_mode)."""
    env = import_minatar().gym.BaseEnv(game(task).host_module, **kwargs)
    if max_episode_steps is not None:
        env = gymnasium.wrappers.TimeLimit(env, max_episode_steps)
    return env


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

    def __init__(
        self, task: str, num_envs: int, *, sticky_action_prob: float, max_episode_steps: int
    ):
        Environment = import_minatar().Environment

        module = game(task).host_module
        self.num_envs, self.max_episode_steps = num_envs, max_episode_steps
        self.envs = [
            Environment(module, sticky_action_prob=sticky_action_prob) for _ in range(num_envs)
        ]
        self.channels = self.envs[0].n_channels
        self._steps = np.zeros(num_envs, np.int64)

    def _obs(self) -> np.ndarray:
        return minatar_frames(
            np.stack([env.state() for env in self.envs])
        )  # one copy for all envs, not one each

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
