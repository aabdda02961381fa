"""Forecast error per family member, with intervals over flights.

For every member of a data set's split and every predictor: RMSE (m, 3-D) of
the forecast at the given horizons, over all windows and UAVs of the member's
flights, and a 95% bootstrap interval that resamples *flights* (windows of one
flight are correlated, flights are not), plus the ratio to constant turn's
RMSE on the same windows. Flights count equally in both (each flight's mean
squared error, then the mean over flights). The ``flocking`` preset rows
(``preset:flocking``) use :func:`predictors.training.windows.make_windows`, the windows
``covert-uav eval-predictors`` uses.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from predictors.base import Predictor
from predictors.training.datasets import Split
from predictors.training.families import MEMBERS

HORIZONS = (10, 20, 40, 80)
REFERENCE = "constant_turn"


def _flight_mse(predictor: Predictor, windows: list[tuple], horizon: int) -> dict[tuple[int, int], np.ndarray]:
    """(L, flight) -> per-step squared error summed over windows and UAVs, and the count: arrays (horizon,), int."""
    sums: dict[tuple[int, int], list] = {}
    for L, tracks, futures, _, flight in windows:
        fc = predictor.predict_batch(tracks, horizon)
        sq = ((fc - futures[:, :horizon]) ** 2).sum(-1).mean(-1)  # (M, horizon): mean over UAVs
        for f in np.unique(flight):
            sel = flight == f
            sums[(L, int(f))] = [sq[sel].sum(0), int(sel.sum())]
    return {k: v[0] / v[1] for k, v in sums.items()}


def _summary(per_flight: np.ndarray, ref: np.ndarray, horizons, rng: np.random.Generator, resamples: int) -> dict[str, Any]:
    """per_flight, ref: (F, horizon) mean squared errors."""
    F = len(per_flight)
    picks = rng.integers(0, F, size=(resamples, F))
    out: dict[str, Any] = {"rmse_m": {}, "ci95_m": {}, "ratio_to_constant_turn": {}}
    for h in horizons:
        col = per_flight[:, h - 1]
        boot = np.sqrt(col[picks].mean(1))
        out["rmse_m"][str(h)] = float(np.sqrt(col.mean()))
        out["ci95_m"][str(h)] = [float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))]
        r = float(np.sqrt(ref[:, h - 1].mean()))
        out["ratio_to_constant_turn"][str(h)] = float(np.sqrt(col.mean()) / r) if r > 1e-6 else None  # None: constant turn exact
    return out


def evaluate_windows(predictors: dict[str, Predictor], member: str, windows: list[tuple], horizons=HORIZONS,
                     seed: int = 0, resamples: int = 1000) -> list[dict[str, Any]]:
    """One row per predictor on one member's windows (:meth:`Split.windows` tuples)."""
    if REFERENCE not in predictors:
        raise ValueError(f"predictors must include {REFERENCE!r} (the reference of the ratios)")
    errs = {name: _flight_mse(p, windows, max(horizons)) for name, p in predictors.items()}
    keys = sorted(errs[REFERENCE])
    ref = np.stack([errs[REFERENCE][k] for k in keys])
    info = MEMBERS.get(member.removeprefix("preset:"))
    rows = []
    for i, name in enumerate(predictors):
        per = np.stack([errs[name][k] for k in keys])
        rows.append({"member": member, "predictor": name, "flights": len(keys),
                     "windows": sum(len(w[1]) for w in windows), "uavs": sorted({k[0] for k in keys}),
                     "coupled": None if info is None else info.coupled,
                     "constant_turn_exact": None if info is None else info.constant_turn_exact,
                     **_summary(per, ref, horizons, np.random.default_rng([seed, i]), resamples)})
    return rows


def evaluate_members(predictors: dict[str, Predictor], split: Split, horizons=HORIZONS, seed: int = 0,
                     resamples: int = 1000, members: list[str] | None = None) -> list[dict[str, Any]]:
    """One row per (member, predictor) of a split; ``predictors`` must include ``constant_turn``."""
    rows = []
    for member in members or split.members:
        rows += evaluate_windows(predictors, member, list(split.windows(member)), horizons, seed, resamples)
    return rows


def preset_windows(preset: str, flights: int, horizon: int = 80) -> list[tuple]:
    """The test windows of a covert_env preset that ``eval-predictors`` uses (10-position tracks,
    1200-step flights, stride 20), in :meth:`Split.windows` form."""
    from covert_env.config import make_config
    from covert_env.mobility import simulate_trajectory

    from predictors.training.windows import cut_windows, flight_seeds

    out = []
    for f, seed in enumerate(flight_seeds("test", flights)):
        traj = simulate_trajectory(make_config(preset), 1200, np.random.default_rng(seed))
        tracks, futures = cut_windows(traj, 10, horizon, 20)
        out.append((tracks.shape[2], tracks, futures, np.full(len(tracks), preset), np.full(len(tracks), f)))
    return out


def score(predictor: Predictor, tracks: np.ndarray, futures: np.ndarray, horizon: int | None = None,
          batch: int = 2048) -> dict[str, Any]:
    """RMSE (m) by step and the paper's eps_pred at p = horizon (x, y min-max scaled over these
    windows' tracks and futures) of one predictor on windows (M, H, L, 3) / (M, >= horizon, L, 3)."""
    from predictors.evaluation.metrics import eps_pred, minmax_bounds, rmse_by_horizon

    horizon = horizon or futures.shape[1]
    fc = np.concatenate([predictor.predict_batch(tracks[i : i + batch], horizon) for i in range(0, len(tracks), batch)])
    truth = futures[:, :horizon]
    lo, hi = minmax_bounds(tracks, truth)
    return {"rmse_m": rmse_by_horizon(fc, truth), "eps_pred": eps_pred(fc, truth, lo, hi), "windows": len(tracks)}
