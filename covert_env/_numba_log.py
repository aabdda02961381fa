"""numpy's float32 natural logarithm, compiled: the same operations as numpy's SIMD loop, so
the compiled window build can take the log of the fading draws itself, bit for bit.

numpy (x86-64 with AVX2 and FMA3, or AVX512F) computes ``np.log`` of float32 arrays with a
rational approximation (``simd_log_FLOAT`` in numpy's ``loops_exponent_log.dispatch.c.src``,
coefficients from ``npy_simd_data.h``): x = 2^e m with m in (sqrt(1/2), sqrt(2)], then
P5(m - 1) / Q5(m - 1) by fused multiply-adds, then ``fma(e, ln 2, P/Q)``. :func:`log32`
does the same IEEE operations (LLVM's ``fma``, which is exact on every CPU) for positive
normal float32 values, the only ones the window build passes it (draws floored at 1e-30).

Other builds of numpy (other CPUs, a scalar libm loop) compute other last bits; so
:data:`MATCHES_NUMPY` is measured at import on a spread of the float32 values that occur,
and the simulator uses the compiled log only where it holds (else numpy's own log runs
first, as before). The exhaustive check over every float32 the draws can take is in
docs/performance.md ("Lazy windows").
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

_F = np.float32
_P = tuple(map(_F, (0.0, 9.999999999999998702752e-01, 2.112677543073053063722e+00, 1.480000633576506585156e+00,
                    3.808837741388407920751e-01, 2.589979117907922693523e-02)))
_Q = tuple(map(_F, (1.0, 2.612677543073109236779e+00, 2.453006071784736363091e+00, 9.864942958519418960339e-01,
                    1.546476374983906719538e-01, 5.875095403124574342950e-03)))
P0, P1, P2, P3, P4, P5 = _P
Q0, Q1, Q2, Q3, Q4, Q5 = _Q
_LOGE2 = _F(0.693147180559945309417)
_SQRT1_2 = _F(0.707106781186547524400844362104849039)
_ONE = _F(1.0)
#: the smallest value :func:`log32` is used on (the window build's floor of a zero draw)
FLOOR = _F(1e-30)


@intrinsic
def _fma32(typingctx, a, b, c):
    """a * b + c rounded once (LLVM's fma intrinsic)."""
    def codegen(context, builder, signature, args):
        return builder.fma(*args)
    return types.float32(types.float32, types.float32, types.float32), codegen


@intrinsic
def _bits(typingctx, x):
    """The bits of a float32, as uint32."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(32))
    return types.uint32(types.float32), codegen


@intrinsic
def _float(typingctx, b):
    """The float32 with these bits."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.FloatType())
    return types.float32(types.uint32), codegen


@njit("float32(float32)", cache=True, inline="always")
def log32(x):
    """ln x of a positive normal float32, as numpy's SIMD loop computes it."""
    b = _bits(x)
    e = np.float32(np.int32(b >> np.uint32(23)) - np.int32(126))
    m = _float((b & np.uint32(0x7FFFFF)) | np.uint32(126 << 23))  # in [1/2, 1)
    if m <= _SQRT1_2:
        m = m + m
        e = e - _ONE
    y = m - _ONE
    num = _fma32(_fma32(_fma32(_fma32(_fma32(P5, y, P4), y, P3), y, P2), y, P1), y, P0)
    den = _fma32(_fma32(_fma32(_fma32(_fma32(Q5, y, Q4), y, Q3), y, Q2), y, Q1), y, Q0)
    return _fma32(e, _LOGE2, num / den)


@njit("void(float32[::1], float32[::1])", cache=True)
def log_array(x, out):
    """:func:`log32` of each value of ``x`` (positive normal float32), into ``out``."""
    for i in range(x.shape[0]):
        out[i] = log32(x[i])


def check_values() -> np.ndarray:
    """The float32 values the import check compares: every 1021st float32 from
    :data:`FLOOR` to 64 (about 870,000, every binade and mantissa pattern), and the
    worst-rounded input numpy's comments name (0x3f486945)."""
    lo, hi = (int(np.array(v, _F).view(np.uint32)) for v in (FLOOR, 64.0))
    bits = np.append(np.arange(lo, hi + 1, 1021, dtype=np.uint32), np.uint32(0x3F486945))
    return bits.view(_F)


def matches_numpy(values: np.ndarray | None = None) -> bool:
    """Whether :func:`log32` gives numpy's ``np.log`` bit for bit on ``values`` (float32;
    None: :func:`check_values`)."""
    x = check_values() if values is None else np.ascontiguousarray(values, dtype=_F)
    out = np.empty_like(x)
    log_array(x, out)
    return bool(np.array_equal(out.view(np.uint32), np.log(x).view(np.uint32)))


#: whether the compiled log is numpy's on this machine (measured at import)
MATCHES_NUMPY: bool = matches_numpy()
