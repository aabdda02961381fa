"""The bound check of :func:`predictors.tracking.limits.violations`, compiled with numba: one pass
along each UAV's forecast instead of numpy's temporaries of every step of every UAV.

The same IEEE operations in the same order as the numpy reference (steps as differences,
squared lengths as x*x + y*y (+ z*z), the heading test as a dot product against the bound's
cosine times the square root of the two squared lengths), so the flags are the same; a UAV
stops at its first broken bound, which cannot change an "any". No fast-math, no threads.
"""

from __future__ import annotations

import math

from numba import njit

from predictors.tracking._numpy_order import _OPTIONS


@njit(**_OPTIONS)
def violations(start, forecast, max_step_sq, min_step_sq, cos_bound, out):
    """out[b, l] = whether the forecast (B, T, L, 3) from ``start`` (B, L, 3) breaks the speed bound
    (a squared 3-D step above ``max_step_sq``) or the turn bound (two consecutive steps each above
    ``min_step_sq`` whose horizontal dot product is below ``cos_bound`` times their lengths)."""
    B, T, L, _ = forecast.shape
    for b in range(B):
        for j in range(L):
            px, py, pz = start[b, j, 0], start[b, j, 1], start[b, j, 2]
            qx, qy, q_planar, q_long = 0.0, 0.0, 0.0, False
            bad = False
            for t in range(T):
                x, y, z = forecast[b, t, j, 0], forecast[b, t, j, 1], forecast[b, t, j, 2]
                sx, sy, sz = x - px, y - py, z - pz
                planar = sx * sx
                planar += sy * sy
                full = planar + sz * sz
                if full > max_step_sq:
                    bad = True
                    break
                long = full > min_step_sq
                if long and q_long:  # (q_long is False at t = 0)
                    dot = sx * qx
                    dot += sy * qy
                    if dot < cos_bound * math.sqrt(planar * q_planar):
                        bad = True
                        break
                qx, qy, q_planar, q_long = sx, sy, planar, long
                px, py, pz = x, y, z
            out[b, j] = bad
