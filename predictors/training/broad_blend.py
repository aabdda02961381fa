"""The broad-instant blend: how much of a tracked learned model's correction to keep where the tracker is broad.

Where a UAV's turn weights are broad (no one turn rate yet: its first noisy sensing instant),
a tracked learned model forecasts the tracker's own mixture forecast m
(:meth:`predictors.base._Adapter._mixture_where_broad`) instead of its learned forecast l. This
module fits the share g_k per horizon step k that the model keeps of its correction there,
mixture + g_k (l - m), on the family's flights sensed as the env senses them:

* every member and swarm size is flown for ``flights`` flights (seed ``seed``, not the flights of
  the family evaluation) and sensed at every noise level and interval of the fit, through
  ``reset``/``sense``, once with the mixture alone (g = 0) and once with the learned forecast
  everywhere (g = 1) on the same sensed tracks; the two differ exactly at the broad UAV-instants,
  so d = l - m is zero elsewhere and needs no mask;
* per step k, g_k minimises the sum over groups (member, size, noise, interval) of each group's
  mean squared error at the broad instants relative to the mixture's own, a member where constant
  turn is exact weighted ``exact_weight`` times, so every group counts by its relative error, not
  by its metres: g_k = sum_g w_g <d, y - m>_g / sum_g w_g |d|^2_g, with w_g = weight_g / MSE_g(m),
  clipped to [0, 1] (the learned correction is never extrapolated nor reversed);
* with ``alignment`` set, the broad UAV-instants are split in two by how well the UAV flies with
  its swarm at that instant (:func:`predictors.base.swarm_alignment` of the tracker's velocities,
  at least ``alignment`` or not), and each part gets gains of its own (``aligned_gain`` and
  ``gain``): one gain per step cannot tell a swarm holding one heading, where the network's prior
  beats the mixture's uniform one, from UAVs circling independently, where it does not;
  ``aligned_only`` keeps the mixture (gains 0) for the rest, where the members on which constant
  turn is exact lose most;
* the gains are smoothed over ``smooth`` steps (a running mean) and stored in the model file's
  info (``broad_blend``: the gains and the fit's settings), which :class:`LearnedPredictor` reads.

Run (one process, a few minutes)::

    python -m predictors.training.broad_blend --model gkae --out outputs/models/blend/gkae_tracked.pt

prints per member the relative error at broad instants with g = 0, the fitted g and g = 1, and
writes the model file with the gains (and ``--report`` a JSON of the fit).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
from dataclasses import dataclass

import numpy as np

from covert_env.config import make_config
from covert_env.validation import check_integer, check_real


@dataclass(frozen=True)
class BlendFit:
    """Settings of the fit (see the module docstring)."""

    noise_levels_m: tuple[float, ...] = (0.5, 1.0, 2.0, 5.0)
    intervals: tuple[int, ...] = (80, 150)
    swarm_sizes: tuple[int, ...] = (4, 8)
    flights: int = 8
    instants: int = 4  # sensing instants per flight (broad instants are mostly the first)
    dropout: float = 0.1
    horizon: int = 160
    exact_weight: float = 4.0
    smooth: int = 9
    seed: int = 1
    alignment: float | None = None  # None: one set of gains for every broad UAV
    aligned_only: bool = False  # with alignment: gains 0 (the mixture) for the UAVs not aligned

    def validate(self) -> None:
        for field in ("noise_levels_m", "intervals", "swarm_sizes"):
            if not getattr(self, field):
                raise ValueError(f"{field} must name at least one value, got {getattr(self, field)!r}")
        for x in self.noise_levels_m:
            check_real("noise_levels_m", x, minimum=0.0, maximum=100.0)
        for s in self.intervals:
            check_integer("intervals", s, minimum=1, maximum=10_000)
        for L in self.swarm_sizes:
            check_integer("swarm_sizes", L, minimum=1, maximum=64)
        check_integer("flights", self.flights, minimum=1)
        check_integer("instants", self.instants, minimum=1)
        check_real("dropout", self.dropout, minimum=0.0, maximum=0.9)
        check_integer("horizon", self.horizon, minimum=1, maximum=2000)
        check_real("exact_weight", self.exact_weight, minimum=0.0)
        check_integer("smooth", self.smooth, minimum=1)
        if self.alignment is not None:
            check_real("alignment", self.alignment, minimum=-1.0, maximum=1.0)
        elif self.aligned_only:
            raise ValueError("aligned_only needs an alignment threshold, got alignment=None")


def group_sums(model, member: str, num_uavs: int, noise_m: float, interval: int,
               fit: BlendFit) -> dict[str, dict[str, np.ndarray]]:
    """Per horizon step, over the broad UAV-instants of one group: sum <d, y - m>, sum |d|^2,
    sum |y - m|^2 and sum |y - l|^2 (m the mixture, l the learned forecast, y the truth), and the
    count; under ``"all"``, and with ``fit.alignment`` also under ``"aligned"`` and ``"apart"``
    (the UAV-instants whose :func:`~predictors.base.swarm_alignment` is at least it, and the rest)."""
    from predictors.base import tracked
    from predictors.evaluation.family_sensed import bind, family_fly, fly_flights
    from predictors.evaluation.sensed import run_sensed
    from predictors.training.families import PRESET_MEMBERS, turn_rate_bound

    cfg = make_config("paper", num_uavs=num_uavs, sensing_interval=interval, prediction_horizon=fit.horizon)
    steps = interval * fit.instants
    truth = fly_flights(family_fly, member, num_uavs, fit.flights, cfg.sensing.track_length - 1 + steps + fit.horizon, fit.seed)
    runs, alignment = [], []
    for keep_learned in (False, True):
        inner = copy.deepcopy(model)
        inner.mixture_where_broad, inner.broad_blend, inner.broad_blend_aligned = not keep_learned, None, None
        p = tracked(inner)
        p = bind(p, turn_rate_bound(member), cfg, member if member in PRESET_MEMBERS else None)
        if not keep_learned:  # record each instant's alignment (the mixture run computes it where any UAV is broad)
            sense = p.sense

            def recorded(*args, _sense=sense, _p=p, **kwargs):
                _p.last_alignment = np.zeros((fit.flights, num_uavs))
                out = _sense(*args, **kwargs)
                alignment.append(_p.last_alignment)
                return out

            p.sense = recorded
        runs.append(run_sensed(p, cfg, truth, steps, noise_m, fit.dropout, seed=fit.seed + 3, scenario_aware=False))
    m, l, y = runs[0].forecasts, runs[1].forecasts, runs[0].futures  # (F, I, horizon, L, 3)
    d, r = l - m, y - m
    broad = (d != 0).any(axis=(2, 4))  # (F, I, L)
    parts = {"all": broad}
    if fit.alignment is not None:
        aligned = np.stack(alignment, axis=1) >= fit.alignment  # (F, I, L)
        parts.update(aligned=broad & aligned, apart=broad & ~aligned)
    out = {}
    for name, mask in parts.items():
        sel = lambda a: np.moveaxis(a, 2, -2)[mask]  # noqa: E731  (n, horizon, 3)
        dd, rr, ee = sel(d), sel(r), sel(y - l)
        out[name] = {"num": (dd * rr).sum((0, 2)), "den": (dd * dd).sum((0, 2)), "mix": (rr * rr).sum((0, 2)),
                     "learned": (ee * ee).sum((0, 2)), "count": np.array(len(dd))}
    return out


def fit_gains(groups: dict[tuple, dict[str, np.ndarray]], weights: dict[tuple, float], smooth: int = 1) -> np.ndarray:
    """The gains g_k of the module docstring from :func:`group_sums` per group and each group's weight."""
    num = den = 0.0
    for key, s in groups.items():
        if s["count"] == 0:
            continue
        w = weights[key] / np.maximum(s["mix"] / s["count"], 1e-12)
        num, den = num + w * s["num"], den + w * s["den"]
    g = np.where(np.asarray(den) > 0, np.asarray(num) / np.maximum(den, 1e-300), 0.0)
    if smooth > 1 and np.ndim(g):
        g = smoothed(g, smooth)
    return np.clip(g, 0.0, 1.0)


