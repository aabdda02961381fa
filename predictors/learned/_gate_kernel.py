"""The track part of :func:`predictors.learned.gate.gate_features`, compiled with numba.

One loop per UAV with no temporaries: the numpy reference spends most of its time
in per-call overhead at the batch sizes of a forecast. The same float32 arithmetic
(differences in float64 first, then float32); sums run in order rather than numpy's
pairwise blocks and atan2/log10 come from the C library, so the two agree to float32
rounding (tested), not bit for bit. Compiled code is cached on disk (``cache=True``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit("void(float64[:, :, :, ::1], float32[:, :, ::1])", cache=True, nogil=True, error_model="numpy")
def track_features(tracks, out):  # pragma: no cover - compiled
    B, H, L, _ = tracks.shape
    n = H - 1
    m = H - 2
    inc = np.empty(m, np.float32)
    step = np.empty(n, np.float32)
    for b in range(B):
        for l in range(L):
            px = np.float32(0.0)
            py = np.float32(0.0)
            for k in range(n):
                dx = np.float32(tracks[b, k + 1, l, 0] - tracks[b, k, l, 0])
                dy = np.float32(tracks[b, k + 1, l, 1] - tracks[b, k, l, 1])
                step[k] = np.float32(math.sqrt(dx * dx + dy * dy))
                if k > 0:
                    inc[k - 1] = np.float32(math.atan2(px * dy - py * dx, px * dx + py * dy))
                px = dx
                py = dy
            s = np.float32(0.0)
            for k in range(m):
                s += inc[k]
            mean_inc = s / np.float32(m)
            s = np.float32(0.0)
            c = np.float32(0.0)
            for k in range(m):
                d = inc[k] - mean_inc
                s += d * d
                if k > 0:
                    c += abs(inc[k] - inc[k - 1])
            spread = np.float32(math.sqrt(s / np.float32(m)))
            change = c / np.float32(m - 1)
            s = np.float32(0.0)
            for k in range(n):
                s += step[k]
            mean_step = s / np.float32(n)
            s = np.float32(0.0)
            for k in range(n):
                d = step[k] - mean_step
                s += d * d
            rel = np.float32(math.sqrt(s / np.float32(n))) / max(mean_step, np.float32(1e-6))
            out[b, l, 0] = abs(mean_inc) * np.float32(10.0)
            out[b, l, 1] = np.float32(math.log10(max(spread, np.float32(1e-5)))) + np.float32(3.0)
            out[b, l, 2] = np.float32(math.log10(max(change, np.float32(1e-5)))) + np.float32(3.0)
            out[b, l, 3] = np.float32(math.log10(max(rel, np.float32(1e-5)))) + np.float32(3.0)
            if L == 1:
                out[b, l, 4] = np.float32(2.0)
            else:
                best = np.inf
                for j in range(L):
                    if j != l:
                        ex = tracks[b, H - 1, j, 0] - tracks[b, H - 1, l, 0]
                        ey = tracks[b, H - 1, j, 1] - tracks[b, H - 1, l, 1]
                        best = min(best, ex * ex + ey * ey)
                v = 0.5 * math.log10(max(best, 100.0)) - 2.0
                out[b, l, 4] = np.float32(min(max(v, -1.0), 2.0))
