"""What a run holds: the train states (parameters plus optimiser state) of the networks its method
has, under one name each (`PARTS`: the active column, the KB, the one network of the
single-network baselines, Progressive Nets' columns, TAPD's forward model), and the run's position
in its schedule.

`AgentState` is a pytree of arrays only (networks and optimisers live in the jitted steps that
close over them), so it goes through jit without retracing and through Orbax as one tree.
`RunPosition` is plain Python, saved as JSON in the checkpoint metadata.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from tapd_jax.core.hparams import Hyperparams, Network, Optimiser
from tapd_jax.core.networks import Column, ForwardModel, init_column
from tapd_jax.core.reward_norm import RewardStats, init_stats
from tapd_jax.core.spec import EnvSpec


def make_optimizer(opt: Optimiser) -> optax.GradientTransformation:
    """Global-norm clip, then RMSprop with PyTorch semantics.

    PyTorch: v <- alpha v + (1 - alpha) g^2, v_0 = 0; theta <- theta - lr g / (sqrt(v) + eps).
    optax's default puts eps inside the square root, which for small gradients differs by orders
    of magnitude; eps_in_sqrt=False gives PyTorch's update.
    """
    return optax.chain(
        optax.clip_by_global_norm(opt.max_grad_norm),
        optax.rmsprop(opt.lr, decay=opt.alpha, eps=opt.eps, eps_in_sqrt=False, initial_scale=0.0),
    )


@struct.dataclass
class TrainState:
    """Parameters, optimiser state and update count of one network."""

    params: Any
    opt_state: Any
    step: jax.Array

    @classmethod
    def create(cls, params: Any, tx: optax.GradientTransformation) -> TrainState:
        return cls(params=params, opt_state=tx.init(params), step=jnp.zeros((), jnp.int32))

    def apply_gradients(self, grads: Any, tx: optax.GradientTransformation) -> TrainState:
        updates, opt_state = tx.update(grads, self.opt_state, self.params)
        return self.replace(
            params=optax.apply_updates(self.params, updates),
            opt_state=opt_state,
            step=self.step + 1,
        )


# the parts an AgentState may hold, each with one meaning (a method holds those its phases use)
PARTS = (
    "active",  # the active column with its lateral adaptors (a2c, P&C, TAPD)
    "kb",  # the knowledge base: a column without adaptors (P&C, TAPD)
    "lateral_kb",  # the KB parameters the active column reads through its laterals
    "network",  # the one network of finetune, Online EWC and L2-init, never re-initialised
    "fisher",  # the running diagonal Fisher of the network that keeps tasks (KB or network)
    "anchor",  # theta*: that network's parameters at its last Fisher phase
    "columns",  # Progressive Nets: one train state per task column
    "forward",  # TAPD's forward model
    "intrinsic",  # TAPD: the running statistics of the intrinsic reward
)


@struct.dataclass
class AgentState:
    """Everything that learns, as far as the run's method has it (`PARTS`; None, or () for the
    columns, where it has none), and the RNG key."""

    key: jax.Array
    active: TrainState | None = None
    kb: TrainState | None = None
    lateral_kb: Any = None
    network: TrainState | None = None
    fisher: Any = None  # zeros until the first Fisher phase
    anchor: Any = None
    columns: tuple = ()  # column k reads columns 0..k-1
    forward: TrainState | None = None
    intrinsic: RewardStats | None = None

    @property
    def parts(self) -> tuple[str, ...]:
        """The parts this state holds, in PARTS' order."""
        return tuple(
            p for p in PARTS if getattr(self, p) is not None and (p != "columns" or self.columns)
        )

    @property
    def keeper(self) -> TrainState:
        """The network that keeps the tasks under EWC: the KB, or the one network."""
        if self.kb is None and self.network is None:
            raise ValueError(f"this agent has no KB nor one network (its parts: {self.parts})")
        return self.kb if self.kb is not None else self.network


