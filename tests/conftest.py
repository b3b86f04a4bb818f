import os
from pathlib import Path

# Tests run on the CPU, one XLA thread pool shared with the emulator.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# One compilation cache for the suite, in-process and in every command a test starts (the
# end-to-end runs compile the same programs: tapd_jax/core/xla_cache.py), kept between runs of the
# suite in the checkout's .cache/ (ignored by git; out of ~/.cache): a clean clone starts cold, a
# second run is warm, `rm -r .cache` makes it cold again. JAX keys every entry by the program and
# its own version, so a changed program compiles anew.
CACHE = Path(__file__).resolve().parent.parent / ".cache" / "xla"
os.environ.setdefault("TAPD_JAX_COMPILATION_CACHE", str(CACHE))

import pytest  # noqa: E402
from helpers import rollout  # noqa: E402

from tapd_jax.core import xla_cache  # noqa: E402

xla_cache.enable()


@pytest.fixture
def make_rollout():
    """The one builder of made-up rollouts: `make_rollout(T, N, obs_shape, seed=..., ...)`."""
    return rollout


def pytest_collection_modifyitems(config, items):
    """The order the two processes take whole files in, as they come free: first the file that
    trains every method's tiny runs (the programs it compiles fill the cache that the end-to-end
    commands of later files read), then the other files with end-to-end (`slow`) tests, then the
    rest, each file's tests in their order."""
    slow = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: (item.path.name != "test_every_method.py", item.path not in slow))
