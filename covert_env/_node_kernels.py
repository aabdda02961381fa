"""The power-independent columns of every node's observation for a sensing window, compiled
with numba (:meth:`covert_env.observation.NodeObserver`, ``backend="numba"``; imported on first
use). The same IEEE operations as the numpy code there, in float64 where it is float64 and
float32 where it is float32, so the rows are the same bit for bit; no fast-math, no threads."""

from __future__ import annotations

import numpy as np
from numba import njit

_OPTIONS = dict(cache=True, nogil=True, error_model="numpy")


@njit(inline="always", **_OPTIONS)
def _clip(x, low, high):
    """np.minimum(np.maximum(x, low), high), NaN propagating."""
    if x != x:
        return x
    x = x if x >= low else low
    return x if x <= high else high


@njit(**_OPTIONS)
def node_block(required_action, required_dbm, own_xy, forecast, nodes, gain_db, limit_km, margin_offset,
               margin_low, margin_high, cols, block):
    """Columns ``cols`` = (required_action, required_power_dbm_over_10, own_xy (2), forecast_age,
    uav_offset_km (2L), uav_margin_db_over_10 (L)) of ``block`` (B, S, N, D) float32."""
    B, S, N, _ = block.shape
    L = forecast.shape[2]
    c_act, c_req, c_xy, c_age, c_off, c_margin = cols[0], cols[1], cols[2], cols[3], cols[4], cols[5]
    ten = np.float32(10.0)
    for b in range(B):
        for s in range(S):
            age = np.float32(s) / np.float32(S)
            for n in range(N):
                row = block[b, s, n]
                row[c_act] = required_action[b, s, n]
                row[c_req] = required_dbm[b, s, n] / ten
                row[c_xy] = np.float32(own_xy[b, n, 0])
                row[c_xy + 1] = np.float32(own_xy[b, n, 1])
                row[c_age] = age
                for l in range(L):
                    for c in range(2):
                        rel = _clip((forecast[b, s, l, c] - nodes[b, n, c]) / 1000.0, -limit_km, limit_km)
                        row[c_off + 2 * l + c] = np.float32(rel)
                    margin = gain_db[b, s, l, n] + margin_offset
                    row[c_margin + l] = _clip(margin, margin_low, margin_high) / ten

