"""Where each UAV is relative to its swarm, from the tracker's estimates: the cues the blends of
the tracked learned models split UAVs by (:mod:`predictors.learned.consistency_blend`, the
broad-instant rule of :class:`predictors.base._Adapter`)."""

from __future__ import annotations

import numpy as np


def swarm_alignment(velocity: np.ndarray) -> np.ndarray:
    """Per UAV (B, L): its horizontal unit heading's dot product with the mean of the other UAVs'
    unit headings, from velocities (B, L, 3); 1 for a swarm on one heading, near 0 for headings
    at random, 0 for a UAV alone."""
    v = np.asarray(velocity, dtype=float)[..., :2]
    u = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
    L = u.shape[-2]
    if L < 2:
        return np.zeros(u.shape[:-1])
    others = (u.sum(-2, keepdims=True) - u) / (L - 1)
    return (u * others).sum(-1)


def nearest_distance(position: np.ndarray) -> np.ndarray:
    """Per UAV (B, L): the horizontal distance (m) to its nearest other UAV, from positions (B, L, 3);
    inf for a UAV alone."""
    p = np.asarray(position, dtype=float)[..., :2]
    L = p.shape[1]
    if L < 2:
        return np.full(p.shape[:2], np.inf)
    d = np.linalg.norm(p[:, :, None] - p[:, None], axis=-1)
    d[:, np.arange(L), np.arange(L)] = np.inf
    return d.min(axis=-1)
