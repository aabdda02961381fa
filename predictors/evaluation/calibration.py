"""Forecast error radii: how far off a forecast is, per horizon step, at a stated coverage.

For each predictor, swarm motion and sensing-noise level, the radius r_k of
horizon step k is the split-conformal quantile of the 3-D forecast errors at
step k on held-out validation flights (:mod:`predictors.evaluation.sensed`: whole
800-step episodes, sensed every interval through ``sense``, every instant and
UAV a score): with n scores, the ceil((n + 1) c)-th smallest, so that on fresh
flights the error is within r_k with probability at least c (docs/model.md
section 5). Calibration uses no dropout and no delay; a delay d only shifts the
step (the forecast for d + k steps after the sensed time uses r_{d+k}).

The table ships as ``predictors/models/calibration.json``, keyed by predictor
name, then by *motion* (``PRESET/L`` for L UAVs, 4 and 8): presets whose swarms fly the same (``hard`` flies as
``paper``, ``hard_flocking`` as ``flocking``) share one entry, found from the
config itself, so any config with a calibrated motion gets its radii. Noise
levels between the calibrated ones use the next larger level (conservative).
Rebuild it with ``python -m predictors.evaluation.calibration`` (a few minutes, one core);
``--predictors A,B --update`` recalibrates only those rows of the shipped table (after retraining a model).
The table records the SHA-256 of each learned predictor's model file (``model_sha256``), so a
model file changed without recalibrating is caught (``tests/test_calibration.py``).
"""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from covert_env.config import PRESETS
from covert_env.validation import check_integer, check_nonnegative

from predictors.tracking.radii import DEFAULT_PATH, FORMAT_VERSION, _level_key, check_coverage, load_table, motion_signature

COVERAGES = (0.9, 0.95, 0.99)
SWARM_SIZES = (4, 8)
NOISE_LEVELS_M = (0.0, 0.2, 1.0, 5.0)
#: slack added to every conformal quantile (m)
RADIUS_SLACK_M = 0.05
#: what the shipped table calibrates: through sense, as the env uses them
DEFAULT_PREDICTORS = ("last_seen", "constant_velocity", "constant_turn", "dmd", "gkae", "kae", "gkae+tracker", "kae+tracker")


def conformal_radius(scores: np.ndarray, coverage: float) -> np.ndarray:
    """Split-conformal quantile per column: scores (n, horizon) -> (horizon,), the
    ceil((n + 1) coverage)-th smallest score of each column."""
    coverage = check_coverage(coverage)
    n = scores.shape[0]
    rank = math.ceil((n + 1) * coverage)
    if rank > n:
        raise ValueError(f"{n} calibration scores are too few for coverage {coverage}: need at least {math.ceil(coverage / (1 - coverage))}")
    return np.sort(scores, axis=0)[rank - 1]


def model_file(name: str, path: str | Path | None = None) -> Path | None:
    """The model file predictor ``name`` loads (``path`` if given), None for a predictor without one."""
    import importlib

    import predictors

    if path is not None:
        return Path(path)
    base = name[: -len(predictors.TRACKED_SUFFIX)] if name.endswith(predictors.TRACKED_SUFFIX) else name
    module_name, cls_name = predictors.REGISTRY[base].split(":")
    cls = getattr(importlib.import_module(module_name), cls_name)
    if hasattr(cls, "default_path"):  # a learned model: NAME+tracker loads the tracked model (predictors.get)
        return cls.default_path(tracked=name.endswith(predictors.TRACKED_SUFFIX) and base in predictors.LEARNED)
    found = getattr(sys.modules[cls.__module__], "DEFAULT_PATH", None) if hasattr(cls, "load_default") else None
    return None if found is None else Path(found)


def model_digests(names: Sequence[str]) -> dict[str, str]:
    """SHA-256 of the model file each of ``names`` loads (the learned ones; the others have none)."""
    import hashlib

    out = {}
    for name in names:
        file = model_file(name, None)
        if file is not None:
            out[name] = hashlib.sha256(Path(file).read_bytes()).hexdigest()
    return out


def make_predictor(name: str):
    """A registry name, or ``NAME+tracker`` for the generic tracked path."""
    import predictors

    return predictors.get(name)