@struct.dataclass
class AgentStateV5:
    """AgentState as checkpoint formats 3-5 hold it (every method with every part; Online EWC's
    and finetune's one network held as the KB): a restore target."""

    active: TrainState
    kb: TrainState
    forward: TrainState
    lateral_kb: Any
    fisher: Any
    anchor: Any
    key: jax.Array
    columns: tuple = ()
    intrinsic: RewardStats | None = None

    @classmethod
    def full(
        cls,
        hp: Hyperparams,
        spec: EnvSpec,
        seed: int,
        num_envs: int,
        progressive_columns: int = 0,
    ) -> AgentStateV5:
        """The restore target of such a checkpoint: every part, built as those formats built it."""
        agent = new_agent(hp, spec, seed, num_envs, set(PARTS) - {"network"}, progressive_columns)
        return cls(**{f.name: getattr(agent, f.name) for f in dataclasses.fields(cls)})

    def parts_of(self, parts: set[str]) -> AgentState:
        """The state with `parts` only; the one network (`network` among them) is the old KB."""
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        if "network" in parts:
            values["network"] = values.pop("kb")
        kept = {p: v for p, v in values.items() if p in parts}
        return AgentState(key=self.key, **kept)


@struct.dataclass
class AgentStateV2:
    """AgentState as checkpoint format 2 holds it (before the intrinsic statistics): a restore
    target."""

    active: TrainState
    kb: TrainState
    forward: TrainState
    lateral_kb: Any
    fisher: Any
    anchor: Any
    key: jax.Array
    columns: tuple = ()

    @classmethod
    def of(cls, full: AgentStateV5) -> AgentStateV2:
        return cls(**{f.name: getattr(full, f.name) for f in dataclasses.fields(cls)})

    def upgraded(self, intrinsic: RewardStats | None) -> AgentStateV5:
        return AgentStateV5(
            **{f.name: getattr(self, f.name) for f in dataclasses.fields(self)}, intrinsic=intrinsic
        )


@dataclasses.dataclass(frozen=True)
class RunPosition:
    """Where a run stands in its schedule, and the counters the phases read (checkpoint
    metadata)."""

    phase_index: int = 0
    phase_steps_done: int = 0  # env steps (or samples) of the current phase already done
    phase_complete: bool = False
    env_step: int = 0  # env steps over the whole run (the checkpoint step)
    compresses_done: int = 0  # the KB holds something (laterals on) once this is > 0
    fishers_done: int = 0  # a Fisher and an anchor exist (EWC possible) once this is > 0
    laterals: bool = False  # whether the current active column was trained reading the KB

    def replace(self, **changes: Any) -> RunPosition:
        return dataclasses.replace(self, **changes)

    def advanced(self, env_steps: int) -> RunPosition:
        """After an update of `env_steps` env steps."""
        return self.replace(
            env_step=self.env_step + env_steps, phase_steps_done=self.phase_steps_done + env_steps
        )

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunPosition:
        return cls(**{f.name: d[f.name] for f in dataclasses.fields(cls)})


def make_column(net: Network, spec_or_actions: EnvSpec | int, lateral_columns: int = 1) -> Column:
    """The column of this architecture (active column, KB with lateral_columns=0, a Progressive
    column)."""
    actions = spec_or_actions if isinstance(spec_or_actions, int) else spec_or_actions.num_actions
    return Column(
        actions,
        tuple(net.mlp_hidden),
        lateral_columns=lateral_columns,
        value_adaptor_init=net.value_adaptor_init,
    )


def networks(net: Network, spec: EnvSpec) -> tuple[Column, ForwardModel]:
    return make_column(net, spec), ForwardModel(spec.num_actions, tuple(net.mlp_hidden))


def _dummy_obs(spec: EnvSpec) -> jax.Array:
    return jnp.zeros((1, *spec.obs_shape), spec.obs_dtype)


@functools.cache
def _jitted_init(module: Column | ForwardModel, spec: EnvSpec):
    """key -> parameters of `module` (modules hash by their fields), one compiled program each.
    Flax's init run eagerly dispatches every op on its own: a few seconds per run start and per
    fresh active column on the CPU, where this is a single call (the compilation cache keeps it)."""
    if isinstance(module, ForwardModel):
        return jax.jit(lambda key: module.init(key, _dummy_obs(spec), jnp.zeros((1,), jnp.int32)))
    return jax.jit(lambda key: init_column(module, key, _dummy_obs(spec)))


