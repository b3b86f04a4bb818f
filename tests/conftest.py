import os
import tempfile

# Tests run on the CPU, one XLA thread pool shared with the emulator.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# One compilation cache for the whole session, in-process and in every command a test starts: the
# end-to-end runs compile the same programs (tapd_jax/core/xla_cache.py); kept out of ~/.cache.
os.environ.setdefault("TAPD_JAX_COMPILATION_CACHE", tempfile.mkdtemp(prefix="tapd-jax-xla-"))

import pytest  # noqa: E402
from helpers import rollout  # noqa: E402

from tapd_jax.core import xla_cache  # noqa: E402

xla_cache.enable()


@pytest.fixture
def make_rollout():
    """The one builder of made-up rollouts: `make_rollout(T, N, obs_shape, seed=..., ...)`."""
    return rollout
