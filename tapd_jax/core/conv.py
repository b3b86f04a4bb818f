"""2-D convolution for the networks: XLA's own on accelerators, a matmul formulation on the CPU.

Why: on the CPU, XLA's convolution *gradients* (the backward-filter and backward-input passes)
run on one thread, and they were most of an A2C update (docs/benchmarks.md). The same
convolution written as space-to-depth, one dense matmul and a sum of shifted slices uses only ops
XLA's CPU backend runs fast on every core, and its autodiff is the same few ops transposed.

The formulation, for a VALID convolution of kernel k and stride s (SAME is padding first):
  1. pad the kernel with zero taps to kp = ceil(k / s) * s, so kp is a multiple of s;
  2. space-to-depth: s x s blocks of the input become channels, [N, H/s, W/s, s*s*C], and the
     kernel becomes a stride-1 kernel of q = kp / s taps a side on s*s*C channels;
  3. one matmul of every input position with every tap: Z = X @ W, [N, H/s, W/s, q*q, F];
  4. y[a, b] = sum over taps (i, j) of Z[a + i, b + j, tap (i, j)]: q*q shifted slices, summed.
Steps 3-4 write q*q*F numbers per position. Where k*k*C is smaller (few input channels: the
forward model's first layer), the k*k strided slices of the input, concatenated (im2col), are the
smaller tensor, and one matmul of those patches with the kernel gives y directly. The CPU is
memory-bound at these sizes, so the smaller intermediate is the faster one.
Same parameters (kernel [k, k, C, F] HWIO, bias [F]) and same numbers as `flax.linen.Conv` up to
float rounding; `tests/test_conv.py` checks values and gradients against `lax.conv_general_dilated`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

IMPLEMENTATIONS = ("auto", "xla", "matmul")


def _output_and_padding(size: int, k: int, s: int, padding: str) -> tuple[int, int]:
    """Output length and low-side padding of one spatial dimension (XLA's SAME: the extra pad
    goes high)."""
    if padding == "VALID":
        if size < k:
            raise ValueError(
                f"input of {size} is smaller than the kernel ({k}) of a VALID convolution"
            )
        return (size - k) // s + 1, 0
    if padding == "SAME":
        out = -(-size // s)
        return out, max((out - 1) * s + k - size, 0) // 2
    raise ValueError(f"padding must be 'VALID' or 'SAME', got {padding!r}")


def conv2d_matmul(x: jax.Array, kernel: jax.Array, stride: int, padding: str) -> jax.Array:
    """x [N, H, W, C] (NHWC), kernel [k, k, C, F] (HWIO) -> [N, OH, OW, F], by the formulation
    above."""
    n, h, w, c = x.shape
    k, k2, c_in, f = kernel.shape
    if k != k2 or c_in != c:
        raise ValueError(
            f"kernel {kernel.shape} does not fit a square convolution of input {x.shape}"
        )
    s = stride
    (oh, top), (ow, left) = (
        _output_and_padding(h, k, s, padding),
        _output_and_padding(w, k, s, padding),
    )
    kp = -(-k // s) * s  # kernel size padded up to a multiple of the stride
    q = kp // s  # taps a side after space-to-depth

    def fit(
        x, need_h, need_w
    ):  # pad (SAME, and zeros under added taps) or crop (rows no output reads)
        x = jnp.pad(
            x, ((0, 0), (top, max(need_h - h - top, 0)), (left, max(need_w - w - left, 0)), (0, 0))
        )
        return x[:, :need_h, :need_w]

    if (
        k * k * c < q * q * f
    ):  # im2col: the k*k strided slices, concatenated, are the smaller tensor
        x = fit(x, (oh - 1) * s + k, (ow - 1) * s + k)
        rows, cols = (oh - 1) * s + 1, (ow - 1) * s + 1
        patches = jnp.concatenate(
            [x[:, i : i + rows : s, j : j + cols : s] for i in range(k) for j in range(k)], axis=-1
        )
        return (patches.reshape(n * oh * ow, k * k * c) @ kernel.reshape(k * k * c, f)).reshape(
            n, oh, ow, f
        )

    need_h, need_w = (oh - 1) * s + kp, (ow - 1) * s + kp  # a multiple of s
    x = fit(x, need_h, need_w)
    if kp != k:
        kernel = jnp.pad(kernel, ((0, kp - k), (0, kp - k), (0, 0), (0, 0)))
    hq, wq, cq = need_h // s, need_w // s, s * s * c
    if s > 1:  # space-to-depth: (row block, col block, row in block, col in block, channel)
        x = x.reshape(n, hq, s, wq, s, c).transpose(0, 1, 3, 2, 4, 5).reshape(n, hq, wq, cq)
        kernel = kernel.reshape(q, s, q, s, c, f).transpose(0, 2, 1, 3, 4, 5).reshape(q, q, cq, f)
    # one matmul: every position times every tap, [N*hq*wq, cq] @ [cq, q*q*F]
    taps = kernel.reshape(q * q, cq, f).transpose(1, 0, 2).reshape(cq, q * q * f)
    z = (x.reshape(n * hq * wq, cq) @ taps).reshape(n, hq, wq, q * q, f)
    return sum(z[:, i : i + oh, j : j + ow, i * q + j] for i in range(q) for j in range(q))


def conv2d_xla(x: jax.Array, kernel: jax.Array, stride: int, padding: str) -> jax.Array:
    return jax.lax.conv_general_dilated(
        x, kernel, (stride, stride), padding, dimension_numbers=("NHWC", "HWIO", "NHWC")
    )


def conv2d(
    x: jax.Array, kernel: jax.Array, stride: int, padding: str, impl: str = "auto"
) -> jax.Array:
    """The convolution the networks use: "auto" is "matmul" on the CPU and "xla" elsewhere (cuDNN
    is faster than any rewrite on a GPU). Decided when the function is traced."""
    if impl not in IMPLEMENTATIONS:
        raise ValueError(f"conv implementation must be one of {IMPLEMENTATIONS}, got {impl!r}")
    if impl == "auto":
        impl = "matmul" if jax.default_backend() == "cpu" else "xla"
    return (conv2d_matmul if impl == "matmul" else conv2d_xla)(x, kernel, stride, padding)


class Conv(nn.Module):
    """A square 2-D convolution with bias; the parameters (`kernel` [k, k, C, F], `bias` [F]) are
    named and shaped as `flax.linen.Conv`'s, so checkpoints do not depend on the implementation."""

    features: int
    kernel_size: int
    stride: int = 1
    padding: str = "VALID"
    kernel_init: Callable[..., Any] = nn.initializers.lecun_normal()
    bias_init: Callable[..., Any] = nn.initializers.zeros_init()
    impl: str = "auto"

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        k = self.kernel_size
        kernel = self.param("kernel", self.kernel_init, (k, k, x.shape[-1], self.features))
        bias = self.param("bias", self.bias_init, (self.features,))
        return conv2d(x, kernel, self.stride, self.padding, self.impl) + bias
