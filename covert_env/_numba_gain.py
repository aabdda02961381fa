"""The central observation's air-ground gains of a sensing window in one compiled pass
(:meth:`covert_env.observation.CentralObserver`, ``backend="numba"``, air path-loss exponent
2; imported on first use): squared distance, ``min(1 / g, 1e20)`` in float32, numpy's float32
``ln`` (:func:`covert_env._numba_log.log32`), the dB scale and the clip, per value, with no
temporaries. The numpy path computes the same with four calls (squared distances, the
argument, ``np.log``, the scale and clip); every operation here is the same IEEE operation,
so the blocks are equal bit for bit.

``log32`` is numpy's SIMD algorithm for positive normal float32 values. The gains' arguments
reach 1e20, beyond the range the window build's import check covers, so :data:`USABLE`
checks them too (a spread of float32 values from the smallest normal to 1e20); a block that
holds a value outside ``log32``'s domain (a subnormal: a UAV within 1e-19 m of a node) is
left to the numpy path, which the caller runs when :func:`gain_db_block` returns False."""

from __future__ import annotations

import numpy as np
from numba import njit

from . import _numba_log
from ._numba_log import log32

_OPTIONS = dict(cache=True, nogil=True, error_model="numpy")
_F = np.float32
_TINY = _F(np.finfo(np.float32).tiny)  # the smallest normal float32
_DB_PER_NEPER = np.float32(-10.0 / np.log(10.0))  # covert_env.kernels.DB_PER_NEPER


@njit("boolean(float64[:, :, :, ::1], float64[:, :, ::1], int64, int64, float32, float32, float32[:, :, :, ::1])",
      **_OPTIONS)
def gain_db_block(forecast, nodes, lo, hi, low, high, out):
    """Gains in dB of the forecast UAV positions ``forecast[lo:hi]`` (S, B, L, 3) to the
    nodes (B, N, 3), clipped to [low, high], into ``out[lo:hi]`` (S, B, L, N) float32 (both
    step-major, as the window and the observation's block store them); False (``out``
    partly written) when a value is outside ``log32``'s domain. Two loops per row without
    branches, so both vectorise."""
    S, B, L, N = out.shape
    xyz = np.empty((3, N))
    normal = True
    for b in range(B):
        for i in range(N):
            xyz[0, i], xyz[1, i], xyz[2, i] = nodes[b, i, 0], nodes[b, i, 1], nodes[b, i, 2]
        nx, ny, nz = xyz[0], xyz[1], xyz[2]
        for s in range(lo, hi):
            for l in range(L):
                ux, uy, uz = forecast[s, b, l, 0], forecast[s, b, l, 1], forecast[s, b, l, 2]
                o = out[s, b, l]
                for i in range(N):
                    dx, dy, dz = ux - nx[i], uy - ny[i], uz - nz[i]
                    d2 = 0.0 + dx * dx  # covert_env.kernels.squared_distance
                    d2 = d2 + dy * dy
                    d2 = d2 + dz * dz
                    inverse = 1.0 / (1.0 / d2)  # gain_db_argument: g = 1 / d^2, then 1 / g
                    a = _F(1e20 if inverse >= 1e20 else inverse)
                    normal &= (a >= _TINY) | (a == _F(0.0))  # a subnormal: numpy's log takes another path
                    o[i] = a
                for i in range(N):
                    a = o[i]
                    x = log32(a if a > _F(0.0) else _TINY) * _DB_PER_NEPER  # scale_clip: maximum, then minimum
                    x = low if x <= low else x
                    x = high if x >= high else x
                    o[i] = high if a == _F(0.0) else x  # ln 0 = -inf, scaled to +inf: the high end
    return normal


def check_values() -> np.ndarray:
    """The float32 values the import check compares: every 4093rd float32 from the smallest
    normal to 1e20 (every binade, a spread of mantissas), and 1e20 itself."""
    lo, hi = (int(np.array(v, _F).view(np.uint32)) for v in (_TINY, 1e20))
    return np.append(np.arange(lo, hi + 1, 4093, dtype=np.uint32), np.uint32(hi)).view(_F)


#: whether the compiled log is numpy's on the gains' arguments on this machine (measured at import)
USABLE: bool = _numba_log.MATCHES_NUMPY and _numba_log.matches_numpy(check_values())
