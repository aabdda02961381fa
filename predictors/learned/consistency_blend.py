"""The consistency blend: a tracked learned forecast moved toward constant turn or the straight
line by how well the UAV's last interval kept one turn.

From a UAV's second sensing instant on, the tracker knows how well its earlier instants
explain the new track (:mod:`predictors.tracking.consistency`, c in nats). Where the turn held
(c high), constant turn is the better forecast and the network's correction mostly adds error;
where the turn did not hold (c low),
constant turn extrapolates a turn that is gone and the network's correction is too timid. The
blend forecasts, per horizon step k,

    l + a_k(c) (m - l) + b_k(c) (s - l)

with l the learned forecast, m the tracker's constant turn, s its straight line, and the gains
(a, b) fitted on the family's sensed flights per sensing-noise level and per bin of c
(:mod:`predictors.training.consistency_blend`): the bin edges are quantiles of the family's c
at that noise level, and a UAV takes the gains of the fitted noise level nearest (in log) to
the tracker's noise estimate for its swarm. With an ``alignment`` threshold the gains are
fitted apart for UAVs flying with their swarm (:func:`predictors.base.swarm_alignment` of the
tracker's velocities at least the threshold) and for the rest: a UAV that held its turn in a
swarm on one heading is steered by the others, which the network knows and constant turn does
not, while a UAV circling on its own is constant turn's. With ``near_m`` they are also fitted
apart by whether another UAV is within that distance (horizontally, at the tracker's positions):
a UAV off its swarm's heading but close to the others is often one being steered back into it.
a < 0 amplifies the learned correction. With every
gain 0 the learned forecast is unchanged. Broad UAVs and first sights keep the broad-instant
rule (:meth:`predictors.base._Adapter._mixture_where_broad`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from predictors.swarm_geometry import nearest_distance, swarm_alignment  # noqa: F401  (nearest_distance re-exported)
from predictors.tracking.tracker import TrackState

#: the bounds the fitted gains are clipped to: a on constant turn, b on the straight line
CT_GAIN_RANGE = (-2.0, 1.0)
CV_GAIN_RANGE = (0.0, 1.0)


@dataclass(frozen=True)
class ConsistencyBlend:
    """Fitted gains: ``noise_levels_m`` (n,) the fit's noise levels, ``edges`` (n, E) bin edges
    of c per level (increasing), ``ct_gain`` and ``cv_gain`` (n, G, E + 1, K) per level, group,
    bin and horizon step (past step K the last gain holds). The groups: with ``alignment``, aligned
    (swarm alignment at least it) or not; with ``near_m``, near (another UAV within it) or not;
    group = aligned * (2 if near_m else 1) + near, so G is 1, 2 or 4."""

    noise_levels_m: np.ndarray
    edges: np.ndarray
    ct_gain: np.ndarray
    cv_gain: np.ndarray
    alignment: float | None = None
    near_m: float | None = None

    def __post_init__(self) -> None:
        levels, edges = np.asarray(self.noise_levels_m, float), np.asarray(self.edges, float)
        ct, cv = np.asarray(self.ct_gain, float), np.asarray(self.cv_gain, float)
        n = levels.size
        if levels.ndim != 1 or n == 0 or not np.all(levels > 0) or not np.all(np.diff(levels) > 0):
            raise ValueError(f"noise_levels_m must be increasing positive noise levels (m), got {self.noise_levels_m!r}")
        if edges.ndim != 2 or edges.shape[0] != n or not np.isfinite(edges).all() or (np.diff(edges, axis=1) < 0).any():
            raise ValueError(f"edges must be ({n}, E) finite non-decreasing bin edges per noise level, got shape {edges.shape}")
        if self.alignment is not None and not -1.0 <= float(self.alignment) <= 1.0:
            raise ValueError(f"alignment must be None or in [-1, 1], got {self.alignment!r}")
        if self.near_m is not None and not float(self.near_m) > 0:
            raise ValueError(f"near_m must be None or a positive distance (m), got {self.near_m!r}")
        want = (n, self.num_groups, edges.shape[1] + 1)
        for name, g, (lo, hi) in (("ct_gain", ct, CT_GAIN_RANGE), ("cv_gain", cv, CV_GAIN_RANGE)):
            if g.ndim != 4 or g.shape[:3] != want or g.shape[3] == 0 or not np.isfinite(g).all():
                raise ValueError(f"{name} must have shape {want} + (horizon,) with finite gains, got shape {g.shape}")
            if (g < lo - 1e-12).any() or (g > hi + 1e-12).any():
                raise ValueError(f"{name} must lie in [{lo}, {hi}], got values in [{g.min():.3g}, {g.max():.3g}]")
        for name, value in (("noise_levels_m", levels), ("edges", edges), ("ct_gain", ct), ("cv_gain", cv)):
            object.__setattr__(self, name, value)

    @classmethod
    def from_info(cls, info: dict[str, Any] | None) -> "ConsistencyBlend | None":
        """The blend stored in a model file's info (``consistency_blend``), or None."""
        if info is None:
            return None
        return cls(*(np.asarray(info[k], float) for k in ("noise_levels_m", "edges", "ct_gain", "cv_gain")),
                   alignment=info.get("alignment"), near_m=info.get("near_m"))

    def to_info(self) -> dict[str, Any]:
        out: dict[str, Any] = {k: np.round(getattr(self, k), 6).tolist() for k in ("noise_levels_m", "edges", "ct_gain", "cv_gain")}
        return {**out, "alignment": self.alignment, "near_m": self.near_m}

    @property
    def num_groups(self) -> int:
        return num_groups(self.alignment, self.near_m)

    def level(self, noise_std_m: np.ndarray) -> np.ndarray:
        """The fitted noise level nearest in log to each swarm's noise estimate: (B,) indices."""
        s = np.log(np.maximum(np.asarray(noise_std_m, float), 1e-6))
        return np.abs(s[:, None] - np.log(self.noise_levels_m)[None, :]).argmin(axis=1)

    def group(self, alignment: np.ndarray | None, shape: tuple[int, int], nearest_m: np.ndarray | None = None) -> np.ndarray:
        """Each UAV's gain group (B, L) (:func:`gain_group`), each cue needed only if the blend is fitted by it."""
        return gain_group(alignment, nearest_m, shape, self.alignment, self.near_m)

    def gains(self, consistency: np.ndarray, noise_std_m: np.ndarray, horizon: int,
              alignment: np.ndarray | None = None, nearest_m: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(a, b), each (B, horizon, L), for the consistency (B, L) of swarms with noise estimates (B,)
        (and, for a blend fitted by them, the UAVs' swarm alignment and nearest distance, (B, L)); 0 where the
        consistency is NaN."""
        c = np.asarray(consistency, float)
        lev = self.level(noise_std_m)[:, None].repeat(c.shape[1], axis=1)  # (B, L)
        grp = self.group(alignment, c.shape, nearest_m)
        edges = self.edges[lev]  # (B, L, E)
        bins = (np.nan_to_num(c, nan=-np.inf)[..., None] >= edges).sum(-1)  # np.digitize per row
        steps = np.minimum(np.arange(horizon), self.ct_gain.shape[3] - 1)
        finite = np.isfinite(c)[..., None]
        a = np.where(finite, self.ct_gain[lev, grp, bins][..., steps], 0.0)
        b = np.where(finite, self.cv_gain[lev, grp, bins][..., steps], 0.0)
        return np.moveaxis(a, -1, 1), np.moveaxis(b, -1, 1)

    def apply(self, learned: np.ndarray, turn: np.ndarray, straight: np.ndarray, consistency: np.ndarray,
              noise_std_m: np.ndarray, alignment: np.ndarray | None = None, nearest_m: np.ndarray | None = None) -> np.ndarray:
        """The blended forecast (B, horizon, L, 3) from the learned, constant-turn and straight forecasts."""
        a, b = self.gains(consistency, noise_std_m, learned.shape[1], alignment, nearest_m)
        return mixed_forecast(learned, np.array(turn, dtype=float), np.array(straight, dtype=float), a[..., None], b[..., None])


def mixed_forecast(learned: np.ndarray, turn: np.ndarray, straight: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """l + a (m - l) + b (s - l) for the learned, constant-turn and straight forecasts (..., 3) and gains
    broadcast to them; computed in place in ``turn`` and ``straight`` (both overwritten), ``turn`` returned."""
    turn -= learned
    turn *= a
    turn += learned
    straight -= learned
    straight *= b
    turn += straight
    return turn


def num_groups(alignment: float | None, near_m: float | None) -> int:
    """How many gain groups a blend split by these thresholds has: 1, 2 or 4."""
    return (1 if alignment is None else 2) * (1 if near_m is None else 2)


def gain_group(alignment: np.ndarray | None, nearest_m: np.ndarray | None, shape: tuple[int, ...],
               alignment_threshold: float | None, near_m: float | None) -> np.ndarray:
    """Each UAV's gain group (``shape``): aligned (its swarm alignment at least
    ``alignment_threshold``) * (2 if ``near_m`` else 1) + near (its nearest other UAV within
    ``near_m`` m); a split whose threshold is None is not made."""
    out = np.zeros(shape, dtype=int)
    if alignment_threshold is not None:
        if alignment is None:
            raise ValueError("this consistency blend is fitted by swarm alignment: pass alignment (B, L)")
        out += (np.asarray(alignment) >= alignment_threshold).astype(int) * (1 if near_m is None else 2)
    if near_m is not None:
        if nearest_m is None:
            raise ValueError("this consistency blend is fitted by distance to the nearest UAV: pass nearest_m (B, L)")
        out += (np.asarray(nearest_m) <= near_m).astype(int)
    return out


def blend_tracked(adapter, tracker, out: np.ndarray, horizon: int, tracks: np.ndarray, state: np.ndarray | None,
                  blend: ConsistencyBlend) -> np.ndarray:
    """``out`` of a tracked learned forecaster (``adapter``, :class:`predictors.base._Adapter`) with
    ``blend`` applied at the UAVs that are neither broad nor first seen, have a consistency and
    take a gain that is not 0 at some step, held to the bounds as its learned forecasts are; the
    adapter's limit counts follow. A UAV whose gains are all 0 (a group the blend leaves alone)
    keeps its learned forecast and its limit flag untouched. The blended UAVs are gathered and
    treated as swarms of one (every step of the blend and of its bound check is per UAV), so the
    work grows with them, not with the swarms they are in. Against the same blend over whole
    swarms, only last bits can differ (vectorised math on arrays of another shape)."""
    use = np.isfinite(tracker.consistency) & ~tracker.broad
    if horizon < 2 or not use.any():
        return out
    est = tracker.state
    a, b = blend.gains(tracker.consistency, tracker.measurement_std_m, horizon,
                       swarm_alignment(est.velocity), nearest_distance(est.position))  # (B, horizon, L)
    use &= (a != 0).any(axis=1) | (b != 0).any(axis=1)
    if not use.any():
        return out
    b_idx, l_idx = np.nonzero(use)  # each blended UAV as a swarm of one: (n, 1, ...) arrays
    keep, count = adapter.last_limited, adapter.limited_forecasts
    one = TrackState(*(x[b_idx, l_idx][:, None] for x in (est.position, est.velocity, est.turn, est.position_std,
                                                           est.turn_std)), dt_s=est.dt_s)
    learned = out[b_idx, :, l_idx][:, :, None]  # (n, horizon, 1, 3)
    mixed = mixed_forecast(learned, one.forecast(horizon), one.forecast(horizon, turning=False),  # no blended UAV is broad
                           a[b_idx, :, l_idx][:, :, None, None], b[b_idx, :, l_idx][:, :, None, None])
    held = adapter._held_blend(mixed, tracks[b_idx, :, l_idx][:, :, None],
                               None if state is None else state[b_idx, l_idx][:, None], one.position[:, None])
    limited = np.zeros(use.shape, dtype=bool)
    limited[b_idx, l_idx] = adapter.last_limited[:, 0]
    before = keep if keep is not None else np.zeros(use.shape, dtype=bool)
    adapter.limited_forecasts = count - int((before & use).sum()) + int(limited.sum())
    out[b_idx, :, l_idx] = held[:, :, 0]
    adapter.last_limited = np.where(use, limited, before)
    return out
