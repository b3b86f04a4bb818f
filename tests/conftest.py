import os
from pathlib import Path

# Tests run on the CPU, one XLA thread pool shared with the emulator.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# XLA:CPU's backend (LLVM) at its lowest optimisation level, here and in every command a test starts
# (they inherit it, so their programs and the cache's keys are the suite's): a cold suite is about
# half compiling, and the tiny runs' programs gain nothing from LLVM's optimiser (the measurement:
# docs/benchmarks.md, "The test suite"). XLA's own graph passes still run; a flag the user set wins.
if "--xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0"
    ).strip()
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


# The files the processes take first, in this order (pyproject's addopts keep it:
# --no-loadscope-reorder). xdist gives each of the three processes the next file, and at once a
# second one to a process whose file holds two tests or fewer: so the fourth file runs after the
# first in the same process. First the file that trains every method's tiny runs in-process (two
# tests), fourth the file whose commands read its compiled programs from the cache (the SIGKILL
# and SIGTERM resumes); the fused (gymnax) programs and test_runs' own share nothing with it and
# go beside it. The rest follow in their order.
FIRST = (
    "test_every_method.py",
    "test_fused.py",
    "test_runs.py",
    "test_robustness.py",
    "test_learning.py",
    "test_sweep.py",
    "test_minatar.py",
    "test_cli.py",
    "test_bench.py",
)


def pytest_collection_modifyitems(config, items):
    """Whole files in FIRST's order, then the other files with `slow` tests, then the rest, each
    file's tests in their order."""
    slow = {item.path for item in items if item.get_closest_marker("slow")}

    def rank(item):
        name = item.path.name
        return (FIRST.index(name) if name in FIRST else len(FIRST), item.path not in slow)

    items.sort(key=rank)
