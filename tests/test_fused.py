"""Fused chunks on JAX-native envs: the numbers of the unfused loop, NaNs named by update, stops
at a chunk's end, and a killed run resumed exactly."""

import csv
import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct
from helpers import CountingEnv

from tapd_jax.core.state import PARTS, RunPosition, new_agent
from tapd_jax.envs.games import run_spec
from tapd_jax.experiment.config import load
from tapd_jax.experiment.methods import Phase
from tapd_jax.training import checkpoint as ckpt_lib
from tapd_jax.training import loop as loop_lib
from tapd_jax.training.chunks import chunk_length, run_chunk
from tapd_jax.training.learners import RunSteps
from tapd_jax.training.logger import RunLogger
from tapd_jax.training.loop import NumericalError, run_rollouts
from tapd_jax.training.phases import PHASE_KINDS
from tapd_jax.training.rollout import DeviceCollector, make_collector, snapshot_target
from tapd_jax.training.settings import hyperparams, make_jax_env

ROOT = Path(__file__).resolve().parent.parent
TINY = str(ROOT / "tests" / "minatar_tiny.yaml")
TASK = "MinAtar/Breakout"  # the gymnax port that compiles fastest
# the end-to-end tests' config on gymnax, in chunks of 4 updates; the chunks' tests step
# CountingEnv (Breakout's frames and actions, a step that compiles in no time) where what they
# check is the chunking, not the game
CFG = load(TINY, {"minatar_source": "auto", "log_every": 4})
PER_UPDATE = CFG.num_processes * CFG.num_steps
EWC_ON = CFG.ewc_start  # a phase position from which EWC is on

# each rollout learner kind, where it is interesting: (kind, task-agnostic, position)
KINDS = {
    "progress": ("progress", False, RunPosition()),
    "progress_laterals": ("progress", False, RunPosition(compresses_done=1)),
    "progress_ewc": ("progress_ewc", False, RunPosition(fishers_done=1, phase_steps_done=EWC_ON)),
    "progress_column": ("progress_column", False, RunPosition()),
    "explore": ("explore", True, RunPosition(compresses_done=1)),
    "compress": (
        "compress",
        False,
        RunPosition(compresses_done=1, fishers_done=1, laterals=True, phase_steps_done=EWC_ON),
    ),
    "fisher": ("fisher", True, RunPosition(compresses_done=1)),
}


@pytest.fixture(scope="module")
def run_steps():
    return RunSteps.build(CFG, run_spec([TASK]))


def _close(a, b):
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype.kind in "bui":
        np.testing.assert_array_equal(a, b)
    else:
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("name", KINDS)
def test_a_fused_chunk_does_what_the_loop_does(run_steps, name):
    """3 updates of one fused chunk (of 4) against 3 of the loop: collect, then update, from the
    same carry and env seed: the same metrics, carry, env state and episodes."""
    kind, agnostic, position = KINDS[name]
    learner = PHASE_KINDS[kind](run_steps)
    # every part, whichever method has this kind (the task-agnostic Fisher reads the forward model)
    agent = new_agent(hyperparams(CFG), run_steps.spec, CFG.seed, CFG.num_processes, set(PARTS))
    agent = agent.replace(fisher=jax.tree.map(lambda x: jnp.full_like(x, 0.1), agent.fisher))
    phase = Phase(kind, TASK, 0, 3 * PER_UPDATE, agnostic=agnostic)
    agent, position = learner.begin(agent, position, phase)
    carry = learner.init(agent, position, phase)

    env = CountingEnv(CFG.num_processes, CFG.max_episode_frames)
    fused = DeviceCollector(env, 7, CFG.num_steps)
    fused_carry, out = run_chunk(fused, learner, carry, 3, 4)

    loop = DeviceCollector(env, 7, CFG.num_steps)
    loop_carry, metrics, episodes = carry, [], []
    for _ in range(3):
        loop_carry, batch, ended = loop.collect(learner.act, learner.value, loop_carry)
        loop_carry, m = learner.update(loop_carry, batch)
        metrics.append(jax.device_get(m))
        episodes.append([(e.score, e.length) for e in ended])

    assert sorted(out.metrics) == sorted(metrics[0])
    for k in metrics[0]:
        _close(out.metrics[k], [m[k] for m in metrics])
    jax.tree.map(_close, fused_carry, loop_carry)
    jax.tree.map(_close, fused.snapshot(), loop.snapshot())
    assert [[(e.score, e.length) for e in u] for u in out.episodes] == episodes
    if kind in ("progress_ewc", "compress"):
        assert (
            np.all(out.metrics["ewc_on"] == 1) and out.metrics["ewc"][-1] > 0
        )  # theta left the anchor


# ---- the loop's handling of chunks, with a learner whose update compiles in no time ----


@struct.dataclass
class ToyCarry:
    key: jax.Array
    updates: jax.Array  # updates done
    total: jax.Array  # the sum of every reward seen
    nan_at: jax.Array  # the update (0-based) whose loss is NaN (-1: none)


