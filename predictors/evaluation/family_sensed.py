"""Forecast error per swarm behaviour under realistic sensing, with intervals over flights.

For every behaviour (a family member, :mod:`predictors.training.families`, or a
behaviour of one's own: any ``fly(member, L, steps, rng) -> (steps, L, 3)``),
swarm size and sensing-noise level, ``flights`` flights are sensed as the env
senses them (every ``interval`` steps a ``track_length``-position track with
Gaussian noise per coordinate, :func:`predictors.evaluation.sensed.run_sensed`)
and every predictor forecasts through ``reset``/``sense`` at every instant, bound
to the behaviour's physical bounds as ``for_scenario`` binds it in an env
(:func:`bind`). Per predictor: the RMSE (m, 3-D) at the given horizons over
every instant and UAV, flights weighted equally, a 95% bootstrap interval
resampling flights, and the ratio to the reference predictor's RMSE on the same
flights with a *paired* 95% bootstrap interval (the same resampled flights for
both, so the interval is that of the ratio, not of two separate errors).

Flight i of behaviour m with L UAVs draws from ``np.random.default_rng([seed,
crc32(m), L, i])``, so flights do not depend on which behaviours, sizes or
predictors are selected; the sensing noise has a stream of its own.
"""

from __future__ import annotations

import dataclasses
import zlib
from typing import Any, Callable

import numpy as np

from covert_env.config import make_config

from predictors.evaluation.sensed import run_sensed
from predictors.tracking.limits import SPEED_FACTOR, PhysicalLimits

HORIZONS = (20, 40, 80)
REFERENCE = "constant_turn"

Fly = Callable[[str, int, int, np.random.Generator], np.ndarray]


def bind(predictor: Any, max_turn_rate_radps: float, config=None, scenario: str | None = None) -> Any:
    """Bind a predictor to a behaviour flown at ``config``'s scale (default: the paper preset) with
    turn rates within +-``max_turn_rate_radps``: its bounds and its tracker's turn range, as
    :meth:`~predictors.base.Predictor.for_scenario` sets them from a scenario. A behaviour that is a
    covert_env preset (``scenario``) binds it to that preset's scenario instead, ``config``'s UAVs."""
    cfg = make_config("paper") if config is None else config
    if scenario:
        return predictor.for_scenario(make_config(scenario, num_uavs=cfg.uav.num_uavs))
    limits = PhysicalLimits(SPEED_FACTOR * cfg.uav.uav_speed_mps, float(max_turn_rate_radps), cfg.dt_s)
    for p in (predictor, getattr(predictor, "inner", None)):
        if p is None or not hasattr(p, "tracker_config"):
            continue
        p.limits = limits
        if p.tracker_config is not None:
            p.tracker_config = dataclasses.replace(p.tracker_config, limits=limits,
                                                   turn_range_radps=(-max_turn_rate_radps, max_turn_rate_radps))
    return predictor


def fly_flights(fly: Fly, member: str, num_uavs: int, flights: int, length: int, seed: int = 0) -> np.ndarray:
    """True positions (F, length, L, 3) m of ``flights`` flights of one behaviour."""
    return np.stack([fly(member, num_uavs, length, np.random.default_rng([seed, zlib.crc32(member.encode()), num_uavs, i]))
                     for i in range(flights)])


def family_fly(member: str, num_uavs: int, steps: int, rng: np.random.Generator) -> np.ndarray:
    """:func:`predictors.training.families.simulate_flight` as a ``fly``."""
    from predictors.training.families import simulate_flight

    return simulate_flight(member, num_uavs, steps, rng)


def _ratio_interval(per: np.ndarray, ref: np.ndarray, picks: np.ndarray) -> list[float] | None:
    """Paired bootstrap 95% interval of sqrt(mean per / mean ref) over resampled flights."""
    den = ref[picks].mean(1)
    if (den <= 1e-12).any():
        return None
    boot = np.sqrt(per[picks].mean(1) / den)
    return [float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))]


def flight_picks(seed: int, flights: int, resamples: int) -> np.ndarray:
    """The (resamples, flights) resampled flights every row of one behaviour and size is bootstrapped over."""
    return np.random.default_rng([seed, 17]).integers(0, flights, size=(resamples, flights))


def horizon_summary(per: np.ndarray, ref: np.ndarray, picks: np.ndarray) -> tuple[float, list[float], float | None, list[float] | None]:
    """Per-flight mean squares ``per`` and the reference's ``ref`` (F,) at one horizon: the RMSE, its
    bootstrap 95% interval over ``picks``, the ratio to the reference's RMSE and its paired interval."""
    boot = np.sqrt(per[picks].mean(1))
    ratio = float(np.sqrt(per.mean() / ref.mean())) if ref.mean() > 1e-12 else None
    return (float(np.sqrt(per.mean())), [float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))],
            ratio, _ratio_interval(per, ref, picks))


