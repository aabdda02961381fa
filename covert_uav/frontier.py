"""Frontiers: covertness-first swept over its margin, per forecaster, and the value of prediction.

A forecaster's *frontier* is ``covert_first`` driven by its forecasts with the margin
radius multiplied by a scale s (``covert_first+F:calibrated*s``; ``last_seen`` sweeps
its guaranteed speed margin, ``covert_first+last_seen:speedmargin*s``; s = 0 is
``:nomargin``): a larger margin detects less and satisfies fewer nodes. Each point has
the detection rate, the node-steps at C links, the connectivity and the power, with
intervals; the curve ends at silence (no detection, no links), which any controller
reaches. Between two points a controller can alternate (time-share), so the reachable
set is the convex hull of the points (silence included).

:func:`value_at_detection` reads the most node-steps at C links reachable at a
detection rate of at most 1% off the curve. The **value of prediction** of a
forecaster is the share of the gap between the guaranteed-safe baseline
(``covert_first+last_seen:speedmargin``) and the bound (``covert_first+oracle:nomargin``)
that it closes at that detection level::

    VoP(F) = (x_F - x_last_seen:speedmargin) / (x_oracle:nomargin - x_last_seen:speedmargin)

0: forecasting buys nothing over last-seen with a guaranteed margin; 1: as good as
knowing the future. Intervals come from the paired episode bootstrap of
:mod:`covert_uav.stats` (every point of every curve of a task on the same resampled
episodes). To run frontiers::

    from covert_uav import frontier, suite

    result = frontier.run_frontier(suite.get_task("sparse_sensing"), ["gkae+tracker", "constant_turn"])
    curve = result.curves["gkae+tracker"]
    frontier.value_at_detection(curve, 0.01)          # Estimate: links at <= 1% detection
    result.value_of_prediction("gkae+tracker")        # Estimate, paired with the bound and the baseline

and ``model_paths={"gkae": "my.pt"}`` to run one's own model file.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from .stats import Estimate, _estimate, difference, ratio

#: margin scales of a sweep (0: no margin; 1: the radius as calibrated or guaranteed)
SCALES = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0)
#: the detection rate at which forecasters are compared
DETECTION_LEVEL = 0.01
#: what a point carries besides its detection rate
POINT_METRICS = ("link_satisfaction", "connected_fraction", "connected_pairs", "largest_component", "mean_power_mw")


def base_variant(forecaster: str) -> str:
    """The margin a forecaster's sweep scales: last_seen's guaranteed speed margin, else its calibrated radius."""
    return "speedmargin" if forecaster == "last_seen" else "calibrated"


def sweep_tokens(forecaster: str, scales: Sequence[float] = SCALES) -> list[str]:
    """The row tokens of a forecaster's frontier (s = 0 is ``:nomargin``, s = 1 has no ``*``)."""
    from .benchmark import pairing

    if forecaster == "oracle":
        raise ValueError("the oracle's frontier is its no-margin point, the bound; sweep a forecaster")
    return [pairing("covert_first", forecaster, base_variant(forecaster), float(s)).label for s in scales]


@dataclass(frozen=True)
class FrontierPoint:
    label: str  # the row
    scale: float  # margin scale (NaN: a row of another variant; inf: silence)
    detection: Estimate  # detection_rate
    metrics: Mapping[str, Estimate]  # POINT_METRICS

    @property
    def links(self) -> Estimate:
        return self.metrics["link_satisfaction"]


@dataclass(frozen=True)
class Curve:
    """A forecaster's frontier: its covert_first points in decreasing links, silence last."""

    forecaster: str
    points: tuple[FrontierPoint, ...]

    def as_dict(self) -> dict[str, Any]:
        return {"forecaster": self.forecaster, "points": [
            {"row": p.label, "scale": None if not np.isfinite(p.scale) else p.scale, "detection_rate": p.detection.as_dict(),
             **{k: v.as_dict() for k, v in p.metrics.items()}} for p in self.points]}


def _exact(value: float, resamples: int) -> Estimate:
    return Estimate(value, value, value, "exact", draws=np.full(resamples, value))