class ToyLearner:
    """Uniform random actions; an update counts, sums the rewards and reports them as its loss,
    and the truncated episodes' bootstrap values (V: the frame's sum) as a metric."""

    checkpoints_mid_phase = True
    fuses = True

    def value(self, carry, obs):
        return obs.reshape(obs.shape[0], -1).sum(-1).astype(jnp.float32)

    def act(self, carry, obs):
        key, sub = jax.random.split(carry.key)
        actions = jax.random.randint(sub, (obs.shape[0],), 0, 6)
        return actions, carry.replace(key=key), None

    def update(self, carry, batch):
        total = carry.total + batch.rewards.sum()
        loss = jnp.where(carry.updates == carry.nan_at, jnp.nan, total)
        metrics = {"loss": loss, "bootstrap": batch.truncation_values.sum()}
        return carry.replace(updates=carry.updates + 1, total=total), metrics

    def write(self, carry, agent):
        return carry  # the "agent" a checkpoint saves is the carry itself


def toy_carry(nan_at: int = -1) -> ToyCarry:
    return ToyCarry(jax.random.PRNGKey(3), jnp.int32(0), jnp.float32(0), jnp.int32(nan_at))


class Hooks:
    """The runner's side of the loop: checkpoints kept in memory, a stop requested from the
    start when `stop`."""

    def __init__(self, cfg, run_dir, *, stop=False, resume_env=None):
        self.cfg, self.progress_bar, self.num_phases = cfg, False, 1
        self.logger = RunLogger(run_dir, cfg.to_dict(), tensorboard=False)
        self.last_checkpoint, self.saved = None, []
        self._stop, self._env = stop, resume_env

    def checkpoint(self, agent, position, phase, env=None):
        self.saved.append((agent, position, env))

    def stop_requested(self):
        return self._stop

    def stop(self):
        raise KeyboardInterrupt

    def resumed_env(self, task):
        env, self._env = self._env, None
        return env


PHASE = Phase("progress", TASK, 0, 10 * PER_UPDATE)  # chunks of 4, 4 and 2 updates
# episodes cut at 7 agent steps: truncations (value bootstraps) in every rollout or two
TOY_CFG = dataclasses.replace(CFG, max_episode_frames=7)


@pytest.fixture
def counting_envs(monkeypatch):
    """The loop's collectors step CountingEnv (going on from a snapshot where one is given)."""

    def make_collector(cfg, task, seed, snapshot=None):
        env = CountingEnv(cfg.num_processes, cfg.max_episode_frames)
        return DeviceCollector(env, seed, cfg.num_steps, snapshot=snapshot)

    monkeypatch.setattr(loop_lib, "make_collector", make_collector)


def _episodes(run_dir):
    with open(run_dir / "episodes.csv") as f:
        return [(r["env_step"], r["score"], r["length"]) for r in csv.DictReader(f)]


def test_a_nan_in_the_third_update_of_a_chunk_names_that_update(tmp_path, counting_envs):
    for nan_at in (2, 6):  # the third update of the first chunk, then of the second
        hooks = Hooks(TOY_CFG, tmp_path / str(nan_at))
        with pytest.raises(NumericalError, match="non-finite loss") as e:
            run_rollouts(ToyLearner(), PHASE, toy_carry(nan_at), None, RunPosition(), hooks)
        assert f"at run env step {nan_at * PER_UPDATE};" in str(e.value)  # where it began
        hooks.logger.close()


def test_a_stop_inside_a_chunk_checkpoints_at_its_end_and_the_run_goes_on_exactly(
    tmp_path, counting_envs
):
    """A stop requested while a chunk runs is honoured at the chunk's end with a checkpoint there
    (the env snapshot with it); going on from that checkpoint gives the uninterrupted phase's
    carry and episodes."""
    whole = Hooks(TOY_CFG, tmp_path / "whole")
    carry, end = run_rollouts(ToyLearner(), PHASE, toy_carry(), None, RunPosition(), whole)
    whole.logger.close()
    assert int(carry.updates) == 10 and end.phase_steps_done == 10 * PER_UPDATE

    stopped = Hooks(TOY_CFG, tmp_path / "part", stop=True)
    with pytest.raises(KeyboardInterrupt):
        run_rollouts(ToyLearner(), PHASE, toy_carry(), None, RunPosition(), stopped)
    stopped.logger.close()
    [(saved, position, env)] = stopped.saved
    assert position.phase_steps_done == 4 * PER_UPDATE and int(saved.updates) == 4
    assert env is not None

    resumed = Hooks(TOY_CFG, tmp_path / "part", resume_env=env)
    carry2, end2 = run_rollouts(ToyLearner(), PHASE, saved, None, position, resumed)
    resumed.logger.close()
    assert end2 == end
    jax.tree.map(np.testing.assert_array_equal, carry2, carry)
    assert _episodes(tmp_path / "part") == _episodes(tmp_path / "whole")
    assert len(_episodes(tmp_path / "whole")) > 0  # episodes ended inside chunks