def new_column_state(
    hp: Hyperparams, spec: EnvSpec, key: jax.Array, *, adaptors: bool = True
) -> TrainState:
    """A freshly initialised column with a fresh optimiser state: the active column with its
    adaptors reading the KB, or (adaptors=False) a plain column, as the KB is."""
    column, _ = networks(hp.network, spec)
    if not adaptors:
        column = column.clone(lateral_columns=0)
    return TrainState.create(_jitted_init(column, spec)(key), make_optimizer(hp.optimiser))


def new_forward_state(hp: Hyperparams, spec: EnvSpec, key: jax.Array) -> TrainState:
    _, model = networks(hp.network, spec)
    return TrainState.create(_jitted_init(model, spec)(key), make_optimizer(hp.optimiser))


def new_progressive_column(hp: Hyperparams, spec: EnvSpec, k: int, key: jax.Array) -> TrainState:
    """Column k of Progressive Nets: the column architecture with adaptors from k earlier
    columns."""
    column = make_column(hp.network, spec, lateral_columns=k)
    return TrainState.create(_jitted_init(column, spec)(key), make_optimizer(hp.optimiser))


def param_count(tree: Any) -> int:
    return int(sum(x.size for x in jax.tree.leaves(tree)))


def new_agent(
    hp: Hyperparams,
    spec: EnvSpec,
    seed: int,
    num_envs: int,
    parts: set[str] | frozenset[str],
    progressive_columns: int = 0,
) -> AgentState:
    """A fresh agent from `seed` with the `parts` its method has (PARTS); `progressive_columns` > 0
    builds that many columns (a restore target). Every part draws from the same split of the seed
    whichever others exist, so a part starts alike in every method that has it."""
    unknown = set(parts) - set(PARTS)
    if unknown:
        raise ValueError(f"unknown agent parts {sorted(unknown)} (known: {', '.join(PARTS)})")
    key = jax.random.PRNGKey(seed)
    key, k_active, k_kb, k_fwd = jax.random.split(key, 4)
    has = set(parts)
    # the KB and the one network both start from k_kb (formats up to 5 held the latter as the KB)
    keeper = new_column_state(hp, spec, k_kb, adaptors=False) if has & {"kb", "network"} else None
    return AgentState(
        key=key,
        active=new_column_state(hp, spec, k_active) if "active" in has else None,
        kb=keeper if "kb" in has else None,
        lateral_kb=keeper.params if "lateral_kb" in has else None,
        network=keeper if "network" in has else None,
        fisher=jax.tree.map(jnp.zeros_like, keeper.params) if "fisher" in has else None,
        anchor=keeper.params if "anchor" in has else None,
        columns=tuple(
            new_progressive_column(hp, spec, k, jax.random.fold_in(key, 1000 + k))
            for k in range(progressive_columns)
        ),
        forward=new_forward_state(hp, spec, k_fwd) if "forward" in has else None,
        intrinsic=init_stats(num_envs) if "intrinsic" in has else None,
    )


def reset_kb_value_head(
    hp: Hyperparams, spec: EnvSpec, agent: AgentState, key: jax.Array
) -> AgentState:
    """The KB's critic re-initialised from `key` (kernel and bias as a fresh column's), its
    optimiser state for it zeroed; the rest of the KB as it is (agnostic_kb_value: reset)."""
    fresh = new_column_state(hp, spec, key, adaptors=False)

    def take_critic(path, mine, new):
        return new if "critic" in jax.tree_util.keystr(path) else mine

    kb = agent.kb.replace(
        params=jax.tree_util.tree_map_with_path(take_critic, agent.kb.params, fresh.params),
        opt_state=jax.tree_util.tree_map_with_path(
            take_critic, agent.kb.opt_state, fresh.opt_state
        ),
    )
    return agent.replace(kb=kb)


def reinit_active(hp: Hyperparams, spec: EnvSpec, agent: AgentState, key: jax.Array) -> AgentState:
    """New active column, adaptors and optimiser state, from `key` (every task visit starts
    so)."""
    return agent.replace(active=new_column_state(hp, spec, key))
