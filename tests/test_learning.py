"""Proof that the learner learns: A2C solves CartPole-v1 within a stated step budget."""

import csv

import numpy as np

from tapd_jax.config import Config
from tapd_jax.runner import Runner

BUDGET = 150_000  # env steps; 5 of 5 seeds first reach the bar between 77k and 97k


def test_a2c_solves_cartpole(tmp_path):
    # The paper's A2C (RMSprop 7e-4, clip 0.5, entropy 0.01, 10 envs) with 10-step rollouts and
    # gamma 0.98, which keep CartPole's returns (always +1) in a range the critic tracks.
    cfg = Config(
        method="a2c", tasks=("CartPole-v1",), num_visits=1, num_env_steps_progress=BUDGET, num_steps=10, gamma=0.98,
        seed=0, checkpoint_every=10**9, log_every=100,
    )
    Runner(cfg, tmp_path, progress_bar=False, tensorboard=False).run()
    scores = np.array([float(r["score"]) for r in csv.DictReader((tmp_path / "episodes.csv").open())])
    rolling = np.convolve(scores, np.ones(20) / 20, mode="valid")  # mean return of 20 consecutive episodes
    assert rolling.max() >= 195, f"best 20-episode mean {rolling.max():.1f}"
    assert rolling[:5].mean() < 50  # and it started from a policy that could not balance