def make_curve(forecaster: str, points: Sequence[tuple[str, float, Mapping[str, Estimate]]]) -> Curve:
    """A Curve from (row label, margin scale or NaN, intervals of that row) triples, in
    decreasing node-steps at C links, silence appended. The intervals must share one
    resample matrix (:func:`covert_uav.stats.metric_intervals` with one index matrix)."""
    if not points:
        raise ValueError(f"the frontier of {forecaster!r} has no point")
    built = [FrontierPoint(label, float(scale), est["detection_rate"], {k: est[k] for k in POINT_METRICS})
             for label, scale, est in points]
    built.sort(key=lambda p: (-(p.links.value or 0.0), p.detection.value or 0.0))
    B = len(built[0].detection.draws)
    silence = FrontierPoint("silence", float("inf"), _exact(0.0, B), {k: _exact(0.0, B) for k in POINT_METRICS})
    return Curve(forecaster, tuple(built) + (silence,))


def reach(detection: np.ndarray, value: np.ndarray, level: float = DETECTION_LEVEL) -> np.ndarray:
    """The largest ``value`` reachable at a detection rate of at most ``level`` from the points
    (detection[..., k], value[..., k]) by alternating between any two of them: the upper edge of
    their convex hull at ``level`` (a point itself when its detection is <= level). NaN where no
    point is at or below ``level``. Works on the last axis, so (B, K) draws give (B,) values."""
    d, v = np.atleast_2d(np.asarray(detection, dtype=float)), np.atleast_2d(np.asarray(value, dtype=float))
    best = np.where(d <= level, v, -np.inf).max(axis=-1)
    di, dj = d[:, :, None], d[:, None, :]  # every pair (i below the level, j above it)
    vi, vj = v[:, :, None], v[:, None, :]
    pair = (di <= level) & (dj > level)
    with np.errstate(invalid="ignore", divide="ignore"):
        mixed = np.where(pair, vi + (level - di) / np.where(pair, dj - di, 1.0) * (vj - vi), -np.inf)
    best = np.maximum(best, mixed.reshape(len(d), -1).max(axis=-1))
    out = np.where(np.isfinite(best), best, np.nan)
    return out if np.ndim(detection) > 1 else out[0]


def value_at_detection(curve: Curve, level: float = DETECTION_LEVEL, metric: str = "link_satisfaction") -> Estimate:
    """The most ``metric`` (default: node-steps at C links) reachable on the curve at a detection
    rate of at most ``level``, linearly interpolated, with its paired bootstrap interval."""
    if metric not in POINT_METRICS:
        raise ValueError(f"metric must be one of {list(POINT_METRICS)}, got {metric!r}")
    d = np.array([p.detection.value for p in curve.points])
    v = np.array([p.metrics[metric].value for p in curve.points])
    value = float(reach(d, v, level))
    draws = reach(np.stack([p.detection.draws for p in curve.points], axis=-1),
                  np.stack([p.metrics[metric].draws for p in curve.points], axis=-1), level)
    return _estimate(value, draws, "paired bootstrap", curve.points[0].detection.level)


def value_of_prediction(x: Estimate, baseline: Estimate, bound: Estimate) -> Estimate:
    """(x - baseline) / (bound - baseline), paired over the same resampled episodes; undefined
    (None) when the bound does not beat the baseline (no gap to close)."""
    gap = difference(bound, baseline)
    if gap.value is None or gap.value <= 0.0:
        return Estimate(None, None, None, "paired bootstrap: no gap between the bound and the baseline")
    return ratio(difference(x, baseline), gap)


def run_frontier(task: Any, forecasters: Sequence[str], scales: Sequence[float] = SCALES, **options: Any) -> Any:
    """Run the bound, the baseline and each forecaster's sweep on ``task`` (a
    :class:`covert_uav.suite.Task` or a task name); returns the
    :class:`covert_uav.results.TaskResult` (``.curves``, ``.value_of_prediction(F)``).
    ``options`` go to :func:`covert_uav.results.run_task` (``workers``, ``model_paths``, ...)."""
    from . import suite
    from .results import run_task

    task = suite.get_task(task) if isinstance(task, str) else task
    return run_task(task, rows=[suite.BOUND, suite.BASELINE], frontiers=list(forecasters), scales=scales, **options)
