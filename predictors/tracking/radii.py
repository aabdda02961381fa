"""Forecast error radii at run time: the shipped table of calibrated radii, looked up.

For each predictor, swarm motion and sensing-noise level, the radius r_k of
horizon step k is the split-conformal quantile of the 3-D forecast errors at
step k on held-out validation flights, so that on fresh flights the error is
within r_k with probability at least the coverage (docs/model.md section 5).
The table is built by :mod:`predictors.evaluation.calibration` and ships as
``predictors/models/calibration.json``, keyed by predictor name, then by
*motion* (``PRESET/L`` for L UAVs): presets whose swarms fly the same
(``hard`` flies as ``paper``, ``hard_flocking`` as ``flocking``) share one
entry, found from the config itself (:func:`motion_signature`), so any config
with a calibrated motion gets its radii. Noise levels between the calibrated
ones use the next larger level (conservative).

This module is the run-time half: it reads tables and imports no evaluation code.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from covert_env.config import ScenarioConfig, make_config
from covert_env.validation import check_nonnegative, check_real

DEFAULT_PATH = Path(__file__).resolve().parents[1] / "models" / "calibration.json"
DEFAULT_COVERAGE = 0.95
FORMAT_VERSION = 1


def check_coverage(coverage: Any) -> float:
    """A coverage strictly between 0 and 1."""
    return check_real("coverage", coverage, minimum=0.0, maximum=1.0, min_inclusive=False, max_inclusive=False)


def motion_signature(config: ScenarioConfig | str) -> dict[str, Any]:
    """The settings that decide how the swarm flies and how it is sensed over time (not the
    altitude, the ground network, the detection or the sensing noise)."""
    cfg = make_config(config) if isinstance(config, str) else config
    uav = {k: v for k, v in asdict(cfg.uav).items() if k != "uav_altitude_m"}
    s = cfg.sensing
    return {**uav, "dt_s": cfg.dt_s, "sensing_interval": s.sensing_interval, "track_length": s.track_length}


@lru_cache(maxsize=4)
def load_table(path: str | Path = DEFAULT_PATH) -> dict[str, Any]:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no calibration table at {path}: build it with `python -m predictors.evaluation.calibration`")
    table = json.loads(path.read_text())
    if table.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{path}: calibration format_version {table.get('format_version')!r}, expected {FORMAT_VERSION}")
    return table


def error_radius(
    predictor: str,
    config: ScenarioConfig | str,
    noise_m: float | None = None,
    coverage: float = DEFAULT_COVERAGE,
    path: str | Path = DEFAULT_PATH,
) -> np.ndarray:
    """Radii (p,) m for horizon steps 1..p: the forecast of step k is within ``r[k-1]`` of the
    truth with probability ``coverage``. ``config``: a config or preset name; ``noise_m``: the
    sensing noise (None: the config's ``sensing_noise_m``, 0 if it has none)."""
    coverage = check_coverage(coverage)
    cfg = make_config(config) if isinstance(config, str) else config
    if noise_m is None:
        noise_m = getattr(cfg.sensing, "sensing_noise_m", 0.0)
    noise_m = check_nonnegative("noise_m", noise_m, unit="m")
    table = load_table(path)
    name = getattr(predictor, "name", predictor)
    if name not in table["radii"]:
        raise ValueError(f"predictor {name!r} is not calibrated; calibrated: {sorted(table['radii'])} (see python -m predictors.evaluation.calibration)")
    sig = motion_signature(cfg)
    motion = next((m for m, info in table["motions"].items() if info["signature"] == sig), None)
    if motion is None:
        raise ValueError(f"no calibrated motion matches this config's swarm (calibrated: {sorted(table['motions'])}); "
                         "calibrate it with predictors.evaluation.radius_cache.radius_for(name, config) and pass "
                         "the radii on (covert_first: radii=...); the benchmark does so itself")
    levels = sorted(table["noise_levels_m"])
    above = [x for x in levels if x >= noise_m - 1e-12]
    if not above:
        raise ValueError(f"noise_m={noise_m} m is above the largest calibrated level {levels[-1]} m")
    key = _level_key(coverage)
    per_coverage = table["radii"][name][motion][_level_key(above[0])]
    if key not in per_coverage:
        raise ValueError(f"coverage={coverage} is not calibrated; calibrated coverages: {table['coverages']}")
    return np.asarray(per_coverage[key], dtype=float)


def coverage_of(errors: np.ndarray, radius: np.ndarray) -> float:
    """Share of forecast errors (..., horizon, L) within the radius (horizon,) of their step."""
    return float((errors <= radius[:, None]).mean())


def _level_key(x: float) -> str:
    return repr(float(x))
