"""Jitted act and update steps of the networks, one module per step family. Each update is
`update(state, ..., batch) -> (state, metrics)`.

- `a2c`: the active column's A2C (`a2c_step`, `A2CSteps`, `make_a2c_steps`, the action choice);
- `progressive`: Progressive Nets (`ProgressiveSteps`, `make_progressive_steps`);
- `distill`: the compress step on the KB (`make_distill_step`);
- `explore`: the task-agnostic phase (`ExploreSteps`, `make_explore_steps`).

Each factory takes its numbers as `core.hparams` records, never a run's Config.

`laterals` is a static (Python bool) argument: switching laterals on compiles a second version
once, never one per call. `kb_params` is the KB the active column reads through its laterals;
None where laterals are off. The learners (`training/learners/`) compose these inside their own
jits.
"""

from tapd_jax.core.steps.a2c import A2CSteps, a2c_step, choose_action, make_a2c_steps
from tapd_jax.core.steps.distill import make_distill_step
from tapd_jax.core.steps.explore import ExploreSteps, make_explore_steps
from tapd_jax.core.steps.progressive import ProgressiveSteps, make_progressive_steps

__all__ = [
    "A2CSteps",
    "ExploreSteps",
    "ProgressiveSteps",
    "a2c_step",
    "choose_action",
    "make_a2c_steps",
    "make_distill_step",
    "make_explore_steps",
    "make_progressive_steps",
]
