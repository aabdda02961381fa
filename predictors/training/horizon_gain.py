"""Fit the horizon gain of a clean-track learned model (:attr:`predictors.learned.base.LearnedPredictor.horizon_gain`).

A network trained with a squared loss over its whole horizon, and gated by a gate fitted on
that loss, keeps one compromise scale for its correction: on the family's clean flights the
shipped GKAE's correction turns out too strong over the first steps, too timid towards the end of
its training horizon and less useful past it, where its roll-out drifts. The horizon gain is one multiplier per horizon step on the (gated) correction, so the
forecast is

    m + h_k (l - m)

with l the model's forecast and m constant turn (the model's own base). On clean flights of every
family member and swarm size (``flights`` flights of ``flight_steps`` steps each, from seeds of
their own: ``[seed, member index, size, flight]``, none of them a training, validation,
test or evaluation flight), cut into windows of ``track_length`` positions every ``stride``
steps, the fit takes, per step k, the h_k that minimises the sum over groups (member, size) of
each group's squared error relative to constant turn's own mean squared error there (floored at
``floor_m2``, so a member where constant turn is exact counts by its metres; such a member weighs
``exact_weight`` times): a one-number least-squares problem per step. The gains are then
smoothed over ``smooth`` steps and clipped to ``GAIN_RANGE``. The same is computed on a second
set of flights (``validation_flights``, the seed ``seed + 1``) to report, per group, the RMSE at
step 80 over constant turn's with and without the gains.

Run (one process, some minutes)::

    python -m predictors.training.horizon_gain --model gkae --out outputs/models/horizon/gkae.pt

prints the gains and the validation table and writes a copy of the model file with the gains
(``--report``: a JSON of the fit). A tracked model (``NAME+tracker``) is refused: its forecasts
are shaped through the tracker's blends (:mod:`predictors.training.consistency_blend`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from covert_env.validation import check_integer, check_real
from predictors.training.broad_blend import smoothed
from predictors.training.families import MEMBERS, simulate_flight
from predictors.training.windows import cut_windows

#: the bounds the fitted gains are clipped to
GAIN_RANGE = (0.0, 2.0)


@dataclass(frozen=True)
class HorizonGainFit:
    """Settings of the fit (see the module docstring); ``horizon`` in steps, ``floor_m2`` in m^2."""

    swarm_sizes: tuple[int, ...] = (4, 8)
    flights: int = 8
    validation_flights: int = 8
    flight_steps: int = 1200
    track_length: int = 10
    stride: int = 40
    horizon: int = 200
    exact_weight: float = 4.0
    floor_m2: float = 1.0
    smooth: int = 9
    seed: int = 3

    def validate(self) -> None:
        if not self.swarm_sizes:
            raise ValueError(f"swarm_sizes must name at least one size, got {self.swarm_sizes!r}")
        for L in self.swarm_sizes:
            check_integer("swarm_sizes", L, minimum=1, maximum=64)
        check_integer("flights", self.flights, minimum=1, maximum=10_000)
        check_integer("validation_flights", self.validation_flights, minimum=0, maximum=10_000)
        check_integer("track_length", self.track_length, minimum=3, maximum=1000)
        check_integer("stride", self.stride, minimum=1, maximum=100_000)
        check_integer("horizon", self.horizon, minimum=1, maximum=10_000)
        check_integer("smooth", self.smooth, minimum=1, maximum=1001)
        check_integer("seed", self.seed, minimum=0, maximum=2**31)
        check_integer("flight_steps", self.flight_steps, minimum=self.track_length + self.horizon, maximum=1_000_000)
        check_real("exact_weight", self.exact_weight, minimum=0.0)
        check_real("floor_m2", self.floor_m2, minimum=0.0, min_inclusive=False)


def group_sums(model, member: str, L: int, fit: HorizonGainFit, seed: int, flights: int,
               gain: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Per horizon step, means over one group's windows and UAVs of <d, e>, <d, d> and <e, e>, with
    d = l - b the model's correction without gains (l its forecast, b its base: the forecast with every
    gain 0) and e = y - b (y the truth); and the squared errors of the model without gains (``l0``),
    with ``gain`` (``ll``, the same without one) and of constant turn (``cc``)."""
    from predictors.classical.constant_turn import ConstantTurn

    reference = ConstantTurn()
    sums = {key: np.zeros(fit.horizon) for key in ("de", "dd", "ee", "l0", "ll", "cc")}
    count = 0
    index = sorted(MEMBERS).index(member)
    kept = model.horizon_gain
    try:
        for f in range(flights):
            traj = simulate_flight(member, L, fit.flight_steps, np.random.default_rng([seed, index, L, f]))
            tracks, futures = cut_windows(traj, fit.track_length, fit.horizon, fit.stride)
            model.horizon_gain = None
            learned = model.predict_batch(tracks, fit.horizon)
            model.horizon_gain = np.zeros(1)
            base = model.predict_batch(tracks, fit.horizon)
            model.horizon_gain = gain
            gained = learned if gain is None else model.predict_batch(tracks, fit.horizon)
            d, e = learned - base, futures - base
            sums["de"] += (d * e).sum(-1).sum((0, 2))
            sums["dd"] += (d * d).sum(-1).sum((0, 2))
            sums["ee"] += (e * e).sum(-1).sum((0, 2))
            sums["l0"] += ((learned - futures) ** 2).sum(-1).sum((0, 2))
            sums["ll"] += ((gained - futures) ** 2).sum(-1).sum((0, 2))
            sums["cc"] += ((reference.predict_batch(tracks, fit.horizon) - futures) ** 2).sum(-1).sum((0, 2))
            count += tracks.shape[0] * tracks.shape[2]
    finally:
        model.horizon_gain = kept
    return {key: v / count for key, v in sums.items()}


