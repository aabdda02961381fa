"""The observation's dense threshold matrices (:func:`covert_env.kernels.dense_pairs`), compiled
with numba: a kernel of :mod:`covert_env._numba_kernels`, in a file of its own (no other
kernel calls it, so numba's cache of each file stays valid on its own). The same values
as the numpy reference bit for bit: each is a pair value clipped, then divided."""

from __future__ import annotations

import numpy as np
from numba import njit

_OPTIONS = dict(cache=True, nogil=True, error_model="numpy")


@njit("float32(float32, float32, float32)", inline="always", **_OPTIONS)
def _clip_pair(x, low, high):
    """numpy's ``minimum(maximum(x, low), high)`` for a pair value (NaN stays NaN)."""
    x = low if x < low else x
    return high if x > high else x


#: up to this many nodes a dense matrix (N^2 float32) stays in the first-level cache, where
#: writing each pair's row and column entries at once is fastest; above, rows then a mirror
_SCATTER_NODES = 80


@njit(["void(float32[::1], float32[:, ::1], float32, float32, float32)",
       "void(float32[::1], float32[:, :], float32, float32, float32)"], inline="never", **_OPTIONS)
def _dense_scatter(v, o, low, high, divisor):
    """One sub-env's matrix, each pair written to (i, k) and (k, i) at once (o in cache)."""
    N = o.shape[0]
    scale = divisor != np.float32(1.0)  # x / 1 is x: the central observation divides by nothing
    p = 0
    for i in range(N):
        n = N - i - 1
        src = v[p : p + n]
        if scale:
            for q in range(n):
                y = _clip_pair(src[q], low, high) / divisor
                o[i, i + 1 + q] = y
                o[i + 1 + q, i] = y
        else:
            for q in range(n):
                y = _clip_pair(src[q], low, high)
                o[i, i + 1 + q] = y
                o[i + 1 + q, i] = y
        p += n


@njit(["void(float32[::1], float32[:, ::1], float32, float32, float32)",
       "void(float32[::1], float32[:, :], float32, float32, float32)"], inline="never", **_OPTIONS)
def _dense_mirror(v, o, low, high, divisor):
    """One sub-env's matrix: the upper triangle row by row (contiguous), then the lower mirrored."""
    N = o.shape[0]
    scale = divisor != np.float32(1.0)
    p = 0
    for i in range(N):
        n = N - i - 1
        src, dst = v[p : p + n], o[i, i + 1 :]
        if scale:
            for q in range(n):
                dst[q] = _clip_pair(src[q], low, high) / divisor
        else:
            for q in range(n):
                dst[q] = _clip_pair(src[q], low, high)
        p += n
    for i in range(N):
        for k in range(i):
            o[i, k] = o[k, i]


@njit(["void(float32[:, :, ::1], int64, int64, float32, float32, float32, float32[:, :, ::1])",
       "void(float32[:, :, ::1], int64, int64, float32, float32, float32, float32[:, :, :])"], **_OPTIONS)
def dense_pairs(pairs, row, first, low, high, divisor, out):
    """As the reference: the upper triangle from the pairs (contiguous), each value also
    written into the lower triangle (small N), or the lower mirrored from the upper after."""
    B, N = out.shape[0], out.shape[1]
    P = N * (N - 1) // 2
    for b in range(B):
        v, o = pairs[row, first + b], out[b]
        x = _clip_pair(v[P], low, high)  # as np.maximum, then np.minimum (NaN stays NaN)
        diagonal = x / divisor if divisor != np.float32(1.0) else x
        for i in range(N):
            o[i, i] = diagonal
        if N <= _SCATTER_NODES:
            _dense_scatter(v, o, low, high, divisor)
        else:
            _dense_mirror(v, o, low, high, divisor)