def smoothed(x: np.ndarray, width: int) -> np.ndarray:
    """A centred moving mean of a 1-D ``x`` over ``width`` steps, the ends padded with their own values."""
    if width <= 1:
        return x.copy()
    pad = np.pad(x, (width // 2, width - 1 - width // 2), mode="edge")
    return np.convolve(pad, np.ones(width) / width, mode="valid")


def relative_error(s: dict[str, np.ndarray], g: np.ndarray) -> np.ndarray:
    """A group's MSE at its broad instants with gains ``g``, relative to the mixture's, per step."""
    blended = s["mix"] - 2 * g * s["num"] + g * g * s["den"]
    return blended / np.maximum(s["mix"], 1e-12)


def fit(model, fit: BlendFit = BlendFit(), members=None, progress=print) -> dict:
    """Fit the gains for ``model`` (a tracked learned predictor's inner model); returns the
    ``broad_blend`` info: the gains (with ``fit.alignment``, also ``aligned_gain`` and
    ``alignment``), the fit's settings and per group the relative errors at step 80."""
    from predictors.training.families import MEMBERS

    fit.validate()
    sums, weights = {}, {}
    for member in members or MEMBERS:
        for L in fit.swarm_sizes:
            for noise in fit.noise_levels_m:
                for S in fit.intervals:
                    key = (member, L, float(noise), S)
                    sums[key] = group_sums(model, member, L, noise, S, fit)
                    weights[key] = fit.exact_weight if MEMBERS[member].constant_turn_exact else 1.0
            if progress:
                progress(f"{member} L={L}: {sum(int(sums[k]['all']['count']) for k in sums if k[:2] == (member, L))} broad UAV-instants")
    k = min(80, fit.horizon) - 1
    parts = {"gain": "all"} if fit.alignment is None else {"gain": "apart", "aligned_gain": "aligned"}
    info, table = {}, {}
    for field, part in parts.items():
        groups = {key: s[part] for key, s in sums.items()}
        g = fit_gains(groups, weights, fit.smooth)
        if fit.aligned_only and part == "apart":
            g = np.zeros_like(g)
        info[field] = [round(float(x), 6) for x in g]
        for key, s in groups.items():
            table["/".join(map(str, key)) + ("" if part == "all" else f"/{part}")] = {
                "count": int(s["count"]), "g0": 1.0,
                "fitted": float(relative_error(s, g)[k]) if s["count"] else None,
                "g1": float(s["learned"][k] / max(s["mix"][k], 1e-12)) if s["count"] else None}
    if fit.alignment is not None:
        info["alignment"] = fit.alignment
    return {**info, "fit": dataclasses.asdict(fit), "relative_mse_at_80": table}


def comma_numbers(text: str) -> tuple[float, ...]:
    """An option of comma-separated numbers (``--noise-levels``)."""
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def model_arguments(p: argparse.ArgumentParser, what: str) -> None:
    """The options every fit on a shipped tracked model takes: --model, --model-file, --out, --report."""
    p.add_argument("--model", default="gkae", help="a learned registry name; its shipped tracked model is fitted")
    p.add_argument("--model-file", default=None, help="fit this tracked model file instead of the shipped one")
    p.add_argument("--out", required=True, help="the model file with the fitted gains")
    p.add_argument("--report", default="", help=f"also write the fit ({what}) to this JSON file")


def tracked_model(a: argparse.Namespace):
    """The tracked model the options name (one torch thread, seeded), refusing a name that is not learned."""
    import torch

    import predictors

    torch.set_num_threads(1)
    torch.manual_seed(0)
    if a.model not in predictors.LEARNED:
        raise ValueError(f"--model must be a learned predictor ({sorted(predictors.LEARNED)}), got {a.model!r}")
    return predictors.get(a.model, **({"path": a.model_file} if a.model_file else {"tracked": True}))


def main(argv: list[str] | None = None) -> int:
    from predictors.learned.fileio import atomic_write

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    model_arguments(p, "gains, per-group errors")
    p.add_argument("--flights", type=int, default=BlendFit.flights)
    p.add_argument("--exact-weight", type=float, default=BlendFit.exact_weight)
    p.add_argument("--members", default="", help="comma list of family members (default: all)")
    p.add_argument("--noise-levels", type=comma_numbers, default=BlendFit.noise_levels_m, help="comma list of sensing noise levels (m)")
    p.add_argument("--alignment", type=float, default=None,
                   help="fit separate gains for broad UAVs whose swarm alignment is at least this (default: one set)")
    p.add_argument("--aligned-only", action="store_true", help="with --alignment: the mixture (gains 0) for the others")
    a = p.parse_args(argv)
    model = tracked_model(a)
    settings = BlendFit(noise_levels_m=a.noise_levels, flights=a.flights, exact_weight=a.exact_weight, alignment=a.alignment,
                        aligned_only=a.aligned_only)
    info = fit(model, settings, [m.strip() for m in a.members.split(",") if m.strip()] or None)
    for field in ("gain", "aligned_gain"):
        if field in info:
            g = np.asarray(info[field])
            print(f"{field}: step 1 {g[0]:.3f}, 20 {g[19]:.3f}, 80 {g[79]:.3f}, 160 {g[-1]:.3f}; mean {g.mean():.3f}")
    for key, row in info["relative_mse_at_80"].items():
        if row["count"]:
            print(f"{key:36s} n={row['count']:4d}  MSE/mixture at 80: g=1 {row['g1']:.3f}  fitted {row['fitted']:.3f}")
    model.info = {**model.info, "broad_blend": {k: v for k, v in info.items() if k != "relative_mse_at_80"}}
    model.broad_blend = np.asarray(info["gain"])
    if "aligned_gain" in info:
        model.broad_blend_aligned, model.broad_alignment = np.asarray(info["aligned_gain"]), info["alignment"]
    model.save(a.out)
    if a.report:
        atomic_write(a.report, lambda fh: fh.write(json.dumps(info, indent=1).encode()))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
