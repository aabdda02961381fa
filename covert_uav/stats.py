"""The benchmark's statistics: intervals over episodes, paired differences, the tie rule.

Episodes are the independent units: the steps of one episode share a node layout,
a swarm and a forecast, so they are not independent draws. Every interval of a
step metric is an *episode* (cluster) percentile bootstrap: draw the E episodes
with replacement B times, recompute the pooled statistic on each draw, and take
the 2.5th and 97.5th percentiles of the B values (95%). A rate of independent
episodes (``episode_detection_rate``: share of episodes with a detection) gets the
Wilson score interval instead. The generator is always passed in; nothing here
draws from a global one::

    import numpy as np
    from covert_uav import stats

    rng = np.random.default_rng(0)
    idx = stats.resample_indices(16, rng)           # (B, 16): one matrix for every row of a task
    a = stats.bootstrap_mean(links_a, idx, weights=steps)
    b = stats.bootstrap_mean(links_b, idx, weights=steps)
    d = stats.difference(a, b)                      # paired: the same resampled episodes
    stats.tied(a, b), d.excludes_zero

The rows of a task run on the same seeds, so one index matrix serves them all and
an :class:`Estimate` keeps its B draws: :func:`difference` and :func:`ratio` of two
estimates are then paired (episode e of one row against episode e of the other),
and identical rows differ by exactly 0. **Tie rule**: two rows are tied on a metric
when their 95% intervals overlap; tied rows are reported as ties, never ranked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from statistics import NormalDist
from typing import Any, Callable, Sequence

import numpy as np

from covert_env.validation import check_integer, check_real

LEVEL = 0.95
RESAMPLES = 2000
#: resamples evaluated at once by the pooled-statistic bootstrap (bounds its memory)
_CHUNK = 250


@dataclass(frozen=True)
class Estimate:
    """A point value with its interval [low, high] at ``level``; ``method`` says how
    (``"bootstrap"``, ``"wilson"``, ``"paired bootstrap"``, ``"exact"``); ``draws`` (B,)
    the bootstrap values, for paired differences (NaN where undefined on a draw)."""

    value: float | None
    low: float | None
    high: float | None
    method: str
    level: float = LEVEL
    draws: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def defined(self) -> bool:
        return self.value is not None and self.low is not None and self.high is not None

    @property
    def excludes_zero(self) -> bool:
        """The interval lies strictly on one side of 0 (a resolved difference)."""
        return self.defined and (self.low > 0.0 or self.high < 0.0)

    def as_dict(self) -> dict[str, Any]:
        return {"value": self.value, "low": self.low, "high": self.high, "method": self.method}

    def scaled(self, factor: float) -> "Estimate":
        """The same estimate in other units (e.g. x 100 for percent)."""
        mul = (lambda x: None if x is None else x * factor)
        return Estimate(mul(self.value), mul(self.low), mul(self.high), self.method, self.level,
                        None if self.draws is None else self.draws * factor)


def check_level(level: Any) -> float:
    return check_real("level", level, minimum=0.0, maximum=1.0, min_inclusive=False, max_inclusive=False)


def resample_indices(episodes: int, rng: np.random.Generator, resamples: int = RESAMPLES) -> np.ndarray:
    """(resamples, episodes) episode indices drawn with replacement from ``rng``."""
    episodes = check_integer("episodes", episodes, minimum=1)
    resamples = check_integer("resamples", resamples, minimum=1)
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return rng.integers(0, episodes, size=(resamples, episodes))


def _indices(indices: np.ndarray | np.random.Generator, episodes: int) -> np.ndarray:
    if isinstance(indices, np.random.Generator):
        return resample_indices(episodes, indices)
    indices = np.asarray(indices)
    if indices.ndim != 2 or indices.shape[1] != episodes or not np.issubdtype(indices.dtype, np.integer):
        raise ValueError(f"indices must be an integer (B, {episodes}) array of episode indices, got shape {indices.shape}")
    return indices


def percentile_interval(draws: np.ndarray, level: float = LEVEL) -> tuple[float | None, float | None]:
    """The central ``level`` interval of the finite draws; (None, None) if there are none."""
    level = check_level(level)
    finite = np.asarray(draws, dtype=float)
    finite = finite[np.isfinite(finite)]
    if finite.size == 0:
        return None, None
    low, high = np.percentile(finite, [50.0 * (1.0 - level), 50.0 * (1.0 + level)])
    return float(low), float(high)


def _estimate(value: float | None, draws: np.ndarray, method: str, level: float) -> Estimate:
    low, high = percentile_interval(draws, level)
    if value is None or not math.isfinite(value):
        return Estimate(None, None, None, method, level, draws)
    if low is not None:  # widened to hold the point value (a skewed statistic's percentiles may not)
        low, high = min(low, value), max(high, value)
    return Estimate(float(value), low, high, method, level, draws)


def bootstrap_mean(values: Sequence[float], indices: np.ndarray | np.random.Generator,
                   weights: Sequence[float] | None = None, level: float = LEVEL) -> Estimate:
    """The weighted mean sum_e w_e v_e / sum_e w_e of per-episode values with its episode
    bootstrap interval. With ``weights`` = steps per episode it is the pooled mean over all
    steps. ``indices``: a (B, E) matrix from :func:`resample_indices`, or a Generator to draw
    one. NaN values must have weight 0 (e.g. a ratio with no denominator in that episode)."""
    v = np.asarray(values, dtype=float)
    w = np.ones_like(v) if weights is None else np.asarray(weights, dtype=float)
    if v.ndim != 1 or w.shape != v.shape:
        raise ValueError(f"values and weights must be 1-D of one length, got {v.shape} and {w.shape}")
    if (w < 0).any() or np.isnan(w).any():
        raise ValueError("weights must be non-negative numbers")
    if (np.isnan(v) & (w > 0)).any():
        raise ValueError("a NaN value must have weight 0")
    idx = _indices(indices, len(v))
    wv = np.where(w > 0, w * np.nan_to_num(v), 0.0)
    total = w.sum()
    value = float(wv.sum() / total) if total > 0 else None
    den = w[idx].sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        draws = np.where(den > 0, wv[idx].sum(axis=1) / np.where(den > 0, den, 1.0), np.nan)
    return _estimate(value, draws, "bootstrap", level)


def bootstrap_statistic(groups: Sequence[np.ndarray], statistic: Callable[..., Any],
                        indices: np.ndarray | np.random.Generator, level: float = LEVEL) -> Estimate:
    """A statistic of the pooled values of all episodes (``groups[e]``: episode e's values),
    with the episode bootstrap: each draw pools the drawn episodes' values. ``statistic(x,
    axis=-1)`` must reduce the last axis (``np.median``, ``np.max``, a percentile via
    ``functools.partial``)."""
    groups = [np.asarray(g, dtype=float).ravel() for g in groups]
    if not groups or any(g.size == 0 for g in groups):
        raise ValueError("every episode must have at least one value")
    idx = _indices(indices, len(groups))
    value = float(statistic(np.concatenate(groups), axis=-1))
    draws = np.empty(len(idx))
    if len({g.size for g in groups}) == 1:  # equal lengths: a (E, T) matrix, draws vectorised in chunks
        matrix = np.stack(groups)
        for start in range(0, len(idx), _CHUNK):
            block = matrix[idx[start:start + _CHUNK]]
            draws[start:start + _CHUNK] = statistic(block.reshape(len(block), -1), axis=-1)
    else:
        for b, row in enumerate(idx):
            draws[b] = statistic(np.concatenate([groups[i] for i in row]), axis=-1)
    return _estimate(value, draws, "bootstrap", level)


def wilson_interval(successes: int, trials: int, level: float = LEVEL) -> tuple[float, float]:
    """The Wilson score interval of a binomial rate: ``successes`` of ``trials`` independent draws."""
    trials = check_integer("trials", trials, minimum=1)
    successes = check_integer("successes", successes, minimum=0, maximum=trials)
    z = NormalDist().inv_cdf(0.5 + check_level(level) / 2.0)
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def binomial(outcomes: Sequence[bool], indices: np.ndarray | np.random.Generator, level: float = LEVEL) -> Estimate:
    """The rate of independent binary outcomes (one per episode) with its Wilson interval;
    the draws are the bootstrap's, so that differences with other rows stay paired."""
    x = np.asarray(outcomes, dtype=bool)
    low, high = wilson_interval(int(x.sum()), len(x), level)
    draws = x.astype(float)[_indices(indices, len(x))].mean(axis=1)
    return Estimate(float(x.mean()), low, high, "wilson", level, draws)


