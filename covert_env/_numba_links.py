"""The step's links and components (:func:`covert_env.kernels.links`), compiled with numba: a
kernel of :mod:`covert_env._numba_kernels`, in a file of its own. The same outputs as the
numpy reference bit for bit: the comparisons are the reference's, and component sizes do
not depend on how the components are found."""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.cpython.unsafe.numbers import trailing_zeros

_OPTIONS = dict(cache=True, nogil=True, error_model="numpy")
_INF32 = np.float32(np.inf)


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
    thresholds, as this does (eight lanes). Two-way links are bit sets of the lower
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
