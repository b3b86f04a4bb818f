"""MinAtar in the Meta-Environment: one observation shape and action set for every game, the
reference dynamics, raw scores in the logs, and the MinAtar-sized networks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tapd_jax.core.state import networks
from tapd_jax.envs.games import MINATAR, MINATAR_SPEC, derive_seed, games, run_spec
from tapd_jax.envs.meta import MetaEnv
from tapd_jax.experiment.config import Config, ConfigError, from_dict
from tapd_jax.training.phases import fresh_agent
from tapd_jax.training.rollout import HostCollector
from tapd_jax.training.settings import hyperparams

CHANNELS = {
    "MinAtar/Breakout": 4,
    "MinAtar/SpaceInvaders": 6,
    "MinAtar/Freeway": 7,
    "MinAtar/Asterix": 4,
    "MinAtar/Seaquest": 10,
}


@pytest.mark.parametrize("task", games(MINATAR))
def test_every_game_steps_with_one_shape_and_its_channels_where_they_were(task):
    from minatar import Environment

    env = MetaEnv(task, 3, seed=7, sticky_action_prob=0.0)
    assert env.spec == MINATAR_SPEC and MINATAR_SPEC.num_actions == 6
    obs = env.reset()
    assert obs.shape == (3, 10, 10, 10) and obs.dtype == bool
    # the same game, seeded as MetaEnv seeds its env 0, stepped by hand with the same actions
    # written out here, not read from the registry: the game record's module is what is tested
    module = {"MinAtar/SpaceInvaders": "space_invaders"}.get(task, task.split("/")[1].lower())
    ref = Environment(module, sticky_action_prob=0.0)
    ref.seed(derive_seed(7, 0))
    ref.reset()
    rng = np.random.default_rng(0)
    c = CHANNELS[task]
    for _ in range(30):
        np.testing.assert_array_equal(obs[0, :c], np.moveaxis(ref.state(), -1, 0))
        assert not obs[:, c:].any()  # padding channels stay empty
        a = rng.integers(0, 6, 3)
        out = env.step(a)
        r, done = ref.act(int(a[0]))
        assert out.reward[0] == r and out.terminal[0] == done
        if done:
            ref.reset()
        obs = out.obs
    env.close()


def test_raw_rewards_reach_the_scores_and_the_learner_sees_them_as_configured(monkeypatch):
    env = MetaEnv("MinAtar/Seaquest", 2, seed=0)
    env.reset()
    for (
        e
    ) in env._env.envs:  # a game that pays 5 a step for 3 steps, then ends (like a surfacing bonus)
        steps = iter([(5, False), (5, False), (5, True)] * 10)
        monkeypatch.setattr(e, "act", lambda a, steps=steps: next(steps))

    def act(carry, obs):
        return np.zeros(2, np.int32), carry, None

    for clip, seen in ((True, 1.0), (False, 5.0)):
        _, batch, episodes = HostCollector(env, 3, clip_rewards=clip).collect(act, None, None)
        assert np.all(batch.rewards == seen)
        assert [e.score for e in episodes] == [15.0, 15.0] and [e.length for e in episodes] == [
            3,
            3,
        ]


def test_time_limit_truncates_with_the_final_observation():
    env = MetaEnv("MinAtar/Freeway", 2, seed=1, max_episode_frames=5)
    env.reset()
    for _ in range(5):
        out = env.step(np.zeros(2, np.int64))
    assert out.truncated.all() and not out.terminal.any() and out.final_obs.shape == (2, 10, 10, 10)
    assert out.episode_lengths == [5, 5]


def test_minatar_tasks_are_config_tasks_and_do_not_mix_with_atari():
    assert from_dict({"tasks": ["MinAtar/Breakout", "MinAtar/Seaquest"]}).tasks == (
        "MinAtar/Breakout",
        "MinAtar/Seaquest",
    )
    with pytest.raises(ConfigError, match="unknown game 'MinAtar/Pong'"):
        from_dict({"tasks": ["MinAtar/Pong"]})
    with pytest.raises(ValueError, match="unlike"):
        run_spec(("MinAtar/Breakout", "Pong"))


def test_minatar_networks_sizes_and_laterals():
    cfg = Config(
        method="tapd",
        agnostic_phase=True,
        tasks=("MinAtar/Breakout",),
        agnostic_tasks=("MinAtar/Breakout",),
    )
    column, model = networks(hyperparams(cfg).network, MINATAR_SPEC)
    agent = fresh_agent(cfg, MINATAR_SPEC)
    p = agent.active.params["params"]
    assert p["conv1"]["kernel"].shape == (3, 3, 10, 16) and p["conv2"]["kernel"].shape == (
        3,
        3,
        16,
        32,
    )
    assert p["hidden"]["kernel"].shape == (6 * 6 * 32, 128) and p["actor"]["kernel"].shape == (
        128,
        6,
    )
    assert (
        p["lat0_conv1"]["kernel"].shape == (1, 1, 16, 16)
        and "lat0_conv1" not in agent.kb.params["params"]
    )
    obs = jnp.asarray(np.random.default_rng(0).random((5, 10, 10, 10)) < 0.1)
    logits, value, acts = column.apply(agent.kb.params, obs)
    assert (
        logits.shape == (5, 6)
        and value.shape == (5,)
        and set(acts) == {"conv1", "conv2", "hidden", "value"}
    )
    with_laterals = column.apply(agent.active.params, obs, [acts])[0]
    assert not np.allclose(with_laterals, column.apply(agent.active.params, obs)[0])
    phi, pred = model.apply(agent.forward.params, obs, jnp.zeros(5, jnp.int32))
    assert phi.shape == (5, 288) and pred.shape == (5, 288)
    # bool frames enter as 0/1, not scaled as uint8 frames are
    np.testing.assert_array_equal(
        column.apply(agent.kb.params, obs)[0],
        column.apply(agent.kb.params, obs.astype(jnp.float32))[0],
    )


def _fixed_policy(carry, obs):
    """A deterministic policy of the frame (so two drivers can be compared step by step)."""
    actions = (jnp.sum(obs, axis=(1, 2, 3)) + carry) % 6
    return actions.astype(jnp.int32), carry + 1, None


def test_device_rollouts_are_the_plain_loop_of_the_same_env_steps():
    from tapd_jax.envs.gymnax import JaxMinAtar
    from tapd_jax.training.rollout import DeviceCollector

    env = JaxMinAtar("MinAtar/Breakout", 4, sticky_action_prob=0.1, max_episode_steps=15)
    collector = DeviceCollector(env, seed=3, num_steps=8, clip_rewards=True)
    state, obs = env.reset(3)
    carry, loop_episodes, scan_episodes = jnp.int32(0), [], []
    for _ in range(3):  # three rollouts of the scan against a Python loop over the same env
        carry_scan, batch, episodes = collector.collect(_fixed_policy, None, carry)
        scan_episodes += [(e.score, e.length) for e in episodes]
        for t in range(8):
            np.testing.assert_array_equal(batch.obs[t], obs)
            actions, carry, _ = _fixed_policy(carry, obs)
            state, out = env.step(state, actions)
            np.testing.assert_array_equal(batch.actions[t], actions)
            np.testing.assert_array_equal(batch.rewards[t], np.sign(out.reward))
            np.testing.assert_array_equal(batch.terminals[t], out.terminal)
            np.testing.assert_array_equal(batch.truncations[t], out.truncated)
            np.testing.assert_array_equal(batch.resets[t], out.ended)
            loop_episodes += [
                (float(out.score[i]), int(out.length[i])) for i in np.flatnonzero(out.ended)
            ]
            obs = out.obs
        np.testing.assert_array_equal(batch.obs[-1], obs)
        assert int(carry_scan) == int(carry)
    assert scan_episodes == loop_episodes
    assert loop_episodes and all(length <= 15 for _, length in loop_episodes)


@pytest.mark.parametrize("task", ["MinAtar/SpaceInvaders", "MinAtar/Breakout"])
def test_the_jax_native_game_is_the_reference_game(task):
    """Same actions, no sticky actions: gymnax's port gives the reference's frames, rewards and ends
    (SpaceInvaders is deterministic; Breakout's random ball start is copied from the port's
    state)."""
    from minatar import Environment

    from tapd_jax.envs.gymnax import JaxMinAtar

    env = JaxMinAtar(task, 1, sticky_action_prob=0.0, max_episode_steps=10**6)
    state, obs = env.reset(0)
    ref = Environment(
        "space_invaders" if task.endswith("SpaceInvaders") else "breakout", sticky_action_prob=0.0
    )
    ref.seed(0)
    ref.reset()
    c = CHANNELS[task]
    rng = np.random.default_rng(1)
    step = jax.jit(env.step)
    new_game = True
    for _ in range(300):
        if new_game and task.endswith(
            "Breakout"
        ):  # the ball's start (one of two) is each side's own draw
            inner = state.inner.env_state
            ref.env.ball_x, ref.env.ball_y = int(inner.ball_x[0]), int(inner.ball_y[0])
            ref.env.ball_dir, ref.env.last_x, ref.env.last_y = (
                int(inner.ball_dir[0]),
                int(inner.last_x[0]),
                int(inner.last_y[0]),
            )
        np.testing.assert_array_equal(np.asarray(obs[0, :c]), np.moveaxis(ref.state(), -1, 0))
        a = int(rng.integers(0, 6))
        state, out = step(state, jnp.array([a]))
        r, done = ref.act(a)
        assert float(out.reward[0]) == r and bool(out.terminal[0]) == done
        new_game = done
        if done:
            ref.reset()
        obs = out.obs


def test_minatar_source_picks_the_collector():
    """auto: gymnax under lax.scan for the games it ports faithfully, the reference for the others;
    host: the reference for every game."""
    from tapd_jax.experiment.config import Config
    from tapd_jax.training.rollout import DeviceCollector, HostCollector, make_collector

    expect = {
        ("auto", "MinAtar/Breakout"): DeviceCollector,
        ("auto", "MinAtar/SpaceInvaders"): DeviceCollector,
        ("auto", "MinAtar/Freeway"): DeviceCollector,
        ("auto", "MinAtar/Asterix"): HostCollector,
        ("auto", "MinAtar/Seaquest"): HostCollector,
        ("host", "MinAtar/Breakout"): HostCollector,
    }
    for (source, task), kind in expect.items():
        collector = make_collector(
            Config(tasks=(task,), num_processes=2, num_steps=2, minatar_source=source), task, seed=0
        )
        assert type(collector) is kind, (source, task)
        collector.close()


@pytest.mark.parametrize("task", ["MinAtar/Seaquest", "CartPole-v1"])
def test_a_host_collector_made_from_a_snapshot_goes_on_as_the_one_it_was_taken_from(task):
    """Host envs (the reference minatar, a gymnasium vector) saved between rollouts: a collector
    made from the snapshot, on a fresh env of another seed, steps what the original steps, sticky
    actions, game randomness, episode ends and scores alike."""
    from tapd_jax.training.rollout import make_collector

    cfg = Config(tasks=(task,), num_processes=4, num_steps=8, sticky_action_prob=0.25)
    actions = int(task.startswith("MinAtar")) * 4 + 2

    def act(rng, obs):
        return rng.integers(0, actions, size=len(obs)), rng, None

    first = make_collector(cfg, task, seed=3)
    for _ in range(15):
        first.collect(act, None, np.random.default_rng(1))
    second = make_collector(cfg, task, seed=99, snapshot=first.snapshot())
    ended = 0
    for k in range(40):
        _, a, ea = first.collect(act, None, np.random.default_rng(k))
        _, b, eb = second.collect(act, None, np.random.default_rng(k))
        for name in ("obs", "rewards", "terminals", "truncations", "resets"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert [(e.score, e.length) for e in ea] == [(e.score, e.length) for e in eb]
        ended += len(ea)
    assert ended > 0  # episodes ended, and their counters carried over
    first.close()
    second.close()


def test_an_atari_collector_has_no_snapshot():
    """ale-py's vector env cannot be read out: no snapshot, and a resume says the envs restart."""
    from tapd_jax.training.rollout import make_collector

    collector = make_collector(Config(tasks=("Pong",), num_processes=2, num_steps=2), "Pong", 0)
    assert collector.snapshot() is None
    collector.close()


