"""MP4 videos of a policy on one game, through gymnasium's RecordVideo on a single env.

The native vector env cannot render, so this builds the equivalent single env: ALE v5 at
frameskip 1 under AtariPreprocessing (frameskip 4 with max-pooling, 84x84 gray, up to noop_max
no-ops) and a 4-frame stack, giving the networks the same [4, 84, 84] uint8 input. Needs the
`video` extra (moviepy).
"""

from __future__ import annotations

from pathlib import Path

import gymnasium
import jax
import numpy as np

from tapd_jax.envs import ACTION_MAPS, derive_seed, is_atari


def record(cfg, act, game: str, out_dir: Path, *, name: str, episodes: int, seed: int) -> list[Path]:
    """Play `episodes` episodes of `game` with `act` (evaluation.make_act; None: random); returns the MP4 files."""
    try:
        import moviepy  # noqa: F401
    except ImportError:
        raise RuntimeError("--video needs moviepy: pip install -e '.[video]'") from None
    out_dir.mkdir(parents=True, exist_ok=True)
    prefix = f"{game}-{name}"
    if is_atari(game):
        import ale_py

        gymnasium.register_envs(ale_py)
        env = gymnasium.make(f"ALE/{game}-v5", frameskip=1, repeat_action_probability=cfg.sticky_action_prob,
                             render_mode="rgb_array", max_num_frames_per_episode=cfg.max_episode_frames)
        env = gymnasium.wrappers.AtariPreprocessing(env, noop_max=cfg.noop_max, frame_skip=4, screen_size=84)
        env = gymnasium.wrappers.FrameStackObservation(env, 4)
        action_map = np.asarray(ACTION_MAPS[game])
    else:
        env = gymnasium.make(game, render_mode="rgb_array")
        action_map = np.arange(env.action_space.n)
    env = gymnasium.wrappers.RecordVideo(env, str(out_dir), name_prefix=prefix, episode_trigger=lambda _: True,
                                         disable_logger=True)
    key = jax.random.PRNGKey(derive_seed(seed, 0x71D))
    rng = np.random.default_rng(derive_seed(seed, 0x71E))
    try:
        for episode in range(episodes):
            obs, _ = env.reset(seed=derive_seed(seed, episode))
            done = False
            while not done:
                if act is None:
                    action = int(rng.integers(0, len(action_map)))
                else:
                    a, key = act(np.asarray(obs)[None], key)
                    action = int(a[0])
                obs, _, terminated, truncated, _ = env.step(int(action_map[action]))
                done = terminated or truncated
    finally:
        env.close()
    return sorted(out_dir.glob(f"{prefix}*.mp4"))
