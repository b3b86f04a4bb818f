"""A run's random streams, each keyed by what it is for: (seed, phase label, task, visit, stream,
draw), never by the phase's index in a method's schedule nor by the method.

So methods that run the same phase draw the same numbers there (common random numbers): the first
task's first progress phase of Progress & Compress, finetune, Online EWC, L2-init, Progressive
Nets and plain A2C starts from the same column, steps envs of the same seeds and samples actions
from the same key, and a difference between two methods at one seed carries none of that phase's
noise.

Streams of a phase:
- "init": the network the phase creates (a fresh active column, a Progressive column, the one
  network of Online EWC, finetune and L2-init at their first phase);
- "kb_value": the KB's critic re-initialised where `agnostic_kb_value: reset` asks it;
- "act": the key the phase's actions (and nothing else) are sampled from;
- "env": the seed of the phase's training envs, with the env steps done as the draw (a run resumed
  inside a phase on host envs re-seeds them there).
"""

from __future__ import annotations

import zlib

import jax

from tapd_jax.envs.games import derive_seed
from tapd_jax.experiment.methods import Phase

STREAMS = ("init", "kb_value", "act", "env")
# How the streams are derived: a checkpoint records it, and one written under another derivation
# resumes into numbers that neither derivation's uninterrupted run draws (Runner.resume warns).
# 1: keyed by the phase's index in the schedule (what a checkpoint without the stamp holds);
# 2: keyed by what the phase is, as above.
STREAMS_VERSION = 2


def _code(name: str) -> int:
    """A name as a fixed 32-bit number (the same in every process, unlike `hash`)."""
    return zlib.crc32(name.encode())


def phase_seed(seed: int, phase: Phase, stream: str, draw: int = 0) -> int:
    """The 31-bit seed of one stream of a phase."""
    if stream not in STREAMS:
        raise ValueError(f"unknown random stream {stream!r} (one of {', '.join(STREAMS)})")
    return derive_seed(
        seed, _code(phase.label), _code(phase.task), phase.visit, _code(stream), draw
    )


def phase_key(seed: int, phase: Phase, stream: str) -> jax.Array:
    """The JAX key of one stream of a phase."""
    return jax.random.PRNGKey(phase_seed(seed, phase, stream))