def test_the_unfused_loop_logs_what_the_fused_one_does(tmp_path, counting_envs):
    runs = {}
    for fused in (True, False):
        hooks = Hooks(dataclasses.replace(TOY_CFG, fused=fused), tmp_path / str(fused))
        runs[fused] = run_rollouts(ToyLearner(), PHASE, toy_carry(), None, RunPosition(), hooks)
        hooks.logger.close()
    jax.tree.map(np.testing.assert_array_equal, runs[True][0], runs[False][0])
    assert _episodes(tmp_path / "True") == _episodes(tmp_path / "False")
    rows = {}
    for fused in (True, False):
        with open(tmp_path / str(fused) / "train_progress.csv") as f:
            keep = ("env_step", "loss", "bootstrap", "recent_score")
            rows[fused] = [tuple(r[k] for k in keep) for r in csv.DictReader(f)]
    assert rows[True] == rows[False] and len(rows[True]) == 3  # at 4, 8 and 10 updates
    assert all(float(r[2]) != 0 for r in rows[True])  # truncations were bootstrapped


def test_what_fuses(run_steps):
    """log_every updates a chunk on JAX-native envs for a learner that fuses; one on host envs, with
    fused false, and for the Fisher (a few rollouts a phase: compiling a fused program per game
    costs more than it saves)."""
    device = DeviceCollector(make_jax_env(CFG, TASK), 0, CFG.num_steps)
    host = make_collector(dataclasses.replace(CFG, minatar_source="host"), TASK, 0)
    fisher = PHASE_KINDS["fisher"](run_steps)
    assert chunk_length(CFG, device, ToyLearner()) == CFG.log_every == 4
    assert chunk_length(dataclasses.replace(CFG, fused=False), device, ToyLearner()) == 1
    assert chunk_length(CFG, host, ToyLearner()) == 1
    assert chunk_length(CFG, device, fisher) == 1
    host.close()


def test_an_env_snapshot_survives_a_checkpoint(tmp_path):
    collector = DeviceCollector(make_jax_env(TOY_CFG, TASK), 5, CFG.num_steps)
    collector.collect(ToyLearner().act, None, toy_carry())
    saver = ckpt_lib.Checkpointer(tmp_path)
    path = saver.save(1, {"x": np.zeros(2)}, {}, permanent=False, env=collector.snapshot())
    saver.close()
    back = ckpt_lib.restore_env(path, snapshot_target(TOY_CFG, TASK))
    jax.tree.map(np.testing.assert_array_equal, back, collector.snapshot())
    jax.tree.map(lambda a, b: a.dtype == b.dtype or pytest.fail(), back, collector.snapshot())


# ---- end to end: a run killed inside a phase and resumed prints the same results ----

# P&C on Breakout alone: progress, compress, Fisher and evaluation, killed right after a checkpoint
# inside the progress phase. `auto`: under lax.scan end to end (fused chunks, the env snapshot of
# gymnax's state); `host`: the reference minatar stepped from Python (the pickled games, their
# numpy RNGs, sticky actions and counters).
ARGS = [
    *("--config", TINY, "--method", "progress-compress", "--tasks", TASK, "--num-visits", "1"),
    *("--log-every", "4", "--num-env-steps-progress", "1200"),
    *("--checkpoint-every", "400", "--no-progress"),
]


def _train(args, **env):
    return subprocess.Popen(
        [sys.executable, "bin/train", *args],
        cwd=ROOT,
        env={**os.environ, "JAX_PLATFORMS": "cpu", **env},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _finished(proc) -> str:
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-3000:]
    return err


@pytest.mark.slow
@pytest.mark.parametrize(
    "method, source",
    [("progress-compress", "auto"), ("progress-compress", "host"), ("l2-init", "auto")],
)
def test_a_run_killed_inside_a_phase_and_resumed_gives_the_uninterrupted_results(
    tmp_path, method, source
):
    """L2-init's theta_0 is no part of a checkpoint: the resumed phase draws it again."""
    args = [*ARGS, "--method", method, "--minatar-source", source, "--runs-dir", str(tmp_path)]
    # one command at a time: the first compiles the programs, the later ones read them from the
    # compilation cache (two at once each compiled them, on the cores the other tests use)
    _finished(_train([*args, "--name", "whole"]))
    # held right after its checkpoint at 800 env steps, inside the progress phase, then killed
    killed = _train([*args, "--name", "killed"], **{ckpt_lib.HOLD: "800"})
    held = tmp_path / "killed" / "checkpoints" / "800"
    deadline = time.time() + 300
    while not (held / "meta").is_dir() and killed.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    killed.send_signal(signal.SIGKILL)
    killed.communicate()
    assert ckpt_lib.resolve(tmp_path / "killed") == held
    assert ckpt_lib.read_meta(held)["env_task"] == TASK
    err = _finished(_train(["--resume", str(tmp_path / "killed"), "--no-progress"]))
    assert "not the uninterrupted one" not in err
    for name in ("results.csv", "episodes.csv"):
        assert (tmp_path / "killed" / name).read_text() == (tmp_path / "whole" / name).read_text()
