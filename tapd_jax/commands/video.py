"""MP4 videos of a policy on one game, through gymnasium's RecordVideo on a single env.

The native vector env cannot render, so this builds the equivalent single env: ALE v5 at
frameskip 1 under AtariPreprocessing (frameskip 4 with max-pooling, 84x84 gray, up to noop_max
no-ops) and a 4-frame stack, giving the networks the same [4, 84, 84] uint8 input; for MinAtar the
reference game's gymnasium env (`MinAtar/<Game>-v0`, the full action set, the config's sticky
actions and episode cut), its frames laid out as the Meta-Environment's (channels first, padded).
Needs the `video` extra (moviepy).
"""

from __future__ import annotations

from pathlib import Path

import gymnasium
import jax
import numpy as np

from tapd_jax.envs.games import derive_seed, is_atari, is_minatar
from tapd_jax.envs.games import game as game_record
from tapd_jax.envs.minatar import make_minatar_gym, minatar_frames
from tapd_jax.experiment.config import Config


def record(
    cfg: Config, act, game: str, out_dir: Path, *, name: str, episodes: int, seed: int
) -> list[Path]:
    """Play `episodes` episodes of `game` with `act` (evaluation.make_act; None: random); returns
    the MP4 files."""
    try:
        import moviepy  # noqa: F401  (an optional extra, '.[video]': checked where it is needed)
    except ImportError:
        raise RuntimeError("--video needs moviepy: pip install -e '.[video]'") from None
    out_dir.mkdir(parents=True, exist_ok=True)
    prefix = f"{game}-{name}"
    env, action_map, frame = rendering_env(cfg, game)
    env = gymnasium.wrappers.RecordVideo(
        env, str(out_dir), name_prefix=prefix, episode_trigger=lambda _: True, disable_logger=True
    )
    key = jax.random.PRNGKey(derive_seed(seed, 0x71D))
    rng = np.random.default_rng(derive_seed(seed, 0x71E))
    try:
        for episode in range(episodes):
            obs, _ = env.reset(seed=derive_seed(seed, episode))
            obs = frame(obs)
            done = False
            while not done:
                if act is None:
                    action = int(rng.integers(0, len(action_map)))
                else:
                    a, key = act(np.asarray(obs)[None], key)
                    action = int(a[0])
                obs, _, terminated, truncated, _ = env.step(int(action_map[action]))
                obs = frame(obs)
                done = terminated or truncated
    finally:
        env.close()
    return sorted(out_dir.glob(f"{prefix}*.mp4"))


def rendering_env(cfg: Config, game: str):
    """A single rgb_array env of `game` -> (env, agent action -> env action, env obs -> network
    frame)."""
    if is_atari(game):
        import ale_py  # the emulator: imported by Atari runs only (as envs/meta.py does)

        gymnasium.register_envs(ale_py)
        env = gymnasium.make(
            f"ALE/{game}-v5",
            frameskip=1,
            repeat_action_probability=cfg.sticky_action_prob,
            render_mode="rgb_array",
            max_num_frames_per_episode=cfg.max_episode_frames,
        )
        env = gymnasium.wrappers.AtariPreprocessing(
            env, noop_max=cfg.noop_max, frame_skip=4, screen_size=84
        )
        env = gymnasium.wrappers.FrameStackObservation(env, 4)
        return env, np.asarray(game_record(game).action_map), np.asarray
    if is_minatar(game):
        env = make_minatar_gym(
            game,
            sticky_action_prob=cfg.sticky_action_prob,
            render_mode="rgb_array",
            max_episode_steps=cfg.max_episode_frames,
        )  # the training envs' cut
        frame = lambda obs: minatar_frames(np.asarray(obs)[None])[0]  # noqa: E731
        return _MinAtarPixels(env), np.asarray(game_record(game).action_map), frame
    env = gymnasium.make(game, render_mode="rgb_array")
    return env, np.arange(env.action_space.n), np.asarray


class _MinAtarPixels(gymnasium.Wrapper):
    """MinAtar renders [10, 10, 3] floats in [0, 1]: uint8 pixels, each cell 16x16, for the
    video."""

    CELL = 16
    metadata = {"render_modes": ["rgb_array"], "render_fps": 15}

    def render(self):
        rgb = np.clip(np.asarray(self.env.render()) * 255.0 + 0.5, 0, 255).astype(np.uint8)
        return np.kron(rgb, np.ones((self.CELL, self.CELL, 1), np.uint8))