def _combine(a: Estimate, b: Estimate, op: Callable[[Any, Any], Any], method: str) -> Estimate:
    if a.value is None or b.value is None:  # e.g. detected_when_feasible of a row never feasible
        return Estimate(None, None, None, method, a.level, None)
    if a.draws is None or b.draws is None or a.draws.shape != b.draws.shape:
        raise ValueError("a paired combination needs both estimates' draws from the same resample indices")
    with np.errstate(invalid="ignore", divide="ignore"):
        draws = op(a.draws, b.draws)
        value = op(np.float64(a.value), np.float64(b.value))
    return _estimate(float(value), draws, method, a.level)


def difference(a: Estimate, b: Estimate) -> Estimate:
    """a - b, paired: each draw is the two rows' statistic on the same resampled episodes
    (so the interval is that of the paired difference; identical rows give exactly 0)."""
    return _combine(a, b, lambda x, y: x - y, "paired bootstrap")


def ratio(a: Estimate, b: Estimate) -> Estimate:
    """a / b, paired as in :func:`difference`; undefined (None) where b's value is 0."""
    if b.value == 0.0:
        return Estimate(None, None, None, "paired bootstrap", a.level, None)
    return _combine(a, b, lambda x, y: x / y, "paired bootstrap")


def tied(a: Estimate, b: Estimate) -> bool:
    """The tie rule: True when the two intervals overlap (or either is undefined)."""
    if not (a.defined and b.defined):
        return True
    return a.low <= b.high and b.low <= a.high