def solve(groups: list[dict[str, np.ndarray]], weights: list[float], fit: HorizonGainFit) -> np.ndarray:
    """The gains (horizon,): per step, argmin_h sum_g w_g |e - h d|^2 / max(<e, e>, floor)."""
    num, den = np.zeros(fit.horizon), np.zeros(fit.horizon)
    for g, w in zip(groups, weights):
        scale = w / np.maximum(g["ee"], fit.floor_m2)
        num += scale * g["de"]
        den += scale * g["dd"]
    raw = np.where(den > 0, num / np.where(den > 0, den, 1.0), 1.0)
    return np.clip(smoothed(raw, fit.smooth), *GAIN_RANGE)


def rmse_ratio(g: dict[str, np.ndarray], k: int, key: str = "ll") -> float | None:
    """The model's RMSE at step k + 1 (``key``: ``l0`` without gains, ``ll`` with them) over constant
    turn's (None where constant turn is exact)."""
    return None if g["cc"][k] <= 1e-12 else float(np.sqrt(g[key][k] / g["cc"][k]))


def fit_gain(model, fit: HorizonGainFit = HorizonGainFit(), members: list[str] | None = None,
             progress: Callable[[str], Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
    """The gains (horizon,) for ``model`` (a clean-track learned predictor) and a report: the
    settings and, per group of the validation flights, the RMSE at step 80 with and without them."""
    fit.validate()
    if getattr(model.config, "state_features", 0):
        raise ValueError(f"model: the horizon gain is fitted for a clean-track model; {type(model).__name__} reads the "
                         f"tracker's features (a tracked model), whose forecasts the tracker's blends shape")
    names = list(members or MEMBERS)
    unknown = [m for m in names if m not in MEMBERS]
    if unknown:
        raise ValueError(f"members must be family members ({sorted(MEMBERS)}), got {unknown}")
    keys = [(m, L) for m in names for L in fit.swarm_sizes]
    groups, weights = [], []
    for member, L in keys:
        groups.append(group_sums(model, member, L, fit, fit.seed, fit.flights))
        weights.append(fit.exact_weight if MEMBERS[member].constant_turn_exact else 1.0)
        if progress:
            progress(f"fit {member}/{L}")
    gain = solve(groups, weights, fit)
    k = min(80, fit.horizon) - 1
    table = {}
    for member, L in keys if fit.validation_flights else []:
        g = group_sums(model, member, L, fit, fit.seed + 1, fit.validation_flights, gain)
        table[f"{member}/{L}"] = {"coupled": MEMBERS[member].coupled, "constant_turn_exact": MEMBERS[member].constant_turn_exact,
                                  "ratio": rmse_ratio(g, k, "l0"), "ratio_with_gain": rmse_ratio(g, k),
                                  "rmse_m": float(np.sqrt(g["l0"][k])), "rmse_m_with_gain": float(np.sqrt(g["ll"][k]))}
        if progress:
            progress(f"validation {member}/{L}")
    return gain, {"fit": dataclasses.asdict(fit), "members": names, f"validation_at_{k + 1}": table}


def main(argv: list[str] | None = None) -> int:
    import torch

    import predictors
    from predictors.learned.fileio import atomic_write

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default="gkae", help="a learned registry name; its shipped clean-track model is fitted")
    p.add_argument("--model-file", default=None, help="fit this clean-track model file instead of the shipped one")
    p.add_argument("--out", required=True, help="the model file with the fitted gains")
    p.add_argument("--report", "--json", default="", help="also write the fit (settings, gains, validation table) to this JSON file")
    p.add_argument("--flights", type=int, default=HorizonGainFit.flights)
    p.add_argument("--validation-flights", type=int, default=HorizonGainFit.validation_flights)
    p.add_argument("--horizon", type=int, default=HorizonGainFit.horizon, help="steps; past it the last gain holds")
    p.add_argument("--exact-weight", type=float, default=HorizonGainFit.exact_weight)
    p.add_argument("--members", default="", help="comma list of family members (default: all)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    a = p.parse_args(argv)
    if a.model not in predictors.LEARNED:
        raise SystemExit(f"--model must be a learned predictor ({sorted(predictors.LEARNED)}), got {a.model!r}")
    torch.set_num_threads(1)
    torch.manual_seed(0)
    model = predictors.get(a.model, **({"path": a.model_file} if a.model_file else {}))
    model.horizon_gain = None  # fitted on the model's own correction
    settings = HorizonGainFit(flights=a.flights, validation_flights=a.validation_flights, horizon=a.horizon,
                              exact_weight=a.exact_weight)
    gain, report = fit_gain(model, settings, [m.strip() for m in a.members.split(",") if m.strip()] or None,
                            None if a.quiet else (lambda line: print(line, flush=True)))
    steps = [k for k in (10, 20, 40, 80, 160, 200) if k <= len(gain)]
    print("gain at steps " + ", ".join(f"{k}: {gain[k - 1]:.3f}" for k in steps))
    key = next(k for k in report if k.startswith("validation_at_"))
    for name, row in report[key].items():
        ratio = "" if row["ratio"] is None else f"over constant turn {row['ratio']:.3f} -> {row['ratio_with_gain']:.3f}; "
        print(f"{name:16s} {key.removeprefix('validation_')}: {ratio}RMSE {row['rmse_m']:.2f} -> {row['rmse_m_with_gain']:.2f} m")
    command = "python -m predictors.training.horizon_gain " + " ".join(argv if argv is not None else sys.argv[1:])
    model.info = {**model.info, "horizon_gain": {"gain": gain.tolist(), "fit": report["fit"], "command": command}}
    model.horizon_gain = gain
    model.save(a.out)
    if a.report:
        body = {"command": command, "gain": gain.tolist(), **report}
        atomic_write(a.report, lambda fh: fh.write(json.dumps(body, indent=1).encode()))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
