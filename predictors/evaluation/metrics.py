"""Forecast error metrics (docs/model.md section 7).

``rmse_by_horizon``
    RMSE in metres at each forecast step, over windows and UAVs (3-D distance).
``eps_pred``
    the paper's prediction error: squared error summed over steps 2..p, with
    every coordinate min-max scaled to [0, 1] by ``lo``/``hi`` (computed over the
    evaluation data, see :func:`minmax_bounds`), averaged over windows, UAVs and
    the coordinates that vary. A coordinate with ``hi == lo`` (the constant
    altitude) has no [0, 1] scaling and is left out.

Both accept one forecast (p, L, 3) or a batch (B, p, L, 3); ``forecast[k]`` is
the position at t + k + 1, so "step s" is index s - 1.
"""

from __future__ import annotations

import numpy as np


def _check_pair(forecast: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    forecast = np.asarray(forecast, dtype=float)
    truth = np.asarray(truth, dtype=float)
    if forecast.shape != truth.shape:
        raise ValueError(f"forecast shape {forecast.shape} must equal truth shape {truth.shape}")
    if forecast.ndim == 3:
        forecast, truth = forecast[None], truth[None]
    if forecast.ndim != 4 or forecast.shape[-1] != 3:
        raise ValueError(f"forecast must have shape (p, L, 3) or (B, p, L, 3), got {forecast.shape}")
    return forecast, truth


def rmse_by_horizon(forecast: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """RMSE (m) of the 3-D position error at each step: (horizon,), over windows and UAVs."""
    forecast, truth = _check_pair(forecast, truth)
    sq = ((forecast - truth) ** 2).sum(axis=-1)  # (B, p, L)
    return np.sqrt(sq.mean(axis=(0, 2)))


def minmax_bounds(*arrays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-coordinate (3,) minimum and maximum over all positions of the given arrays (m)."""
    if not arrays:
        raise ValueError("minmax_bounds needs at least one array")
    flat = np.concatenate([np.asarray(a, dtype=float).reshape(-1, 3) for a in arrays])
    return flat.min(axis=0), flat.max(axis=0)


def eps_pred(forecast: np.ndarray, truth: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """The paper's eps_pred: sum over steps 2..p of the squared min-max-scaled error,
    mean over windows, UAVs and the coordinates that vary over the evaluation data.

    ``lo``, ``hi``: per-coordinate (3,) or scalar bounds in metres (from
    :func:`minmax_bounds`). Coordinates with ``hi == lo`` are left out.
    """
    forecast, truth = _check_pair(forecast, truth)
    lo = np.broadcast_to(np.asarray(lo, dtype=float), (3,))
    hi = np.broadcast_to(np.asarray(hi, dtype=float), (3,))
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        raise ValueError(f"lo and hi must be finite, got lo={lo}, hi={hi}")
    if (hi < lo).any():
        raise ValueError(f"hi must be >= lo per coordinate, got lo={lo}, hi={hi}")
    varying = hi - lo > 0
    if not varying.any():
        raise ValueError(f"every coordinate is constant over the evaluation data (lo={lo}, hi={hi})")
    if forecast.shape[1] < 2:
        raise ValueError(f"eps_pred needs a horizon p >= 2 (it sums steps 2..p), got p={forecast.shape[1]}")
    err = (forecast[:, 1:, :, varying] - truth[:, 1:, :, varying]) / (hi - lo)[varying]  # lo cancels
    return float((err**2).sum(axis=1).mean())
