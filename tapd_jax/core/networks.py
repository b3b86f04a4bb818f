"""Flax modules: the actor-critic column (active column and KB), its lateral adaptors, the
forward model.

Shapes: image observations [N, C, H, W], channels first as the envs give them: Atari uint8
[N, 4, 84, 84] (scaled by 1/255 here), MinAtar bool [N, 10, 10, 10] (0/1 as they are); vector
observations float32 [N, D]. A column returns (logits [N, A], value [N], activations), the
activations being what the other column's adaptors read. The frame size picks the torso: the
Nature CNN for 84 x 84, the MinAtar-sized one for 10 x 10.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import partial
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from tapd_jax.core.conv import Conv

Activations = dict[str, jax.Array]

VALUE_ADAPTOR_INITS = ("zeros", "orthogonal")  # Column.value_adaptor_init
_relu_init = nn.initializers.orthogonal(math.sqrt(2.0))
_zeros = nn.initializers.zeros_init()

# Nature-CNN (paper Table "Neural network architecture of the active column"): name, features,
# kernel, stride.
ATARI_CONVS = (("conv1", 32, 8, 4), ("conv2", 64, 4, 2), ("conv3", 32, 3, 1))
# MinAtar size (the MinAtar baselines' one conv of 16 3x3 and 128 hidden units, with a second conv
# so the conv laterals have a layer to read): 10x10 -> 8x8x16 -> 6x6x32 -> 128
MINATAR_CONVS = (("conv1", 16, 3, 1), ("conv2", 32, 3, 1))
TORSOS = {84: (ATARI_CONVS, 512), 10: (MINATAR_CONVS, 128)}  # frame size -> (convs, hidden units)


def _preprocess(obs: jax.Array) -> jax.Array:
    if obs.ndim == 4:  # [N, C, H, W] -> [N, H, W, C] float; uint8 frames to [0, 1]
        x = jnp.transpose(obs, (0, 2, 3, 1)).astype(jnp.float32)
        return x / 255.0 if obs.dtype == jnp.uint8 else x
    return obs.astype(jnp.float32)


def _torso(x: jax.Array) -> tuple[tuple, int]:
    if x.shape[1] not in TORSOS:
        raise ValueError(
            f"no column torso for {x.shape[1]}x{x.shape[2]} frames (known sizes: {sorted(TORSOS)})"
        )
    return TORSOS[x.shape[1]]


class Column(nn.Module):
    """Actor-critic column; with `lateral` (other columns' activations) its adaptors add into each
    layer.

    Layer names and their activations: conv1, conv2, conv3, hidden, value for images; h0, ...,
    hidden, value for vectors. For every activation of every column it reads (`lateral_columns` of
    them: 1, the KB, for P&C and TAPD; k for the k+1-th column of Progressive Nets) an adaptor adds
    into the matching layer after its nonlinearity: a 1x1 conv for conv features, a linear map for
    the other MLP layers, a 512-512 one-hidden-layer MLP for the last hidden layer, a scalar linear
    for the value (zero at init unless value_adaptor_init is orthogonal). Adaptor j of layer L is
    named lat{j}_{L}. The lateral inputs are put under stop_gradient here: nothing through them
    moves the columns they come from. Initialise with `lateral` given so the adaptor parameters
    exist; `lateral=None` then gives exactly the column without adaptors.
    """

    num_actions: int
    mlp_hidden: tuple[int, ...] = (64, 64)
    lateral_columns: int = 1
    value_adaptor_init: str = "orthogonal"  # or "zeros" (config value_adaptor_init)

    @nn.compact
    def __call__(
        self, obs: jax.Array, lateral: Sequence[Activations] | None = None
    ) -> tuple[jax.Array, jax.Array, Activations]:
        if lateral is not None:
            if len(lateral) != self.lateral_columns:
                raise ValueError(
                    f"column reads {self.lateral_columns} lateral columns, got {len(lateral)}"
                )
            lateral = jax.tree.map(jax.lax.stop_gradient, list(lateral))
        acts: Activations = {}
        add_lateral = partial(_add_lateral, acts, lateral)
        x = _preprocess(obs)
        if x.ndim == 4:
            x, hidden = _conv_torso(x, add_lateral)
            hidden_sizes = (hidden,)
        else:
            hidden_sizes = self.mlp_hidden
        for i, size in enumerate(hidden_sizes):
            name = "hidden" if i == len(hidden_sizes) - 1 else f"h{i}"
            x = nn.relu(nn.Dense(size, kernel_init=_relu_init, bias_init=_zeros, name=name)(x))
            if name == "hidden":
                adaptor = partial(_MLPAdaptor, size)
            else:
                adaptor = partial(nn.Dense, size, kernel_init=_relu_init, bias_init=_zeros)
            x = add_lateral(name, x, adaptor)
        value = nn.Dense(
            1, kernel_init=nn.initializers.orthogonal(1.0), bias_init=_zeros, name="critic"
        )(x)
        # the value adaptor reads the other column's value: at init +-1 (orthogonal) it hands a
        # fresh column that value's scale; zeros (the default) starts it at the column's own value
        value_init = (
            _zeros if self.value_adaptor_init == "zeros" else nn.initializers.orthogonal(1.0)
        )
        value = add_lateral(
            "value", value, partial(nn.Dense, 1, kernel_init=value_init, bias_init=_zeros)
        )
        logits = nn.Dense(
            self.num_actions,
            kernel_init=nn.initializers.orthogonal(0.01),
            bias_init=_zeros,
            name="actor",
        )(x)
        acts["value"] = value
        return logits, value[:, 0], acts


def _add_lateral(
    acts: Activations,
    lateral: Sequence[Activations] | None,
    name: str,
    x: jax.Array,
    make_adaptor: Any,
) -> jax.Array:
    """Layer `name`'s activation x, kept in `acts`, plus one adaptor (`make_adaptor(name=...)`, a
    submodule of the column calling this) per lateral column reading that column's `name`."""
    acts[name] = x
    if not lateral:
        return x
    return x + sum(make_adaptor(name=f"lat{j}_{name}")(lat[name]) for j, lat in enumerate(lateral))


