"""Proof that the learner learns: A2C solves CartPole-v1 within a stated step budget."""

import csv

import numpy as np

from tapd_jax.experiment.config import Config
from tapd_jax.training.runner import Runner

BUDGET = 150_000  # env steps; every seed tried first reaches the bar well within it


def test_a2c_solves_cartpole(tmp_path):
    # The paper's A2C (RMSprop 7e-4, clip 0.5, entropy 0.01, 10 envs) with 10-step rollouts and
    # gamma 0.98, which keep CartPole's returns (always +1) in a range the critic tracks.
    cfg = Config(
        method="a2c",
        tasks=("CartPole-v1",),
        num_visits=1,
        num_env_steps_progress=BUDGET,
        num_steps=10,
        gamma=0.98,
        seed=0,
        checkpoint_every=10**9,
        log_every=100,
    )
    Runner(cfg, tmp_path, progress_bar=False, tensorboard=False).run()
    scores = np.array(
        [float(r["score"]) for r in csv.DictReader((tmp_path / "episodes.csv").open())]
    )
    # mean return of 20 consecutive episodes
    rolling = np.convolve(scores, np.ones(20) / 20, mode="valid")
    assert rolling.max() >= 195, f"best 20-episode mean {rolling.max():.1f}"
    assert rolling[:5].mean() < 50  # and it started from a policy that could not balance


# env steps; where the calibration (configs/minatar.yaml; docs/notebook.md, How many env steps
# plain A2C needs) has every seed above the bar on Breakout
MINATAR_BUDGET = 150_000


def test_a2c_learns_minatar_breakout(tmp_path):
    """A2C at MinAtar scale (64 envs x 5 steps, sticky actions 0.1, gymnax under lax.scan) beats the
    random policy on MinAtar Breakout (0.44 +- 0.64 over 100 episodes,
    its game record's random_score) by far within the budget: the mean raw score of the last 100
    episodes is at least 2.0."""
    cfg = Config(
        method="a2c",
        tasks=("MinAtar/Breakout",),
        num_visits=1,
        num_env_steps_progress=MINATAR_BUDGET,
        num_processes=64,
        num_steps=5,
        sticky_action_prob=0.1,
        seed=0,
        checkpoint_every=10**9,
        log_every=100,
    )
    Runner(cfg, tmp_path, progress_bar=False, tensorboard=False).run()
    scores = np.array(
        [float(r["score"]) for r in csv.DictReader((tmp_path / "episodes.csv").open())]
    )
    assert scores[:100].mean() < 1.0  # it started near random
    assert scores[-100:].mean() >= 2.0, f"last 100 episodes {scores[-100:].mean():.2f}"
