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
def _maximum(x, y):
    """np.maximum for two float64 (NaN propagates)."""
    if x != x:
        return x
    if y != y:
        return y
    return x if x >= y else y


@njit(inline="always", **_OPTIONS)
def _minimum(x, y):
    """np.minimum for two float64 (NaN propagates)."""
    if x != x:
        return x
    if y != y:
        return y
    return x if x <= y else y


@njit("float64(float64[::1], int64, int64)", **_OPTIONS)
def _psum(a, start, n):
    """numpy's pairwise sum of a[start:start+n] (without the reduction's initial 0.0)."""
    if n < 8:
        res = -0.0
        for i in range(start, start + n):
            res += a[i]
        return res
    if n <= 128:
        r0, r1, r2, r3 = a[start], a[start + 1], a[start + 2], a[start + 3]
        r4, r5, r6, r7 = a[start + 4], a[start + 5], a[start + 6], a[start + 7]
        m = n - n % 8
        i = 8
        while i < m:
            k = start + i
            r0 += a[k]
            r1 += a[k + 1]
            r2 += a[k + 2]
            r3 += a[k + 3]
            r4 += a[k + 4]
            r5 += a[k + 5]
            r6 += a[k + 6]
            r7 += a[k + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[start + i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _psum(a, start, n2) + _psum(a, start + n2, n - n2)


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
    if n <= 128:
        r0, r1, r2, r3 = re[start], im[start], re[start + 1], im[start + 1]
        r4, r5, r6, r7 = re[start + 2], im[start + 2], re[start + 3], im[start + 3]
        m = n - n % 8
        i = 8
        while i < m:
            k = start + i // 2
            r0 += re[k]
            r1 += im[k]
            r2 += re[k + 1]
            r3 += im[k + 1]
            r4 += re[k + 2]
            r5 += im[k + 2]
            r6 += re[k + 3]
            r7 += im[k + 3]
            i += 8
        rr = (r0 + r2) + (r4 + r6)
        ri = (r1 + r3) + (r5 + r7)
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
