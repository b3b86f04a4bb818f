"""The numbers the core's networks and steps take, as small frozen records (acme's and rlax's way):
core/ reads no run configuration. `training/settings.py` builds them from a run's Config.

Each record is hashable, so a jitted step may close over one, and holds only what its consumer
reads: the optimiser, the column's architecture, the A2C loss, the task-agnostic phase's reward.
The choices a field takes are named where they are implemented (see each field's comment); a run's
config is checked against them when it loads.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Optimiser:
    """Global-norm clip, then RMSprop with PyTorch's semantics (`state.make_optimizer`)."""

    lr: float
    alpha: float  # PyTorch's smoothing constant (optax's decay)
    eps: float  # added to sqrt(v), outside the root
    max_grad_norm: float


@dataclasses.dataclass(frozen=True)
class Network:
    """A column's architecture beyond its action count (the forward model shares mlp_hidden)."""

    mlp_hidden: tuple[int, ...]
    value_adaptor_init: str = "orthogonal"  # networks.VALUE_ADAPTOR_INITS


@dataclasses.dataclass(frozen=True)
class A2C:
    """The A2C loss: n-step returns discounted by gamma, value and entropy terms' weights."""

    gamma: float
    value_coef: float
    entropy_coef: float


@dataclasses.dataclass(frozen=True)
class Explore:
    """The task-agnostic phase: r = log(L_forward + eps), its normalisation and its cuts."""

    forward_target: str  # steps.explore.FORWARD_TARGETS
    eps: float
    episodic: bool  # intrinsic returns cut at terminals
    reward_norm: str  # reward_norm.NORMS


@dataclasses.dataclass(frozen=True)
class Hyperparams:
    """Everything the core's step factories take."""

    optimiser: Optimiser
    network: Network
    a2c: A2C
    explore: Explore
    distill_temperature: float = 1.0
