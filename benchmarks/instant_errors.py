"""Forecast error at 80 steps per sensing instant: which instants of a sensed flight make a
forecaster's RMSE (``covert-uav eval-family`` pools every instant of an 800-step flight).

    python benchmarks/instant_errors.py --behaviours benchmarks/heldout_swarms_2.py --member boids
    python benchmarks/instant_errors.py --member circles --noise 5 --uavs 8

Flights, sensing and binding as in :mod:`predictors.evaluation.family_sensed` (the same
flights as its row for that member, size and noise level). Each forecaster is run through
``reset``/``sense`` at every instant; a row is the RMSE (m, 3-D) at ``--horizon`` steps of the
forecasts made at instant i (every UAV and flight), and the last column pools them all.
``gkae+tracker:round8`` is the shipped tracked GKAE without its aligned blend (the round-4
rule: the mixture at every broad UAV), ``gkae+tracker:learned`` the learned forecast at broad
UAVs too (``mixture_where_broad = False``).
"""

from __future__ import annotations

import argparse

import numpy as np

DEFAULT = "constant_turn,constant_velocity+tracker,gkae+tracker:round8,gkae+tracker,gkae+tracker:learned"


def make(name: str):
    """A predictor by registry name, or ``gkae+tracker:round8`` / ``:learned`` (module docstring)."""
    import predictors

    base, _, variant = name.partition(":")
    p = predictors.get(base)
    if variant not in ("", "round8", "learned"):
        raise ValueError(f"forecaster variant must be round8 or learned, got {name!r}")
    if variant and not hasattr(getattr(p, "inner", None), "mixture_where_broad"):
        raise ValueError(f"{name!r}: only a tracked learned forecaster has the {variant} variant")
    if variant == "round8":
        p.inner.broad_blend_aligned = None
    elif variant == "learned":
        p.inner.mixture_where_broad = False
    return p


def instant_rmse(names: list[str], fly, member: str, num_uavs: int, noise_m: float, flights: int = 20,
                 steps: int = 800, horizon: int = 80, max_turn_rate_radps: float = 0.3,
                 scenario: str | None = None) -> dict[str, np.ndarray]:
    """Per forecaster, the RMSE (m) at ``horizon`` of each instant's forecasts, then of all of them
    (``scenario``: a covert_env preset the forecasters are bound to, as for the family's presets)."""
    from covert_env.config import make_config
    from predictors.evaluation.family_sensed import sensed_runs

    cfg = make_config(make_config("paper"), num_uavs=num_uavs)
    if not 1 <= horizon <= cfg.sensing.prediction_horizon:
        raise ValueError(f"horizon must be in 1..{cfg.sensing.prediction_horizon}, got {horizon}")
    runs = sensed_runs({name: make(name) for name in names}, fly, member, num_uavs, noise_m, max_turn_rate_radps,
                       flights, steps, config=cfg, scenario=scenario)
    out = {}
    for name, run in runs.items():
        sq = run.errors[:, :, horizon - 1] ** 2  # (F, I, L)
        out[name] = np.append(np.sqrt(sq.mean(axis=(0, 2))), np.sqrt(sq.mean()))
    return out


def main(argv: list[str] | None = None) -> int:
    from pathlib import Path

    from predictors.evaluation.behaviours import load_behaviours as _behaviours

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--behaviours", default="", help="a behaviours file, relative to the working directory or to the "
                   "repository (default: the training family)")
    p.add_argument("--member", required=True)
    p.add_argument("--uavs", type=int, default=4)
    p.add_argument("--noise", type=float, default=1.0, help="sensing noise std per coordinate, m")
    p.add_argument("--flights", type=int, default=20)
    p.add_argument("--horizon", type=int, default=80)
    p.add_argument("--forecasters", default=DEFAULT)
    a = p.parse_args(argv)
    path = Path(a.behaviours) if a.behaviours else None
    if path is not None and not path.is_file() and (Path(__file__).resolve().parents[1] / path).is_file():
        path = Path(__file__).resolve().parents[1] / path  # e.g. benchmarks/heldout_swarms_2.py from elsewhere
    members, fly = _behaviours(path)
    if a.member not in members:
        raise SystemExit(f"--member must be one of {sorted(members)}, got {a.member!r}")
    rows = instant_rmse(a.forecasters.split(","), fly, a.member, a.uavs, a.noise, a.flights, horizon=a.horizon,
                        max_turn_rate_radps=members[a.member]["max_turn_rate_radps"],
                        scenario=members[a.member].get("scenario"))
    n = len(next(iter(rows.values()))) - 1
    print(f"{a.member}, {a.uavs} UAVs, {a.noise:g} m: RMSE (m) at {a.horizon} steps of the forecasts made at each sensing instant")
    print("| forecaster | " + " | ".join(str(i + 1) for i in range(n)) + " | all |")
    print("|---|" + "---|" * (n + 1))
    for name, r in rows.items():
        print(f"| {name} | " + " | ".join(f"{x:.1f}" for x in r) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
