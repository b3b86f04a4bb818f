"""Progressive Nets' jitted steps: act with the newest column (reading every earlier one), update
the newest column only."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import partial

import jax

from tapd_jax.core.batch import Rollout
from tapd_jax.core.hparams import Hyperparams
from tapd_jax.core.networks import Column, progressive_forward
from tapd_jax.core.state import TrainState, make_column, make_optimizer
from tapd_jax.core.steps.a2c import a2c_step, choose_action


@dataclasses.dataclass(frozen=True)
class ProgressiveSteps:
    """Progressive Nets: act with a column (reading every earlier one), update the last column
    only."""

    columns: Callable[[int], list[Column]]
    act: Callable[..., tuple[jax.Array, jax.Array, jax.Array]]
    update: Callable[..., tuple[TrainState, dict[str, jax.Array]]]


def make_progressive_steps(num_actions: int, hp: Hyperparams) -> ProgressiveSteps:
    """Column k (0-based) has adaptors from the k columns before it; `params` tuples hold columns
    0..k. The tuple length fixes the architecture, so each column count compiles once."""
    tx = make_optimizer(hp.optimiser)

    def columns(n: int) -> list[Column]:
        return [make_column(hp.network, num_actions, lateral_columns=k) for k in range(n)]

    @partial(jax.jit, static_argnames=("greedy",))
    def act(params: tuple, obs: jax.Array, key: jax.Array, *, greedy: bool = False):
        logits, values, _ = progressive_forward(columns(len(params)), params, obs)
        actions, key = choose_action(logits, key, greedy)
        return actions, values, key

    @jax.jit
    def update(state: TrainState, frozen: tuple, batch: Rollout):
        """A2C on the newest column (`state`), reading the frozen earlier columns."""
        cols = columns(len(frozen) + 1)

        def forward(params, obs):
            return progressive_forward(cols, (*frozen, params), obs)[:2]

        return a2c_step(forward, state, batch, tx, hp.a2c)

    return ProgressiveSteps(columns=columns, act=act, update=update)
