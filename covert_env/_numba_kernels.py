"""The kernels of :mod:`covert_env.kernels`, compiled with numba (imported on first use).

Each function has the numpy reference's name, arguments and results, and does the same
IEEE operations in the same order: float32 where the reference is float32, sums over
nodes in numpy's pairwise order (:func:`_pairwise_sum`), no fast-math, no threads. One
explicit signature per kernel, compiled when this module is imported and cached on disk.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.cpython.unsafe.numbers import trailing_zeros

from ._numba_log import FLOOR as _LOG_FLOOR
from ._numba_log import MATCHES_NUMPY, log32
from ._numba_random import MATCHES_NUMPY as _DRAWS_MATCH
from . import _numba_random as _random  # its inline draw helpers (not names here: no cache stats of their own)
from ._numba_random import fill as fill_draws  # noqa: F401 (the window builder's)
from ._numba_random import skip as skip_draws  # noqa: F401
from ._numba_random import state_addresses as draw_addresses  # noqa: F401
from ._numba_dense import dense_pairs  # noqa: F401 (a kernel of this module: no other kernel calls it)

NAME = "numba"
#: window_thresholds may take the log of the draws itself: its log is numpy's here, bit for bit
FUSED_LOG: bool = MATCHES_NUMPY
#: the window builder may draw the fading of PCG64 generators here (fill_draws, skip_draws,
#: window_thresholds_drawn): the draws are numpy's here, bit for bit, and leave numpy's state
COMPILED_DRAWS: bool = _DRAWS_MATCH

_OPTIONS = dict(cache=True, nogil=True, error_model="numpy")
_INF32 = np.float32(np.inf)
_DB_PER_NEPER = np.float32(-10.0 / np.log(10.0))  # covert_env.kernels.DB_PER_NEPER


@njit("float64(float64[::1], int64, int64)", **_OPTIONS)
def _pairwise_sum(a, start, n):
    """numpy's pairwise summation of ``a[start:start+n]`` (loops_utils.h.src), the order
    ``np.add.reduce`` uses along a contiguous axis: 8 accumulators up to 128 values, halves above."""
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
    return _pairwise_sum(a, start, n2) + _pairwise_sum(a, start + n2, n - n2)


@njit("void(float32[::1], float32[::1], float32[::1])", inline="never", **_OPTIONS)
def _insert_level(here, lower, t):
    """``here <- max(lower, min(here, t))`` elementwise (a loop the compiler vectorises)."""
    for s in range(here.shape[0]):
        h, v = here[s], t[s]
        low = h if h < v else v
        down = lower[s]
        here[s] = down if down > low else low


@njit("void(float32[:, ::1], int64, int64, int64, float32[:, ::1], float32[:, ::1])", **_OPTIONS)
def _select(pairs_t, n, N, C, best, required):
    """tau_i(C) of every node at n steps: the C-th smallest of the node's link thresholds,
    from ``pairs_t[:, :n]`` (P, >= n) (pair p's threshold at each step), into ``required``
    (n, N). ``best[c, :n]`` (c = 1 .. C) holds the c-th smallest so far at each step and
    ``best[0]`` is -inf; one more value t becomes, at every step at once,
    ``best[c] <- max(best[c-1], min(best[c], t))`` for c = C .. 1: a sorted insertion
    without branches that keeps the C smallest. Values are only compared, never
    computed, so the result is exactly the reference's partition."""
    best[0, :] = -_INF32
    for i in range(N):
        best[1:, :] = _INF32  # the diagonal's +inf is in every row
        for k in range(N):
            if k != i:
                a, z = (k, i) if k < i else (i, k)
                t = pairs_t[a * (2 * N - a - 1) // 2 + z - a - 1, :n]
                for c in range(C, 0, -1):
                    _insert_level(best[c, :n], best[c - 1, :n], t)
        for s in range(n):
            required[s, i] = best[C, s]


#: tau_i(C) runs on up to this many (sub-env, step) columns at once: long vector loops however short a
#: block (two sub-envs of a window's 72-step block; wider paid less per insertion at N = 25 and 100 alike)
_SELECT_WIDTH = 144
#: ... and on no more columns than keep the transposed thresholds within this size (one sub-env's block
#: at the least), so large networks do not allocate a larger temporary than before
_SELECT_BYTES = 2**23


@njit("void(float32[:, :, ::1], int64[::1], float32[:, ::1], int64, float32[:, :, ::1], int64, int64, int64, boolean, "
      "float32[:, :, ::1])", **_OPTIONS)
def _window_rows(values, addresses, mean_dbm, links_needed, threshold, first, first_step, m, take_log, required):
    """:func:`window_thresholds` of n sub-envs' m steps from their draws ``values`` (n, m, P),
    or, when ``addresses`` is not empty, drawn here (numpy's float32 exponential draws of
    generator b, step-major, :mod:`covert_env._numba_random`) into one row at a time, so
    the draws never leave the cache; tau_i(C) of G sub-envs' m steps in one selection
    (columns b-major)."""
    drawing = addresses.shape[0] > 0
    n = addresses.shape[0] if drawing else values.shape[0]
    P = mean_dbm.shape[1]
    N = required.shape[2]
    G = max(1, min(n, _SELECT_WIDTH // m, _SELECT_BYTES // (4 * P * m)))
    pairs_t = np.empty((P, G * m), dtype=np.float32)
    best = np.empty((links_needed + 1, G * m), dtype=np.float32)
    tau = np.empty((G * m, N), dtype=np.float32)
    v = np.empty(P, dtype=np.float32)
    lo, hi, inc_lo, inc_hi, has, word = np.uint64(0), np.uint64(0), np.uint64(0), np.uint64(0), False, np.uint32(0)
    for g0 in range(0, n, G):
        g = min(G, n - g0)
        for q in range(g):
            b = g0 + q
            mean = mean_dbm[b]
            if drawing:
                lo, hi, inc_lo, inc_hi, has, word = _random.load_state(addresses[b])
            for s in range(m):
                row = threshold[first_step + s, first + b]
                if drawing:
                    for p in range(P):
                        v[p], lo, hi, has, word, _ = _random.exponential(lo, hi, inc_lo, inc_hi, has, word)
                else:
                    v = values[b, s]
                if take_log:
                    for p in range(P):
                        x = v[p]
                        row[p] = log32(_LOG_FLOOR if x < _LOG_FLOOR else x) * _DB_PER_NEPER + mean[p]
                else:
                    for p in range(P):
                        row[p] = v[p] * _DB_PER_NEPER + mean[p]
                if links_needed > 0:  # the selection's columns
                    for p in range(P):
                        pairs_t[p, q * m + s] = row[p]
            if drawing:
                _random.store_state(addresses[b], lo, hi, has, word)
        if links_needed > 0:
            _select(pairs_t, g * m, N, links_needed, best, tau)
            for q in range(g):
                for s in range(m):
                    required[g0 + q, first_step + s, :] = tau[q * m + s]


@njit("void(float32[:, :, ::1], float32[:, ::1], int64, float32[:, :, ::1], int64, int64, boolean, float32[:, :, ::1])",
      **_OPTIONS)
def window_thresholds(values, mean_dbm, links_needed, threshold, first, first_step, take_log, required):
    """As the reference, with numpy's float32 log compiled (:mod:`covert_env._numba_log`; the
    simulator asks for it only where :data:`FUSED_LOG` holds)."""
    _window_rows(values, np.empty(0, dtype=np.int64), mean_dbm, links_needed, threshold, first, first_step,
                 values.shape[1], take_log, required)


@njit("void(int64[::1], float32[:, ::1], int64, float32[:, :, ::1], int64, int64, int64, float32[:, :, ::1])",
      **_OPTIONS)
def window_thresholds_drawn(addresses, mean_dbm, links_needed, threshold, first, first_step, m, required):
    """:func:`window_thresholds` of m steps with the fading drawn inside (``take_log``), from the
    ``PCG64`` generators whose states lie at ``addresses`` (:func:`draw_addresses`; one per
    sub-env, advanced as ``standard_exponential(out=(m, P), dtype=np.float32)`` would).
    Only where :data:`COMPILED_DRAWS` and :data:`FUSED_LOG` hold."""
    _window_rows(np.empty((0, 0, 0), dtype=np.float32), addresses, mean_dbm, links_needed, threshold, first,
                 first_step, m, True, required)


@njit("void(float32[:, :, ::1], int64, float32[:, :, ::1])", **_OPTIONS)
def required_power(threshold, links_needed, required):
    n, S, N = required.shape
    P = N * (N - 1) // 2
    pairs_t = np.empty((P, S), dtype=np.float32)
    best = np.empty((links_needed + 1, S), dtype=np.float32)
    for b in range(n):
        for s in range(S):
            for p in range(P):
                pairs_t[p, s] = threshold[s, b, p]
        _select(pairs_t, S, N, links_needed, best, required[b])


@njit("void(float64[:, :, :, :], float64[:, :, ::1], float64[:, :, :, ::1])", **_OPTIONS)
def squared_distance(uav, nodes, out):
    n, S, L, N = out.shape
    for b in range(n):
        for s in range(S):
            for l in range(L):
                ux, uy, uz = uav[b, s, l, 0], uav[b, s, l, 1], uav[b, s, l, 2]
                for i in range(N):
                    dx, dy, dz = ux - nodes[b, i, 0], uy - nodes[b, i, 1], uz - nodes[b, i, 2]
                    d2 = 0.0 + dx * dx
                    d2 = d2 + dy * dy
                    out[b, s, l, i] = d2 + dz * dz


@njit("float32(float64)", inline="always", **_OPTIONS)
def _floor_f32(x):
    """The largest float32 <= x (:func:`covert_env.kernels.floor_f32`)."""
    y = np.float32(x)
    return np.nextafter(y, -_INF32) if y > x else y


@njit("void(float32[:, :, ::1], int64, float64[:, ::1], int64, int64[::1], int64[:, ::1], int64[::1], float64[::1], "
      "float64[::1], float64[::1])", **_OPTIONS)
def links(threshold, row, log10_power, links_needed, sinks, out_links, satisfied, connected_pairs, largest_component,
          sink_reach):
    """As the reference, which compares the float32 floor of each power in dBm with the float32
    thresholds, as this does (in float32). Two-way links are bit sets of the lower
    neighbours, ``low[w, k]`` holding k's neighbours 64w .. 64w+63 below k, written by one
    loop over each node's pairs; components come from them by a union-find of bit sets:
    node k joins every component among its lower neighbours, each merged in one sweep
    of its bit set, so the work is per component, not per link."""
    B, N = log10_power.shape
    W = (N + 63) // 64
    x = np.empty(N, dtype=np.float32)
    counts = np.empty(N, dtype=np.int32)
    low = np.empty((W, N), dtype=np.uint64)
    members = np.empty((N, W), dtype=np.uint64)  # a root's component, as a bit set
    rest = np.empty(W, dtype=np.uint64)
    parent = np.empty(N, dtype=np.int64)
    size = np.empty(N, dtype=np.int64)
    sink_bits = np.zeros(W, dtype=np.uint64)
    one, zero = np.uint64(1), np.uint64(0)
    for k in sinks:
        sink_bits[k >> 6] |= one << np.uint64(k & 63)
    for b in range(B):
        for i in range(N):
            x[i] = _floor_f32(log10_power[b, i] * 10.0 + 30.0)  # dBm, as the reference: multiply, then add
        thr = threshold[row, b]
        counts[:] = 0
        low[:] = zero
        base = 0
        for i in range(N):  # the pairs (i, k > i) lie at base .. base + N - i - 1; one loop without branches
            fi, n = x[i], N - i - 1
            count = np.int32(0)
            later, later_counts, pairs = x[i + 1 :], counts[i + 1 :], thr[base : base + n]
            column, bit_i = low[i >> 6, i + 1 :], np.uint64(i & 63)
            for q in range(n):  # k = i + 1 + q
                t = pairs[q]
                there = fi >= t
                back = later[q] >= t
                count += np.int32(there)
                later_counts[q] += np.int32(back)
                column[q] |= np.uint64(there & back) << bit_i
            counts[i] += count
            base += n
        count = 0
        for i in range(N):
            out_links[b, i] = counts[i]
            count += counts[i] >= links_needed
        satisfied[b] = count
        cur = -1  # a root whose component a node often joins whole (the dense case's one test)
        for k in range(N):  # k joins the components of its lower neighbours
            inside, outside = zero, zero
            for w in range(W):
                rest[w] = low[w, k]
                inside |= rest[w]
                if cur >= 0:
                    outside |= rest[w] & ~members[cur, w]
            if cur >= 0 and inside != zero and outside == zero:  # all in cur's component
                parent[k] = cur
                members[cur, k >> 6] |= one << np.uint64(k & 63)
                size[cur] += 1
                continue
            for w in range(W):  # else k becomes the root of every component it touches
                members[k, w] = zero
            members[k, k >> 6] = one << np.uint64(k & 63)
            total = 1
            for w in range((k >> 6) + 1):
                while rest[w]:
                    r = 64 * w + trailing_zeros(rest[w])
                    while parent[r] != r:  # the root, halving the path
                        parent[r] = parent[parent[r]]
                        r = parent[r]
                    for v in range(W):
                        members[k, v] |= members[r, v]
                        rest[v] &= ~members[r, v]
                    total += size[r]
                    parent[r] = k
            parent[k] = k
            size[k] = total
            if cur < 0 or parent[cur] != cur or total >= size[cur]:
                cur = k
        joined, largest, reached = 0, 0, 0
        for k in range(N):
            if parent[k] == k:
                n = size[k]
                joined += n * (n - 1)
                largest = max(largest, n)
                hit = zero
                for v in range(W):
                    hit |= members[k, v] & sink_bits[v]
                reached += n if hit != zero else 0
        connected_pairs[b] = joined / (N * (N - 1))
        largest_component[b] = largest / N
        sink_reach[b] = reached / N if len(sinks) else largest / N


@njit("void(float64[:, :, :, ::1], int64, float64[:, ::1], int64, float64, float64[:, ::1], float64[::1], "
      "float64[::1], float64[:, ::1], float64[::1], boolean[::1])", **_OPTIONS)
def detect(gain, row, power, detector, threshold_w, received, rx_ratio, total_power, uav_probability, probability,
           detected):
    B, L, N = received.shape[0], received.shape[1], power.shape[1]
    term = np.empty(N)
    for b in range(B):
        g = gain[b, row]
        top = -np.inf
        network = 0.0
        for l in range(L):
            strongest = -np.inf
            for n in range(N):
                term[n] = g[l, n] * power[b, n]
                strongest = max(strongest, term[n])
            r = 0.0 + _pairwise_sum(term, 0, N)
            received[b, l] = r
            top = max(top, r)
            if detector != 2:
                level = r if detector == 0 else strongest
                hit = 1.0 if level > threshold_w else 0.0
                uav_probability[b, l] = hit
                network = max(network, hit)
        rx_ratio[b] = top / threshold_w
        total_power[b] = 0.0 + _pairwise_sum(power[b], 0, N)
        if detector != 2:
            probability[b] = network
            detected[b] = network > 0.5


@njit("void(int64[::1], float64[::1], float64[::1], float64[::1], float64[::1])", **_OPTIONS)
def reward(num_satisfied, probability, total_power_w, weights, out):
    satisfaction, detection, power, num_nodes, max_total_power = weights[0], weights[1], weights[2], weights[3], weights[4]
    for b in range(out.shape[0]):
        out[b] = satisfaction * (num_satisfied[b] / num_nodes) - detection * probability[b] \
            - power * total_power_w[b] / max_total_power


@njit("float32(float32, float32, float32)", inline="always", **_OPTIONS)
def _clip32(x, low, high):
    """numpy's ``minimum(maximum(x, low), high)`` for one float32: NaN stays NaN, a tie gives the bound."""
    x = low if x <= low else x
    return high if x >= high else x


@njit("void(float32[:, :, :], float64[:, :, :, :], float32[::1], float32, float32, float32, float64, float64, float64, "
      "float32[:, :, :], float32[:, :, :], float32[:, :, :, :])", **_OPTIONS)
def window_observation(required_dbm, forecast, centre, span, dbm_low, dbm_high, action_offset, action_scale, lowest,
                       out_required, out_action, out_forecast):
    n, S, N = required_dbm.shape
    L = forecast.shape[2]
    for b in range(n):
        for s in range(S):
            for i in range(N):
                x = required_dbm[b, s, i]
                out_required[b, s, i] = _clip32(x, dbm_low, dbm_high)
                a = (((np.float64(x) - 30.0) / 10.0 + action_offset) * action_scale) + 1.0
                a = lowest if a <= lowest else a
                out_action[b, s, i] = np.float32(1.0 if a >= 1.0 else a)
            for l in range(L):
                for k in range(3):
                    v = np.float32(forecast[b, s, l, k])
                    if k < 2:
                        v = v - centre[k]
                    out_forecast[b, s, l, k] = _clip32(v, -span, span)


@njit("void(float64[:, :, :, ::1], boolean, float32[:, :, :, ::1])", **_OPTIONS)
def gain_db_argument(values, squared, out):
    v, o = values.reshape(-1), out.reshape(-1)
    for i in range(v.shape[0]):
        g = 1.0 / v[i] if squared else v[i]
        inverse = 1.0 / g
        o[i] = np.float32(1e20 if inverse >= 1e20 else inverse)


@njit("void(float32[:, :, :, ::1], float32, float32, float32)", **_OPTIONS)
def scale_clip(x, factor, low, high):
    v = x.reshape(-1)
    for i in range(v.shape[0]):
        v[i] = _clip32(v[i] * factor, low, high)


# ------------------------------------------------ fused: one call per step (a batch of one pays no overheads)

@njit(["boolean(float32[::1], float64, float64, float64[::1])", "boolean(float64[::1], float64, float64, float64[::1])"],
      **_OPTIONS)
def power_argument(action, half_span, offset, out):
    for i in range(action.shape[0]):
        a = np.float64(action[i])
        if not np.isfinite(a):
            return False
        a = max(min(a, 1.0), -1.0)
        out[i] = -np.inf if a <= -1.0 else half_span * a + offset
    return True


@njit("void(float32[:, :, ::1], int64, float64[:, ::1], float64[:, ::1], int64, int64[::1], float64[:, :, :, :], "
      "float64[:, :, ::1], float64[:, :, :, ::1], boolean, int64, float64, float64[::1], int64[:, ::1], int64[::1], "
      "float64[::1], float64[::1], float64[::1], boolean[::1], float64[:, ::1], float64[::1], float64[::1], "
      "float64[:, ::1], float64[::1], boolean[::1], float64[::1])", **_OPTIONS)
def step(threshold, row, log10_power, power, links_needed, sinks, uav, nodes, gain, compute_gain, detector,
         threshold_w, weights, out_links, satisfied, connected_pairs, largest_component, sink_reach, connected,
         received, rx_ratio, total_power, uav_probability, probability, detected, reward_out):
    links(threshold, row, log10_power, links_needed, sinks, out_links, satisfied, connected_pairs, largest_component,
          sink_reach)
    for b in range(connected.shape[0]):
        connected[b] = largest_component[b] == 1.0
    if compute_gain:
        squared_distance(uav, nodes, gain)
        g = gain.reshape(-1)
        for i in range(g.shape[0]):
            g[i] = 1.0 / g[i]  # IEEE division: numpy's np.divide(1.0, d2) bit for bit
    detect(gain, 0, power, detector, threshold_w, received, rx_ratio, total_power, uav_probability, probability,
           detected)
    if detector != 2:
        reward(satisfied, probability, total_power, weights, reward_out)
