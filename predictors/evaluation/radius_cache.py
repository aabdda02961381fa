"""Error radii for any scenario: the shipped table where it covers it, else calibrated on demand.

:func:`radius_for` is what ``covert_first+PREDICTOR:calibrated`` is built with. For a
scenario whose swarm motion the shipped table (``predictors/models/calibration.json``,
:mod:`predictors.tracking.radii`) covers, it returns the shipped radii. Otherwise it
calibrates the predictor for that scenario exactly as the shipped table was built
(:mod:`predictors.evaluation.calibration`: split-conformal radii of the 3-D errors per
horizon step on ``flights`` validation flights, seeds from 1,000,000 on, disjoint from
any benchmark episode, at the scenario's own sensing noise, no dropout), with a progress
bar, and caches the result on disk::

    from predictors.evaluation.radius_cache import radius_for

    radii = radius_for("constant_turn", config, coverage=0.95)   # (prediction_horizon,) m
    baselines.get("covert_first", config, radii=radii)

The cache holds one JSON file per *signature*: the scenario's motion
(:func:`predictors.tracking.radii.motion_signature`), its prediction horizon and
sensing noise, the predictor's name, the SHA-256 of its model file (learned and fitted
predictors; a model file of one's own is always calibrated afresh, never looked up in
the shipped table) and the calibration settings. It lives in ``$COVERT_UAV_CACHE``, else
``$XDG_CACHE_HOME/covert-uav``, else ``~/.cache/covert-uav`` (:func:`cache_dir`). Files
are written atomically; a file that cannot be read back or does not match its
signature is refused with a ValueError naming it (delete it to recalibrate).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any, Callable

import numpy as np

from covert_env.config import ScenarioConfig
from covert_env.validation import check_integer

from predictors.tracking.radii import DEFAULT_COVERAGE, _level_key, check_coverage, error_radius, motion_signature

from .calibration import COVERAGES, RADIUS_SLACK_M, conformal_radius, make_predictor, model_file, save_table

#: version of the cache files (a file of another version is recalibrated, not refused)
CACHE_VERSION = 1
DEFAULT_FLIGHTS = 100
DEFAULT_STEPS = 800
_FLIGHTS_MEMO: dict[str, np.ndarray] = {}


def cache_dir() -> Path:
    """Where calibrated radii are cached: $COVERT_UAV_CACHE, $XDG_CACHE_HOME/covert-uav or ~/.cache/covert-uav."""
    if os.environ.get("COVERT_UAV_CACHE"):
        return Path(os.environ["COVERT_UAV_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "covert-uav"


def signature(name: str, config: ScenarioConfig, model_path: str | Path | None = None,
              flights: int = DEFAULT_FLIGHTS, steps: int = DEFAULT_STEPS) -> dict[str, Any]:
    """What decides a calibrated radius: the cache key (see the module docstring)."""
    import predictors

    if not predictors.known(name):
        raise ValueError(f"unknown predictor {name!r}; expected one of {predictors.available()} (each also +tracker)")
    file = model_file(name, model_path)
    digest = None
    if file is not None:
        if not Path(file).is_file():
            raise FileNotFoundError(f"model file {file} of predictor {name!r} does not exist")
        digest = hashlib.sha256(Path(file).read_bytes()).hexdigest()
    return {"version": CACHE_VERSION, "predictor": name, "motion": motion_signature(config),
            "prediction_horizon": config.sensing.prediction_horizon,
            "noise_m": float(getattr(config.sensing, "sensing_noise_m", 0.0)), "model_sha256": digest,
            "flights": flights, "steps": steps, "split": "val", "coverages": list(COVERAGES)}


def cache_path(sig: dict[str, Any], directory: str | Path | None = None) -> Path:
    key = hashlib.sha256(json.dumps(sig, sort_keys=True).encode()).hexdigest()[:20]
    safe = sig["predictor"].replace("+", "_")
    return Path(directory if directory is not None else cache_dir()) / "radii" / f"{safe}-{key}.json"


def read_cached(path: Path, sig: dict[str, Any]) -> dict[str, list[float]] | None:
    """The cached radii per coverage key, None if there is no file; a damaged one is a ValueError."""
    if not path.exists():
        return None
    try:
        body = json.loads(path.read_text())
        ok = isinstance(body, dict) and body.get("signature") == sig and isinstance(body.get("radii"), dict)
        if ok:
            for key in map(_level_key, COVERAGES):
                values = np.asarray(body["radii"][key], dtype=float)
                ok = ok and values.shape == (sig["prediction_horizon"],) and bool(np.isfinite(values).all())
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"calibration cache file {path} is damaged ({err}); delete it to recalibrate") from None
    if not ok:
        raise ValueError(f"calibration cache file {path} is damaged (its contents do not match its signature); "
                         "delete it to recalibrate")
    return body["radii"]


def calibrate_scenario(name: str, config: ScenarioConfig, model_path: str | Path | None = None,
                       flights: int = DEFAULT_FLIGHTS, steps: int = DEFAULT_STEPS,
                       progress: Callable[[str], Any] | bool | None = True) -> dict[str, list[float]]:
    """Radii (horizon,) m per coverage key for this scenario, calibrated now (not cached)."""
    from .sensed import run_sensed, sensed_flights

    flights = check_integer("flights", flights, minimum=2, maximum=10_000)
    steps = check_integer("steps", steps, minimum=1, maximum=100_000)
    memo = json.dumps([motion_signature(config), config.sensing.prediction_horizon, flights, steps], sort_keys=True)
    if memo not in _FLIGHTS_MEMO:
        bar = None
        if progress is True:
            from tqdm import tqdm

            bar = tqdm(total=flights, unit="flight", leave=False, desc=f"calibrating {name}: validation flights")
        _FLIGHTS_MEMO.clear()  # one motion at a time (tens of MB)
        _FLIGHTS_MEMO[memo] = sensed_flights(config, "val", flights, steps,
                                             progress=None if bar is None else bar.update)
        if bar is not None:
            bar.close()
    truth = _FLIGHTS_MEMO[memo]
    import predictors

    predictor = predictors.get(name, path=model_path) if model_path is not None else make_predictor(name)
    noise = float(getattr(config.sensing, "sensing_noise_m", 0.0))
    run = run_sensed(predictor, config, truth, steps, noise, seed=1)
    scores = np.moveaxis(run.errors, 2, -1).reshape(-1, run.errors.shape[2])  # (F I L, horizon)
    if callable(progress):
        progress(f"calibrated {name} on {flights} validation flights")
    return {_level_key(c): np.round(conformal_radius(scores, c) + RADIUS_SLACK_M, 2).tolist() for c in COVERAGES}


def radius_for(name: str, config: ScenarioConfig, coverage: float = DEFAULT_COVERAGE, *,
               model_path: str | Path | None = None, flights: int = DEFAULT_FLIGHTS, steps: int = DEFAULT_STEPS,
               directory: str | Path | None = None, progress: Callable[[str], Any] | bool | None = True,
               use_shipped: bool = True) -> np.ndarray:
    """Radii (prediction_horizon,) m for ``name``'s forecasts on ``config`` at ``coverage``: the
    shipped table's where it covers the scenario (and no ``model_path`` is given), else the cached
    on-demand calibration, else a new one (then cached). ``progress``: True for a tqdm bar, a
    callable for messages, None for silence."""
    coverage = check_coverage(coverage)
    if _level_key(coverage) not in map(_level_key, COVERAGES):
        raise ValueError(f"coverage={coverage} is not calibrated; calibrated coverages: {list(COVERAGES)}")
    if use_shipped and model_path is None:
        try:
            return error_radius(name, config, coverage=coverage)
        except ValueError:  # the table does not cover this predictor, motion or noise level
            pass
    sig = signature(name, config, model_path, flights, steps)
    path = cache_path(sig, directory)
    radii = read_cached(path, sig)
    if radii is None:
        radii = calibrate_scenario(name, config, model_path, flights, steps, progress)
        save_table({"signature": sig, "radii": radii}, path)
    return np.asarray(radii[_level_key(coverage)], dtype=float)