def _conv_torso(x: jax.Array, add_lateral: Any) -> tuple[jax.Array, int]:
    """The column's convolutions (submodules of the column calling this) on frames x [N, H, W, C],
    each with its lateral adaptors -> (flattened features [N, F], hidden units of the torso)."""
    convs, hidden = _torso(x)
    for name, feats, k, s in convs:
        x = nn.relu(
            Conv(feats, k, s, "VALID", kernel_init=_relu_init, bias_init=_zeros, name=name)(x)
        )
        x = add_lateral(name, x, partial(Conv, feats, 1, kernel_init=_relu_init, bias_init=_zeros))
    return x.reshape(x.shape[0], -1), hidden


class _MLPAdaptor(nn.Module):
    size: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        x = nn.relu(nn.Dense(self.size, kernel_init=_relu_init, bias_init=_zeros)(x))
        return nn.Dense(self.size, kernel_init=_relu_init, bias_init=_zeros)(x)


def init_column(column: Column, key: jax.Array, obs: jax.Array) -> Any:
    """Column parameters, adaptors included (initialised reading columns' activations)."""
    k_probe, k_init = jax.random.split(key)
    if not column.lateral_columns:  # a plain column (the KB) reads no one: no activations to probe
        return column.init(k_init, obs)
    plain = column.clone(lateral_columns=0)
    _, _, acts = plain.apply(plain.init(k_probe, obs), obs)
    return column.init(k_init, obs, [acts] * column.lateral_columns)


def column_forward(
    column: Column, params: Any, kb_params: Any, obs: jax.Array, laterals: bool
) -> tuple[jax.Array, jax.Array, Activations]:
    """The active column on obs, reading the KB's activations when `laterals` (a Python bool)."""
    lateral = [column.apply(kb_params, obs)[2]] if laterals else None
    return column.apply(params, obs, lateral)


def progressive_forward(
    columns: Sequence[Column], params: Sequence[Any], obs: jax.Array
) -> tuple[jax.Array, jax.Array, list[Activations]]:
    """Progressive Nets: column k reads the activations of columns 0..k-1; returns the last one's
    logits and value, and every column's activations. Earlier columns enter under stop_gradient."""
    acts: list[Activations] = []
    for column, p in zip(columns, params, strict=True):
        logits, value, a = column.apply(p, obs, acts if acts else None)
        acts.append(a)
    return logits, value, acts


FEATURES = (
    288  # 3 x 3 x 32 after five stride-2 SAME convs of an 84 x 84 frame, or two of a 10 x 10 one
)
ENCODER_CONVS = {84: 5, 10: 2}  # frame size -> stride-2 SAME convs of 32 3x3 down to 3 x 3


class ForwardModel(nn.Module):
    """Encoder phi (5 x conv 32 3x3/2 SAME ReLU -> 288) and predictor
    F(phi(s_t), a_t) -> phi_hat(s_{t+1}).

    Paper Table "Neural network architecture of the forward model". MinAtar frames take two such
    convs (10 -> 5 -> 3), the same 288 features; vector observations an MLP encoder of that width.
    """

    num_actions: int
    mlp_hidden: tuple[int, ...] = (64, 64)

    def setup(self) -> None:
        self.encoder = _Encoder(self.mlp_hidden)
        self.pred_hidden = nn.Dense(256, kernel_init=_relu_init, bias_init=_zeros)
        self.pred_out = nn.Dense(
            FEATURES, kernel_init=nn.initializers.orthogonal(1.0), bias_init=_zeros
        )

    def encode(self, obs: jax.Array) -> jax.Array:
        return self.encoder(obs)

    def predict(self, phi: jax.Array, actions: jax.Array) -> jax.Array:
        x = jnp.concatenate([phi, jax.nn.one_hot(actions, self.num_actions)], axis=-1)
        return self.pred_out(nn.relu(self.pred_hidden(x)))

    def __call__(self, obs: jax.Array, actions: jax.Array) -> tuple[jax.Array, jax.Array]:
        phi = self.encode(obs)
        return phi, self.predict(phi, actions)


class _Encoder(nn.Module):
    mlp_hidden: tuple[int, ...]

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x = _preprocess(obs)
        if x.ndim == 4:
            if x.shape[1] not in ENCODER_CONVS:
                raise ValueError(f"no forward-model encoder for {x.shape[1]}x{x.shape[2]} frames")
            for _ in range(ENCODER_CONVS[x.shape[1]]):
                x = nn.relu(Conv(32, 3, 2, "SAME", kernel_init=_relu_init, bias_init=_zeros)(x))
            return x.reshape(x.shape[0], -1)
        for size in self.mlp_hidden:
            x = nn.relu(nn.Dense(size, kernel_init=_relu_init, bias_init=_zeros)(x))
        return nn.relu(nn.Dense(FEATURES, kernel_init=_relu_init, bias_init=_zeros)(x))
