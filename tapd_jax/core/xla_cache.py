"""JAX's persistent compilation cache for the commands: compile a program once per machine, not
once a run.

Why: at MinAtar scale compilation is a large part of a short run, and every run of a config (each
seed of a sweep, each resume, each test) compiles the same programs (docs/benchmarks.md has
the measured gain). JAX keys each entry by the program, the compile
options and its own version, so a changed network or config compiles anew and never reads a stale
entry.

Where: `$TAPD_JAX_COMPILATION_CACHE` if set (`off` turns it off), else ~/.cache/tapd_jax/xla.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

ENV_VAR = "TAPD_JAX_COMPILATION_CACHE"


def cache_dir() -> Path | None:
    value = os.environ.get(ENV_VAR, "")
    if value.lower() == "off":
        return None
    return Path(value) if value else Path.home() / ".cache" / "tapd_jax" / "xla"


def enable() -> Path | None:
    """Point JAX at the cache directory (every compiled program is kept, however quick to
    compile)."""
    path = cache_dir()
    if path is None:
        return None
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:  # a read-only home: run without the cache rather than fail
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path