def metric_intervals(evaluation: Any, indices: np.ndarray | np.random.Generator, level: float = LEVEL) -> dict[str, Estimate]:
    """Every metric of a :class:`covert_uav.evaluation.Evaluation` with its interval, as
    :data:`covert_uav.evaluation.INTERVALS` says (pass one index matrix for all rows of a task)."""
    import functools

    from .evaluation import INTERVALS, METRIC_NAMES

    records, episodes = evaluation.records, evaluation.episodes
    E = len(episodes)
    idx = _indices(indices, E)
    steps = np.array([m.steps for m in episodes], dtype=float)
    pooled = evaluation.metrics.as_dict()
    groups = {}
    out: dict[str, Estimate] = {}
    for name in METRIC_NAMES:
        kind = INTERVALS[name]
        if pooled[name] is None:
            out[name] = Estimate(None, None, None, kind, level, None)
        elif kind == "exact":
            out[name] = Estimate(float(pooled[name]), float(pooled[name]), float(pooled[name]), "exact", level,
                                 np.full(len(idx), float(pooled[name])))
        elif kind == "mean":
            out[name] = bootstrap_mean(evaluation.per_episode(name), idx, steps, level)
        elif kind == "ratio":  # detected_when_feasible: weighted by each episode's feasible steps
            ok = np.nan_to_num(evaluation.per_episode("feasible_fraction")) * steps
            out[name] = bootstrap_mean(np.where(ok > 0, evaluation.per_episode(name), np.nan), idx, ok, level)
        elif kind == "wilson":
            out[name] = binomial(evaluation.per_episode(name) > 0, idx, level)
        else:
            column = "decision_s" if name == "decision_ms_median" else "rx_ratio"
            if column not in groups:
                groups[column] = [getattr(records, column)[records.episode == k] for k in range(E)]
            statistic = {"max": np.max, "median": np.median, "p95": functools.partial(np.percentile, q=95)}[kind]
            est = bootstrap_statistic(groups[column], statistic, idx, level)
            out[name] = est.scaled(1e3) if name == "decision_ms_median" else est
    return out
