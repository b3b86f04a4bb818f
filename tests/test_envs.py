import numpy as np
import pytest

from tapd_jax.envs.games import ALE, GAMES, UNIFIED_ACTIONS, env_spec, games
from tapd_jax.envs.meta import MetaEnv, TaskSampler


@pytest.mark.parametrize("game", games(ALE))
def test_action_map_gives_noop_fire_right_left(game):
    import ale_py
    import gymnasium

    gymnasium.register_envs(ale_py)
    env = gymnasium.make(f"ALE/{game}-v5")
    meanings = env.unwrapped.get_action_meanings()
    env.close()
    assert tuple(meanings[i] for i in GAMES[game].action_map) == UNIFIED_ACTIONS
    assert env_spec(game).num_actions == 4


def test_beamrider_map_is_the_papers():
    assert GAMES["BeamRider"].action_map == (0, 1, 3, 4)
    assert GAMES["AirRaid"].action_map == (0, 1, 2, 3)


def test_atari_observations():
    env = MetaEnv("Pong", 3, seed=0)
    obs = env.reset()
    assert obs.shape == (3, 4, 84, 84) and obs.dtype == np.uint8
    out = env.step(np.array([0, 1, 3]))
    assert out.obs.shape == (3, 4, 84, 84) and out.obs.dtype == np.uint8
    assert out.reward.dtype == np.float32 and out.terminal.dtype == bool
    with pytest.raises(ValueError, match="expected 3 actions"):
        env.step(np.array([0, 1]))
    env.close()


def test_seeded_resets_are_reproducible():
    a, b = MetaEnv("SpaceInvaders", 2, seed=7), MetaEnv("SpaceInvaders", 2, seed=7)
    np.testing.assert_array_equal(a.reset(), b.reset())
    for _ in range(30):
        act = np.array([1, 2])
        np.testing.assert_array_equal(a.step(act).obs, b.step(act).obs)
    a.close(), b.close()


def test_lost_life_ends_training_episode_but_not_the_score():
    """SpaceInvaders has 3 lives: the first lost life is a training terminal, the game goes on,
    and the logged score at game over is the sum of raw rewards over all lives."""
    env = MetaEnv("SpaceInvaders", 1, seed=1, training=True)
    env.reset()
    rng = np.random.default_rng(0)
    life_terminals, total, episode_scores = 0, 0.0, []
    for _ in range(20_000):
        out = env.step(rng.integers(0, 4, size=1))
        total += float(out.reward[0])
        if out.episode_scores:
            episode_scores = out.episode_scores
            break
        if out.terminal[0]:
            life_terminals += 1
    env.close()
    assert episode_scores, "no game over within the step budget"
    assert (
        life_terminals == 2
    )  # lives 3 -> 2 -> 1 end training episodes; the game over ends the real one
    assert episode_scores[0] == pytest.approx(total) and total > 0


def test_evaluation_env_has_no_life_terminals():
    env = MetaEnv("SpaceInvaders", 1, seed=1, training=False)
    env.reset()
    rng = np.random.default_rng(0)
    for _ in range(20_000):
        out = env.step(rng.integers(0, 4, size=1))
        if out.episode_scores:
            assert out.terminal[0]
            break
        assert not out.terminal[0]
    env.close()


def test_vector_env_other_than_atari():
    spec = env_spec("CartPole-v1")
    assert spec.obs_shape == (4,) and spec.num_actions == 2 and not spec.is_image
    env = MetaEnv("CartPole-v1", 4, seed=0)
    obs = env.reset()
    assert obs.shape == (4, 4) and obs.dtype == np.float32
    lengths = []
    for _ in range(200):
        out = env.step(np.zeros(4, np.int64))  # always push left: falls in ~10 steps
        lengths += out.episode_lengths
        assert not out.truncated.any()
    assert lengths and max(lengths) < 50
    env.close()


def test_truncation_gives_final_obs_and_is_not_a_terminal():
    env = MetaEnv("Pong", 2, seed=0, max_episode_frames=200)  # 50 agent steps of 4 frames
    env.reset()
    for _t in range(60):
        out = env.step(np.zeros(2, np.int64))
        if out.truncated.any():
            break
    assert out.truncated.all() and not out.terminal.any()
    assert out.final_obs is not None and out.final_obs.shape == (2, 4, 84, 84)
    assert not np.array_equal(out.final_obs, out.obs)  # obs is already the reset frame
    assert len(out.episode_scores) == 2
    env.close()


def test_task_sampler():
    fixed = TaskSampler(("Pong", "BeamRider"))
    assert fixed.draw(5) == ["Pong", "BeamRider", "Pong", "BeamRider", "Pong"]
    a = TaskSampler(("SpaceInvaders", "BeamRider"), uniform=True, seed=3).draw(25)
    b = TaskSampler(("SpaceInvaders", "BeamRider"), uniform=True, seed=3).draw(25)
    c = TaskSampler(("SpaceInvaders", "BeamRider"), uniform=True, seed=4).draw(25)
    assert a == b and a != c and set(a) == {"SpaceInvaders", "BeamRider"}
