"""numpy's arithmetic in numba, operation for operation, for the compiled tracker
(:mod:`predictors.tracking._tracker_kernels`): complex products as numpy's loops compute them
(``fused``: with fused multiply-adds, as numpy's AVX2/AVX-512 loops do; else the plain
formula), complex division as numpy's (Smith's method), np.maximum/np.minimum/np.argmax with
numpy's NaN rules, and numpy's pairwise summation (real, and complex as ``CDOUBLE_pairwise_sum``)."""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from covert_env._numba_kernels import _pairwise_sum as _psum  # noqa: F401  numpy's pairwise sum of a[start:start+n]

_OPTIONS = dict(cache=True, nogil=True, error_model="numpy")


@intrinsic
def _fma(typingctx, x, y, z):
    """x * y + z with one rounding (LLVM's fma intrinsic)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return sig, codegen


@njit(inline="always", **_OPTIONS)
def _cmul(ar, ai, br, bi, fused):
    """numpy's complex product (ar + i ai)(br + i bi), operands in numpy's order."""
    if fused:
        return _fma(ar, br, -(ai * bi)), _fma(ar, bi, ai * br)
    return ar * br - ai * bi, ar * bi + ai * br


@njit(inline="always", **_OPTIONS)
def _cdiv(nr, ni, dr, di):
    """numpy's complex division (loops.c.src, Smith's method)."""
    adr, adi = abs(dr), abs(di)
    if adr >= adi:
        if adr == 0.0 and adi == 0.0:
            return nr / adr, ni / adr
        rat = di / dr
        scl = 1.0 / (dr + di * rat)
        return (nr + ni * rat) * scl, (ni - nr * rat) * scl
    rat = dr / di
    scl = 1.0 / (di + dr * rat)
    return (nr * rat + ni) * scl, (ni * rat - nr) * scl


@njit(inline="always", **_OPTIONS)
def _extreme(x, y, larger):
    """np.maximum (``larger``) or np.minimum of two float64: NaN propagates, a tie gives x."""
    if x != x:
        return x
    if y != y:
        return y
    keep = x >= y if larger else x <= y
    return x if keep else y


@njit(inline="always", **_OPTIONS)
def _maximum(x, y):
    return _extreme(x, y, True)


@njit(inline="always", **_OPTIONS)
def _minimum(x, y):
    return _extreme(x, y, False)


@njit("UniTuple(float64, 2)(float64[::1], float64[::1], int64, int64)", **_OPTIONS)
def _cpsum(re, im, start, count):
    """numpy's pairwise sum of complex values (CDOUBLE_pairwise_sum over 2 count doubles)."""
    n = 2 * count
    if n < 8:
        rr, ri = -0.0, -0.0
        for i in range(start, start + count):
            rr += re[i]
            ri += im[i]
        return rr, ri
    if n <= 128:  # 4 accumulators per part, one for each of 4 consecutive values
        acc_r, acc_i = re[start : start + 4].copy(), im[start : start + 4].copy()
        m = n - n % 8
        i = 8
        while i < m:
            k = start + i // 2
            for q in range(4):
                acc_r[q] += re[k + q]
                acc_i[q] += im[k + q]
            i += 8
        rr = (acc_r[0] + acc_r[1]) + (acc_r[2] + acc_r[3])
        ri = (acc_i[0] + acc_i[1]) + (acc_i[2] + acc_i[3])
        while i < n:
            rr += re[start + i // 2]
            ri += im[start + i // 2]
            i += 2
        return rr, ri
    n2 = n // 2
    n2 -= n2 % 8
    ar, ai = _cpsum(re, im, start, n2 // 2)
    br, bi = _cpsum(re, im, start + n2 // 2, (n - n2) // 2)
    return ar + br, ai + bi


@njit(**_OPTIONS)
def _rowmax(x):
    """np.max of a 1-D array (NaN propagates)."""
    best = x[0]
    for i in range(1, x.shape[0]):
        best = _maximum(best, x[i])
    return best


@njit(**_OPTIONS)
def _argmax(x):
    """np.argmax of a 1-D float array: the first maximum, or the first NaN."""
    best, at = x[0], 0
    if best != best:
        return 0
    for i in range(1, x.shape[0]):
        if not x[i] <= best:
            best, at = x[i], i
            if best != best:
                break
    return at


@njit(**_OPTIONS)
def complex_products(ar, ai, br, bi, fused, out):
    """(ar + i ai)(br + i bi) elementwise by :func:`_cmul` (the probe against numpy's product)."""
    for i in range(out.shape[0]):
        re, im = _cmul(ar[i], ai[i], br[i], bi[i], fused)
        out[i] = complex(re, im)