def sensed_runs(predictors_by_name: dict[str, Any], fly: Fly, member: str, num_uavs: int, noise_m: float,
                max_turn_rate_radps: float, flights: int = 20, steps: int = 800, seed: int = 0, config=None,
                scenario: str | None = None, dropout: float = 0.0, truth: np.ndarray | None = None) -> dict[str, Any]:
    """Each predictor, bound as :func:`bind` binds it, through reset/sense over the same ``flights``
    flights of one behaviour (``truth``: those flights, already flown): the
    :class:`~predictors.evaluation.sensed.SensedRun` per name that :func:`evaluate_behaviour` scores
    at one noise level."""
    cfg = make_config(make_config("paper") if config is None else config, num_uavs=num_uavs)
    if truth is None:
        s = cfg.sensing
        truth = fly_flights(fly, member, num_uavs, flights, s.track_length - 1 + steps + s.prediction_horizon, seed)
    return {name: run_sensed(bind(p, max_turn_rate_radps, cfg, scenario), cfg, truth, steps, noise_m, dropout,
                             seed=seed + 3, scenario_aware=False)
            for name, p in predictors_by_name.items()}


def evaluate_behaviour(factories: dict[str, Callable[[], Any]], fly: Fly, member: str, num_uavs: int,
                       noise_levels, max_turn_rate_radps: float, flights: int = 20, steps: int = 800,
                       horizons=HORIZONS, seed: int = 0, resamples: int = 1000, config=None,
                       info: dict[str, Any] | None = None, dropout: float = 0.0) -> list[dict[str, Any]]:
    """One row per predictor and noise level on one behaviour and swarm size; ``factories[name]()``
    makes a fresh predictor (``factories`` must hold :data:`REFERENCE`). A behaviour that is a
    covert_env preset (``info["scenario"]``) binds the predictors to that preset's scenario.
    ``dropout``: the chance that a UAV is missed at a sensing instant after the first (the env's
    ``sensing_dropout``); a missed UAV's forecast is scored too."""
    if REFERENCE not in factories:
        raise ValueError(f"factories must include {REFERENCE!r} (the reference of the ratios)")
    cfg = make_config(make_config("paper") if config is None else config, num_uavs=num_uavs)
    s = cfg.sensing
    truth = fly_flights(fly, member, num_uavs, flights, s.track_length - 1 + steps + s.prediction_horizon, seed)
    scenario = (info or {}).get("scenario")
    picks = flight_picks(seed, flights, resamples)
    rows = []
    for noise_m in noise_levels:
        runs = sensed_runs({name: make() for name, make in factories.items()}, fly, member, num_uavs, noise_m,
                           max_turn_rate_radps, flights, steps, seed, cfg, scenario, dropout, truth)
        mse = {name: (run.errors ** 2).mean(axis=(1, 3)) for name, run in runs.items()}  # (F, horizon) per flight
        ref = mse[REFERENCE]
        for name, per in mse.items():
            row = {"member": member, "num_uavs": num_uavs, "noise_m": float(noise_m), "dropout": float(dropout),
                   "predictor": name, "flights": flights,
                   **{k: v for k, v in (info or {}).items() if k != "scenario"},
                   "rmse_m": {}, "ci95_m": {}, "ratio": {}, "ratio_ci95": {}}
            for h in horizons:
                k = str(h)
                row["rmse_m"][k], row["ci95_m"][k], row["ratio"][k], row["ratio_ci95"][k] = horizon_summary(
                    per[:, h - 1], ref[:, h - 1], picks)
            rows.append(row)
    return rows


def evaluate_behaviours(factories: dict[str, Callable[[], Any]], members: dict[str, dict[str, Any]], fly: Fly,
                        noise_levels=(0.0, 1.0, 5.0), swarm_sizes=(4, 8), progress=None, **options: Any) -> list[dict]:
    """:func:`evaluate_behaviour` over behaviours, sizes and noise levels; ``members[name]`` holds
    the behaviour's ``max_turn_rate_radps`` and what to record with it (e.g. ``coupled``)."""
    rows = []
    for member, info in members.items():
        info = dict(info)
        wmax = info.pop("max_turn_rate_radps")
        for L in swarm_sizes:
            rows += evaluate_behaviour(factories, fly, member, L, noise_levels, wmax, info=info, **options)
            if progress:
                progress(rows[-1])
    return rows


def family_members(names=None) -> dict[str, dict[str, Any]]:
    """The family's members in :func:`evaluate_behaviours` form."""
    from predictors.training.families import MEMBERS, turn_rate_bound

    from predictors.training.families import PRESET_MEMBERS

    return {m: {"max_turn_rate_radps": turn_rate_bound(m), "coupled": MEMBERS[m].coupled,
                "constant_turn_exact": MEMBERS[m].constant_turn_exact,
                **({"scenario": m} if m in PRESET_MEMBERS else {})} for m in (names or MEMBERS)}