def calibrate(
    names: Sequence[str] = DEFAULT_PREDICTORS,
    presets: Sequence[str] | None = None,
    noise_levels: Sequence[float] = NOISE_LEVELS_M,
    flights: int = 200,
    steps: int = 800,
    coverages: Sequence[float] = COVERAGES,
    swarm_sizes: Sequence[int] = SWARM_SIZES,
    progress=None,
) -> dict[str, Any]:
    """The radius table (a JSON-ready dict) from ``flights`` validation flights per motion
    (each preset's swarm at each of ``swarm_sizes``)."""
    from predictors.evaluation.sensed import run_sensed, scenario, sensed_flights

    flights = check_integer("flights", flights, minimum=2, maximum=10_000)
    steps = check_integer("steps", steps, minimum=1, maximum=100_000)
    coverages = [check_coverage(c) for c in coverages]
    levels = [check_nonnegative("noise level", x, unit="m") for x in noise_levels]
    motions: dict[str, dict[str, Any]] = {}
    for preset in presets or list(PRESETS):
        for size in swarm_sizes:
            sig = motion_signature(scenario(preset, size))
            if not any(m["signature"] == sig for m in motions.values()):
                motions[f"{preset}/{size}"] = {"signature": sig, "presets": [], "preset": preset, "num_uavs": size}
            next(m for m in motions.values() if m["signature"] == sig)["presets"].append(preset)
    entries: dict[str, Any] = {}
    for motion, info in motions.items():
        config = scenario(info["preset"], info["num_uavs"])
        truth = sensed_flights(config, "val", flights, steps)
        for name in names:
            per_noise = {}
            for level in levels:
                run = run_sensed(make_predictor(name), config, truth, steps, level, seed=1)
                scores = np.moveaxis(run.errors, 2, -1).reshape(-1, run.errors.shape[2])  # (F I L, horizon)
                per_noise[_level_key(level)] = {
                    _level_key(c): np.round(conformal_radius(scores, c) + RADIUS_SLACK_M, 2).tolist()
                    for c in coverages
                }
                if progress:
                    progress(f"{name} {motion} noise {level} m")
            entries.setdefault(name, {})[motion] = per_noise
    return {
        "format_version": FORMAT_VERSION,
        "what": "conformal error radii (m, 3-D) per horizon step 1..p, through sense, no dropout",
        "split": "val",
        "flights": flights,
        "steps": steps,
        "coverages": coverages,
        "noise_levels_m": levels,
        "motions": {m: info for m, info in motions.items()},
        "model_sha256": model_digests(names),
        "radii": entries,
    }


def save_table(table: dict[str, Any], path: str | Path = DEFAULT_PATH) -> Path:
    """Write atomically (a temporary file renamed over the target)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(table, f, separators=(",", ":"))
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)
    load_table.cache_clear()
    return path


def update_table(old: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    """``old`` with the rows of ``new``'s predictors replaced; both must be calibrated alike (the same
    flights, steps, coverages, noise levels and motions), else ValueError naming what differs."""
    keys = ("format_version", "split", "flights", "steps", "coverages", "noise_levels_m", "motions")
    differ = [k for k in keys if old.get(k) != new.get(k)]
    if differ:
        raise ValueError(f"the table to update was calibrated differently: {differ} differ "
                         f"(got {[new.get(k) for k in differ]}, the table has {[old.get(k) for k in differ]})")
    return {**old, "model_sha256": {**old.get("model_sha256", {}), **new.get("model_sha256", {})},
            "radii": {**old["radii"], **new["radii"]}}


def main(argv: Sequence[str] | None = None) -> None:
    import argparse
    import time

    parser = argparse.ArgumentParser(description="Rebuild the shipped error-radius table (predictors/models/calibration.json).")
    parser.add_argument("--flights", type=int, default=200, help="validation flights per motion (default 200)")
    parser.add_argument("--predictors", default=",".join(DEFAULT_PREDICTORS), help="comma-separated names")
    parser.add_argument("--out", default=str(DEFAULT_PATH), help="output JSON (default: the shipped table)")
    parser.add_argument("--update", action="store_true",
                        help="replace only these predictors' rows of the table at --out, keep the others")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    old = load_table(args.out) if args.update else None  # fails before any work if there is none
    table = calibrate(args.predictors.split(","), flights=args.flights, progress=lambda m: print(f"[{time.perf_counter() - t0:6.1f}s] {m}", flush=True))
    print(f"wrote {save_table(table if old is None else update_table(old, table), args.out)}")


if __name__ == "__main__":
    main()
