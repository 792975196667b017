"""Bit-packed XNOR-popcount convolution (numba), to measure what binary layers give on a CPU.

A binary convolution of +-1 activations with +-1 weights is, per output,
sum over taps of (C - 2 popcount(a XOR w)), with activations and weights packed 64
channels to a uint64 word (bit set = +1; unused bits 0 in both, so they never count).
:func:`xnor_conv2d` returns exactly ``conv2d(binary_sign(x), binary_sign(w))`` as
int32 (stride 1, no padding, like the event model's convolutions); the per-channel
weight scale and the batch norm that follows are an affine per channel, not included.

The kernel keeps the output channels innermost, so that LLVM vectorises the
XOR-popcount-add over them (AVX-512 VPOPCNTQ where the CPU has it).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from eva_ros.errors import ConfigError


@intrinsic
def _popcount64(typingctx: Any, x: Any) -> tuple[Any, Callable[..., Any]]:
    """LLVM's ctpop on a uint64 (numba's typing context and types in, a signature and
    its code generator out)."""
    sig = types.uint64(types.uint64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        fn = builder.module.declare_intrinsic('llvm.ctpop', [ir.IntType(64)])
        return builder.call(fn, args)

    return sig, codegen


@numba.njit(cache=True, nogil=True)
def _pack_chw(x: np.ndarray, out: np.ndarray) -> None:
    """(C, H, W) float -> (H, W, words) uint64, bit c of word c // 64 set where x >= 0."""
    c_n, h_n, w_n = x.shape
    out[:] = 0
    for c in range(c_n):
        word, bit = c // 64, np.uint64(1) << np.uint64(c % 64)
        for y in range(h_n):
            for xx in range(w_n):
                if x[c, y, xx] >= 0:
                    out[y, xx, word] |= bit


@numba.njit(cache=True, nogil=True)
def _xnor_conv(a: np.ndarray, wt: np.ndarray, channels: int, kh: int, kw: int,
               out: np.ndarray) -> None:
    """a (H, W, words), wt (kh * kw * words, O) -> out (O, H - kh + 1, W - kw + 1)."""
    h_n, w_n, words = a.shape
    o_n = wt.shape[1]
    oh, ow = h_n - kh + 1, w_n - kw + 1
    mism = np.zeros(o_n, np.uint64)
    full = np.int64(kh * kw * channels)
    for y in range(oh):
        for x in range(ow):
            mism[:] = 0
            t = 0
            for ky in range(kh):
                for kx in range(kw):
                    for wd in range(words):
                        av = a[y + ky, x + kx, wd]
                        for o in range(o_n):
                            # numba supplies the typing context of an intrinsic itself
                            mism[o] += _popcount64(av ^ wt[t, o])  # type: ignore[call-arg]
                        t += 1
            for o in range(o_n):
                out[o, y, x] = full - 2 * np.int64(mism[o])


def words_for(channels: int) -> int:
    """uint64 words per pixel for ``channels`` channels."""
    return (channels + 63) // 64


def pack_activations(x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """(C, H, W) float -> (H, W, words) uint64 sign bits (bit set where x >= 0).

    Raises:
        ConfigError: ``x`` is not 3-D, or ``out`` has the wrong shape or dtype.
    """
    if x.ndim != 3:
        raise ConfigError(f'pack_activations needs (C, H, W), got shape {x.shape}')
    c, h, w = x.shape
    shape = (h, w, words_for(c))
    if out is None:
        out = np.empty(shape, np.uint64)
    elif out.shape != shape or out.dtype != np.uint64:
        raise ConfigError(f'pack_activations out must be uint64 {shape}, got {out.dtype} '
                          f'{out.shape}')
    _pack_chw(np.ascontiguousarray(x), out)
    return out


def pack_weights(w: np.ndarray) -> np.ndarray:
    """(O, C, kh, kw) float -> (kh * kw * words, O) uint64 sign bits, taps row-major.

    Raises:
        ConfigError: ``w`` is not 4-D.
    """
    if w.ndim != 4:
        raise ConfigError(f'pack_weights needs (O, C, kh, kw), got shape {w.shape}')
    o, c, kh, kw = w.shape
    words = words_for(c)
    per_out = np.empty((o, kh, kw, words), np.uint64)
    for i in range(o):
        per_out[i] = pack_activations(np.ascontiguousarray(w[i]))  # (C, kh, kw) like an image
    return np.ascontiguousarray(per_out.reshape(o, -1).T)


def xnor_conv2d(a: np.ndarray, wt: np.ndarray, channels: int, kernel: tuple[int, int],
                out: np.ndarray | None = None) -> np.ndarray:
    """Binary convolution of packed activations ``a`` (H, W, words) with packed weights
    ``wt`` (kh * kw * words, O): int32 (O, H - kh + 1, W - kw + 1), equal to
    ``conv2d(binary_sign(x), binary_sign(w))``.

    Raises:
        ConfigError: shapes that do not fit together.
    """
    kh, kw = kernel
    h, w, words = a.shape
    if words != words_for(channels) or wt.shape[0] != kh * kw * words:
        raise ConfigError(f'packed shapes do not fit: activations {a.shape}, weights '
                          f'{wt.shape}, channels {channels}, kernel {kernel}')
    shape = (wt.shape[1], h - kh + 1, w - kw + 1)
    if out is None:
        out = np.empty(shape, np.int32)
    _xnor_conv(a, wt, channels, kh, kw, out)
    return out