@pytest.mark.parametrize("task", ["MinAtar/Breakout", "MinAtar/SpaceInvaders", "MinAtar/Freeway"])
def test_reset_state_has_the_step_states_types(task):
    """A weakly typed leaf in the reset state (gymnax's resets make one) gave the jitted rollout a
    second signature: its second call compiled it again (SpaceInvaders' emulator measured 3k instead
    of 100k env steps/s over 40 rollouts)."""
    import jax.numpy as jnp

    from tapd_jax.envs.gymnax import JaxMinAtar

    env = JaxMinAtar(task, 3, 0.1, 100)
    state, _ = jax.jit(env.reset)(0)
    stepped, _ = jax.jit(env.step)(state, jnp.zeros(3, jnp.int32))

    def signature(tree):
        return [(x.shape, x.dtype, x.weak_type) for x in jax.tree.leaves(tree)]

    assert signature(state) == signature(stepped)


def test_a_training_process_starts_without_imports_it_never_uses_which_still_work_when_read():
    """minatar and gymnax import matplotlib.pyplot and seaborn for rendering (1.1 s a process
    each); a training process never renders, so they wait until read
    (envs.rendering_imports_held_back). Both sources, in a fresh interpreter. The logger's
    TensorBoard writer comes without torch (1.5 s), boto3 and google.cloud, which tensorboardX
    imports only for other callers."""
    import subprocess
    import sys

    code = """
import pathlib, sys, tempfile
import jax.numpy as jnp
from tapd_jax.training.logger import RunLogger
log = RunLogger(pathlib.Path(tempfile.mkdtemp()), {"seed": 0})
log.episode(0, 5, "progress", "MinAtar/Breakout", 0, 1.5, 10)
log.close()
assert [p.name.startswith("events.out.tfevents") for p in (log.run_dir / "tb").iterdir()] == [True]
for never in ("torch", "boto3", "google.cloud"):
    assert never not in sys.modules, never
from tapd_jax.envs.meta import MetaEnv
from tapd_jax.envs.gymnax import JaxMinAtar
env = MetaEnv("MinAtar/SpaceInvaders", 2, seed=0, sticky_action_prob=0.1)
env.reset(); env.step([0, 5])
device = JaxMinAtar("MinAtar/Breakout", 2, sticky_action_prob=0.1, max_episode_steps=100)
state, obs = device.reset(0); device.step(state, jnp.zeros(2, jnp.int32))
for held_back in ("seaborn", "matplotlib.pyplot", "scipy.stats"):
    assert held_back not in sys.modules, held_back
import minatar.environment as rendering
assert len(rendering.sns.color_palette("cubehelix", 6)) == 6 and "scipy.stats" in sys.modules
import matplotlib.pyplot as plt, seaborn
assert plt is sys.modules["matplotlib.pyplot"] and hasattr(plt, "subplots")
assert type(seaborn).__name__ == "module"
import gymnax.environments.misc.pong as pong
assert pong.plt.subplots is plt.subplots
import torch
assert torch.ones(2).sum().item() == 2.0  # importable after the logger's writer
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]


def test_the_video_env_of_a_minatar_game_gives_the_networks_frames():
    """bin/evaluate --video builds a single rendering env (video.rendering_env); for MinAtar it was
    gymnasium.make("MinAtar/Breakout"), an id that does not exist. Its frames are MetaEnv's layout,
    and those of the reference game stepped by hand; it renders RGB; its episodes end at the
    config's cut (firing from seed 3 the game itself ends after 18 steps; the cut here is 5)."""
    from tapd_jax.commands.video import rendering_env
    from tapd_jax.experiment.config import Config

    cfg = Config(sticky_action_prob=0.0, max_episode_frames=5)
    env, action_map, frame = rendering_env(cfg, "MinAtar/SpaceInvaders")
    assert list(action_map) == list(range(6))
    obs = frame(env.reset(seed=3)[0])
    assert (
        obs.shape == MINATAR_SPEC.obs_shape
        and obs.dtype == bool
        and obs[:6].any()
        and not obs[6:].any()
    )
    pixels = env.render()
    assert (
        pixels.shape == (160, 160, 3) and pixels.dtype == np.uint8 and pixels.max() > 100
    )  # 16x16 a cell
    steps, done = 0, False
    while not done and steps < 100:
        raw, _, terminated, truncated, _ = env.step(5)
        np.testing.assert_array_equal(frame(raw)[:6], np.moveaxis(raw, -1, 0))
        steps, done = steps + 1, terminated or truncated
    assert (steps, terminated, truncated) == (5, False, True)  # cut by the config, not game over
    env.close()
