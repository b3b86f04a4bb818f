import os
import tempfile

# Tests run on the CPU, one XLA thread pool shared with the emulator.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# One compilation cache for the whole session, in-process and in every command a test starts: the
# end-to-end runs compile the same programs (tapd_jax/core/xla_cache.py); kept out of ~/.cache.
os.environ.setdefault("TAPD_JAX_COMPILATION_CACHE", tempfile.mkdtemp(prefix="tapd-jax-xla-"))

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from tapd_jax.core import xla_cache  # noqa: E402
from tapd_jax.core.batch import Rollout  # noqa: E402

xla_cache.enable()


def rollout(
    T=4,
    N=3,
    obs_shape=(4, 84, 84),
    *,
    seed=0,
    num_actions=4,
    rewards=None,
    terminals=None,
    resets=None,
) -> Rollout:
    """A made-up rollout: uint8 frames for image shapes, normal floats for vectors; sign rewards and
    20% terminals unless given; no truncations."""
    rng = np.random.default_rng(seed)
    if len(obs_shape) == 3:
        obs = rng.integers(0, 256, (T + 1, N, *obs_shape), dtype=np.uint8)
    else:
        obs = rng.normal(size=(T + 1, N, *obs_shape)).astype(np.float32)
    return Rollout(
        obs=obs,
        actions=rng.integers(0, num_actions, (T, N)).astype(np.int32),
        rewards=np.sign(rng.normal(size=(T, N))).astype(np.float32)
        if rewards is None
        else np.asarray(rewards, np.float32),
        terminals=(rng.random((T, N)) < 0.2) if terminals is None else np.asarray(terminals, bool),
        truncations=np.zeros((T, N), bool),
        truncation_values=np.zeros((T, N), np.float32),
        resets=np.zeros((T, N), bool) if resets is None else np.asarray(resets, bool),
    )


@pytest.fixture
def make_rollout():
    """The one builder of made-up rollouts: `make_rollout(T, N, obs_shape, seed=..., ...)`."""
    return rollout
