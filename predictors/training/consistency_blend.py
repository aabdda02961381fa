"""Fit the consistency blend of a tracked learned model (:mod:`predictors.learned.consistency_blend`).

On the family's flights sensed as the env senses them (every member and swarm size, at each noise
level and interval of the fit, ``flights`` flights from seed ``seed``, not the flights of the
family evaluation), the tracked model runs as shipped through ``reset``/``sense``; at every
UAV-instant that is neither broad nor a first sight the fit records the tracker's consistency c,
the learned forecast l, the tracker's constant turn m and straight line s, and the truth y. Then,
per noise level of the fit:

* the bin edges are the ``quantiles`` of c over every such UAV-instant at that level;
* with ``alignment`` set, the UAV-instants are split by the UAV's swarm alignment at that instant
  (:func:`predictors.base.swarm_alignment` of the tracker's velocities, at least ``alignment``
  or not), each part with gains of its own; ``apart_only`` sets the aligned part's gains to 0 (the
  learned forecast for a UAV flying with its swarm, where the network's coupling is what a plain
  forecast lacks); with ``near_m`` set, each part is split again by whether another UAV is within
  that distance (:func:`predictors.learned.consistency_blend.nearest_distance`), and ``far_only``
  sets the near parts' gains to 0 as well: with both, only a UAV that is off its swarm's heading
  and has no other UAV within ``near_m`` (one flying on its own) is blended;
* per part, bin and horizon step k, the gains (a_k, b_k) minimise the sum over groups (member, size,
  interval) of each group's squared error of l + a (m - l) + b (s - l) relative to constant
  turn's own mean squared error, a member where constant turn is exact weighted
  ``exact_weight`` times: every group counts by its relative error, not by its metres (a 2x2
  least-squares system per bin and step);
* the gains are smoothed over ``smooth`` steps and clipped to ``CT_GAIN_RANGE`` and
  ``CV_GAIN_RANGE``;
* with ``kept_horizon``, the parts that ``apart_only`` / ``far_only`` keep at the learned forecast
  take instead one gain a_k per step, the same in every bin, with b = 0 (a horizon gain 1 - a_k
  on the learned correction, as the clean GKAE's): ``"parts"`` fits one for each kept part,
  ``"formation"`` only for the UAVs both aligned with their swarm and near another (the last part).
  Neither is shipped: docs/predictors.md says what they did.

Run (one process, some minutes)::

    python -m predictors.training.consistency_blend --model gkae --apart-only --near 200 --far-only \
        --out outputs/models/consistency/gkae_tracked.pt

(the shipped files' settings) prints the gains at step 80 and, per group (member, size, noise
level, interval), the MSE at step 80 relative to constant turn of the learned forecast and of
the blend, and writes the model file with the gains (``--report``: a JSON of the fit).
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
from predictors.learned.consistency_blend import (CT_GAIN_RANGE, CV_GAIN_RANGE, ConsistencyBlend, gain_group,
                                                  nearest_distance, num_groups)
from predictors.training.broad_blend import smoothed


#: the values of ``ConsistencyFit.kept_horizon``
KEPT_HORIZON = (None, "parts", "formation")


@dataclass(frozen=True)
class ConsistencyFit:
    """Settings of the fit (see the module docstring)."""

    noise_levels_m: tuple[float, ...] = (0.2, 0.5, 1.0, 2.0, 5.0)
    intervals: tuple[int, ...] = (80, 150)
    swarm_sizes: tuple[int, ...] = (4, 8)
    flights: int = 8
    instants: int = 6
    dropout: float = 0.1
    horizon: int = 160
    exact_weight: float = 4.0
    quantiles: tuple[float, ...] = (10.0, 25.0, 50.0, 75.0, 90.0)
    smooth: int = 9
    seed: int = 2
    alignment: float | None = 0.8  # None: one set of gains for every UAV
    apart_only: bool = False  # with alignment: gains 0 (the learned forecast) for the aligned UAVs
    near_m: float | None = None  # also split by another UAV within this distance (m)
    far_only: bool = False  # with near_m: gains 0 (the learned forecast) for the near UAVs
    kept_horizon: str | None = None  # "parts" / "formation": horizon gains for the kept UAVs (module docstring)

    def validate(self) -> None:
        for field in ("noise_levels_m", "intervals", "swarm_sizes", "quantiles"):
            if not getattr(self, field):
                raise ValueError(f"{field} must name at least one value, got {getattr(self, field)!r}")
        levels = [check_real("noise_levels_m", x, minimum=0.0, maximum=100.0, min_inclusive=False) for x in self.noise_levels_m]
        if any(b <= a for a, b in zip(levels, levels[1:])):
            raise ValueError(f"noise_levels_m must be increasing, got {self.noise_levels_m!r}")
        q = [check_real("quantiles", x, minimum=0.0, maximum=100.0) for x in self.quantiles]
        if any(b <= a for a, b in zip(q, q[1:])):
            raise ValueError(f"quantiles must be increasing, got {self.quantiles!r}")
        for s in self.intervals:
            check_integer("intervals", s, minimum=1, maximum=10_000)
        for L in self.swarm_sizes:
            check_integer("swarm_sizes", L, minimum=1, maximum=64)
        check_integer("flights", self.flights, minimum=1)
        check_integer("instants", self.instants, minimum=2)
        check_real("dropout", self.dropout, minimum=0.0, maximum=0.9)
        check_integer("horizon", self.horizon, minimum=2, maximum=2000)
        check_real("exact_weight", self.exact_weight, minimum=0.0)
        check_integer("smooth", self.smooth, minimum=1)
        if self.alignment is not None:
            check_real("alignment", self.alignment, minimum=-1.0, maximum=1.0)
        elif self.apart_only:
            raise ValueError("apart_only needs an alignment threshold, got alignment=None")
        if self.near_m is not None:
            check_real("near_m", self.near_m, minimum=0.0, min_inclusive=False)
        elif self.far_only:
            raise ValueError("far_only needs a nearness distance, got near_m=None")
        if self.kept_horizon not in KEPT_HORIZON:
            raise ValueError(f"kept_horizon must be one of {KEPT_HORIZON}, got {self.kept_horizon!r}")
        if self.kept_horizon == "parts" and not (self.apart_only or self.far_only):
            raise ValueError("kept_horizon='parts' fits the UAVs apart_only or far_only keep: set one of them")
        if self.kept_horizon == "formation" and not (self.apart_only and self.far_only):
            raise ValueError("kept_horizon='formation' fits the aligned and near UAVs: set apart_only and far_only")


def group_stats(model, member: str, num_uavs: int, noise_m: float, interval: int, fit: ConsistencyFit) -> dict:
    """Per usable UAV-instant of one group (module docstring): its consistency ``c`` (n,) and swarm
    alignment ``alignment`` (n,), and per
    horizon step the normal equations' terms ``A`` (n, K, 2, 2) and ``b`` (n, K, 2) of the gains,
    and the squared errors of constant turn ``ct`` and of the learned forecast ``learned`` (n, K)."""
    from predictors.base import tracked
    from predictors.swarm_geometry import swarm_alignment
    from predictors.evaluation.family_sensed import bind, family_fly, fly_flights
    from predictors.evaluation.sensed import run_sensed
    from predictors.training.families import PRESET_MEMBERS, turn_rate_bound

    cfg = make_config("paper", num_uavs=num_uavs, sensing_interval=interval, prediction_horizon=fit.horizon)
    steps = interval * fit.instants
    truth = fly_flights(family_fly, member, num_uavs, fit.flights, cfg.sensing.track_length - 1 + steps + fit.horizon, fit.seed)
    inner = copy.deepcopy(model)
    inner.consistency_blend = None
    p = bind(tracked(inner), turn_rate_bound(member), cfg, member if member in PRESET_MEMBERS else None)
    seen: dict[str, list] = {"c": [], "broad": [], "turn": [], "straight": [], "alignment": [], "nearest": []}
    sense = p.sense

    def recorded(*args, **kwargs):
        p._tracker.record_consistency = True
        out = sense(*args, **kwargs)
        t = p._tracker
        seen["c"].append(t.consistency.copy())
        seen["broad"].append(t.broad.copy())
        seen["turn"].append(t.forecast(fit.horizon))
        seen["straight"].append(t.state.forecast(fit.horizon, turning=False))
        seen["alignment"].append(swarm_alignment(t.state.velocity))
        seen["nearest"].append(nearest_distance(t.state.position))
        return out

    p.sense = recorded
    run = run_sensed(p, cfg, truth, steps, noise_m, fit.dropout, seed=fit.seed + 3, scenario_aware=False)
    c = np.stack(seen["c"], 1)  # (F, I, L)
    use = np.isfinite(c) & ~np.stack(seen["broad"], 1)
    pick = lambda a: np.moveaxis(a, 2, -2)[use]  # noqa: E731  (F, I, K, L, 3) -> (n, K, 3)
    learned, y = pick(run.forecasts), pick(run.futures)
    D = np.stack([pick(np.stack(seen["turn"], 1)) - learned, pick(np.stack(seen["straight"], 1)) - learned], -1)
    r = y - learned
    return {"c": c[use], "alignment": np.stack(seen["alignment"], 1)[use], "nearest": np.stack(seen["nearest"], 1)[use], "A": np.einsum("nkxi,nkxj->nkij", D, D).astype(np.float32),
            "b": np.einsum("nkxi,nkx->nki", D, r).astype(np.float32),
            "ct": ((y - learned - D[..., 0]) ** 2).sum(-1).astype(np.float32), "learned": (r**2).sum(-1).astype(np.float32)}


def blend_groups(group: dict, fit: ConsistencyFit) -> np.ndarray:
    """Each UAV-instant's gain group (n,), as the blend assigns it at run time (:func:`gain_group`)."""
    return gain_group(group["alignment"], group["nearest"], (len(group["c"]),), fit.alignment, fit.near_m)


def subset(group: dict, mask: np.ndarray) -> dict:
    """The UAV-instants of a :func:`group_stats` group where ``mask`` (n,) holds."""
    return {k: v[mask] for k, v in group.items()}


def step_weights(g: dict, weight: float) -> np.ndarray:
    """A group's weight per horizon step (K,): ``weight`` over constant turn's MSE of all its
    UAV-instants (``ct_mean``, else of those given), so every group counts by its relative error."""
    return weight / np.maximum(g["ct_mean"] if "ct_mean" in g else g["ct"].mean(0), 1e-12)


def solve_gains(groups: list[dict], weights: list[float], edges: np.ndarray, smooth: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The gains (a, b), each (len(edges) + 1, K), from :func:`group_stats` of groups at one noise
    level and each group's weight (module docstring); a group's constant-turn MSE, which scales
    its weight, is that of all its UAV-instants (``ct_mean``, else of those given)."""
    K = groups[0]["A"].shape[1]
    A, b = np.zeros((len(edges) + 1, K, 2, 2)), np.zeros((len(edges) + 1, K, 2))
    for g, weight in zip(groups, weights):
        if not len(g["c"]):
            continue
        w = step_weights(g, weight)
        bins = np.digitize(g["c"], edges)
        for k in np.unique(bins):
            A[k] += w[:, None, None] * g["A"][bins == k].sum(0)
            b[k] += w[:, None] * g["b"][bins == k].sum(0)
    A += 1e-9 * np.eye(2) * np.maximum(np.trace(A, axis1=-2, axis2=-1), 1.0)[..., None, None]
    x = np.linalg.solve(A, b[..., None])[..., 0]  # (bins, K, 2)
    if smooth > 1:
        x = np.apply_along_axis(smoothed, 1, x, smooth)  # along the horizon, per bin and gain
    return np.clip(x[..., 0], *CT_GAIN_RANGE), np.clip(x[..., 1], *CV_GAIN_RANGE)


def solve_kept_gain(groups: list[dict], weights: list[float], smooth: int = 1) -> np.ndarray:
    """One gain a_k on constant turn per horizon step (K,), the same for every consistency bin, with
    b = 0: the least-squares multiplier of m - l over the UAV-instants given, each group weighted as
    in :func:`solve_gains`. a < 0 amplifies the learned correction; 1 - a is a horizon gain on it."""
    K = groups[0]["A"].shape[1]
    num, den = np.zeros(K), np.zeros(K)
    for g, weight in zip(groups, weights):
        if not len(g["c"]):
            continue
        w = step_weights(g, weight)
        num += w * g["b"][..., 0].sum(0)
        den += w * g["A"][..., 0, 0].sum(0)
    return np.clip(smoothed(num / np.maximum(den, 1e-12), smooth), *CT_GAIN_RANGE)


def kept_parts(kept: np.ndarray, mode: str | None) -> list[int]:
    """The parts (indices into ``kept``, (G,) bool) that take horizon gains under ``kept_horizon=mode``:
    none, every kept part, or only the last (aligned and near)."""
    if mode is None:
        return []
    if mode == "formation":
        return [len(kept) - 1] if kept[-1] else []
    return [int(j) for j in np.flatnonzero(kept)]


def relative_mse(g: dict, a: np.ndarray, b: np.ndarray, edges: np.ndarray, k: int, parts: np.ndarray | None = None) -> float:
    """A group's MSE at step k with gains (a, b) ((bins, K), or (parts, bins, K) with each
    UAV-instant's part ``parts`` (n,)), relative to constant turn's."""
    bins = np.digitize(g["c"], edges)
    if a.ndim == 3:
        a, b = a[parts, bins], b[parts, bins]  # (n, K)
    else:
        a, b = a[bins], b[bins]
    x = np.stack([a[:, k], b[:, k]], -1)  # (n, 2)
    err = g["learned"][:, k] - 2 * (x * g["b"][:, k]).sum(-1) + np.einsum("ni,nij,nj->n", x, g["A"][:, k], x)
    return float(err.sum() / max(g["ct"][:, k].sum(), 1e-12))


def fit(model, fit: ConsistencyFit = ConsistencyFit(), members=None, progress=print) -> tuple[ConsistencyBlend, dict]:
    """Fit the blend for ``model`` (a tracked learned predictor's inner model): the blend and a
    report (the settings and, per group, the MSE relative to constant turn at step 80 of the
    learned forecast and of the blend)."""
    from predictors.training.families import MEMBERS

    fit.validate()
    names = list(members or MEMBERS)
    unknown = [m for m in names if m not in MEMBERS]
    if unknown:
        raise ValueError(f"members must be family members ({sorted(MEMBERS)}), got {unknown}")
    edges_all, ct_all, cv_all, table = [], [], [], {}
    k = min(80, fit.horizon) - 1
    for noise in fit.noise_levels_m:
        groups, weights, keys = [], [], []
        for member in names:
            for L in fit.swarm_sizes:
                for S in fit.intervals:
                    groups.append(group_stats(model, member, L, noise, S, fit))
                    weights.append(fit.exact_weight if MEMBERS[member].constant_turn_exact else 1.0)
                    keys.append(f"{member}/{L}/{noise:g}/{S}")
            if progress:
                progress(f"{noise:g} m {member}: {sum(len(g['c']) for g, key in zip(groups, keys) if key.startswith(member + '/'))} UAV-instants")
        pooled = np.concatenate([g["c"] for g in groups])
        if not len(pooled):
            raise ValueError(f"no UAV-instant past its first sight at {noise:g} m: raise instants or flights")
        edges = np.percentile(pooled, fit.quantiles)
        part = [blend_groups(g, fit) for g in groups]
        G = num_groups(fit.alignment, fit.near_m)
        in_part = lambda j: [{**subset(g, p == j), "ct_mean": g["ct"].mean(0)} for g, p in zip(groups, part)]  # noqa: E731
        solved = [solve_gains(in_part(j), weights, edges, fit.smooth) for j in range(G)]
        a, b = np.stack([x[0] for x in solved]), np.stack([x[1] for x in solved])  # (parts, bins, K)
        kept = np.zeros(G, dtype=bool)
        if fit.apart_only:
            kept |= np.arange(G) >= G // 2  # the aligned parts come after the apart ones
        if fit.far_only:
            kept |= np.arange(G) % 2 == 1  # near is the low bit of the group
        a[kept], b[kept] = 0.0, 0.0
        for j in kept_parts(kept, fit.kept_horizon):
            a[j] = solve_kept_gain(in_part(j), weights, fit.smooth)
        edges_all.append(edges), ct_all.append(a), cv_all.append(b)
        for key, g, p in zip(keys, groups, part):
            if len(g["c"]):
                table[key] = {"count": len(g["c"]), "learned": float(g["learned"][:, k].sum() / max(g["ct"][:, k].sum(), 1e-12)),
                              "blend": relative_mse(g, a, b, edges, k, p)}
    blend = ConsistencyBlend(np.array(fit.noise_levels_m), np.array(edges_all), np.array(ct_all), np.array(cv_all),
                             alignment=fit.alignment, near_m=fit.near_m)
    return blend, {"fit": dataclasses.asdict(fit), "relative_mse_at_80": table}


def main(argv: list[str] | None = None) -> int:
    from predictors.training.broad_blend import comma_numbers, model_arguments, tracked_model

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    model_arguments(p, "settings, per-group errors")
    p.add_argument("--flights", type=int, default=ConsistencyFit.flights)
    p.add_argument("--instants", type=int, default=ConsistencyFit.instants)
    p.add_argument("--exact-weight", type=float, default=ConsistencyFit.exact_weight,
                   help="weight of a member where constant turn is exact, against 1 for the others")
    p.add_argument("--members", default="", help="comma list of family members (default: all)")
    p.add_argument("--noise-levels", type=comma_numbers, default=ConsistencyFit.noise_levels_m, help="comma list (m)")
    p.add_argument("--intervals", type=comma_numbers, default=ConsistencyFit.intervals, help="comma list of sensing intervals (steps)")
    p.add_argument("--sizes", type=comma_numbers, default=ConsistencyFit.swarm_sizes, help="comma list of swarm sizes")
    p.add_argument("--alignment", type=float, default=ConsistencyFit.alignment,
                   help="fit apart the UAVs whose swarm alignment is at least this and the rest")
    p.add_argument("--no-alignment", action="store_true", help="one set of gains for every UAV")
    p.add_argument("--apart-only", action="store_true", help="gains 0 (the learned forecast) for the aligned UAVs")
    p.add_argument("--near", type=float, default=None, help="also fit apart the UAVs with another within this distance (m)")
    p.add_argument("--far-only", action="store_true", help="with --near: gains 0 (the learned forecast) for the near UAVs")
    p.add_argument("--kept-horizon", choices=KEPT_HORIZON[1:], default=None,
                   help="horizon gains instead of 0 for the UAVs --apart-only / --far-only keep: each kept part "
                        "('parts') or only the aligned and near one ('formation')")
    a = p.parse_args(argv)
    model = tracked_model(a)
    as_int = lambda xs, name: tuple(int(x) if float(x).is_integer() else check_integer(name, x) for x in xs)  # noqa: E731
    settings = ConsistencyFit(noise_levels_m=a.noise_levels, intervals=as_int(a.intervals, "--intervals"),
                              swarm_sizes=as_int(a.sizes, "--sizes"), flights=a.flights, instants=a.instants, exact_weight=a.exact_weight,
                              alignment=None if a.no_alignment else a.alignment, apart_only=a.apart_only,
                              near_m=a.near, far_only=a.far_only, kept_horizon=a.kept_horizon)
    blend, report = fit(model, settings, [m.strip() for m in a.members.split(",") if m.strip()] or None)
    for i, level in enumerate(blend.noise_levels_m):
        k = min(79, blend.ct_gain.shape[3] - 1)
        for j in range(blend.ct_gain.shape[1]):
            name = f" group {j}" if blend.num_groups > 1 else ""
            print(f"{level:g} m{name}: edges {np.round(blend.edges[i], 1).tolist()}; at step {k + 1} "
                  f"a {np.round(blend.ct_gain[i, j, :, k], 2).tolist()} b {np.round(blend.cv_gain[i, j, :, k], 2).tolist()}")
    save_fitted(model, "consistency_blend", blend, report, a.out, a.report)
    return 0


def save_fitted(model, name: str, blend, report: dict, out: str, report_path: str = "") -> None:
    """Print a blend fit's per-group table, put ``blend`` on ``model`` as attribute ``name`` and into
    its info (with the fit's settings), write the model file to ``out`` and the report to ``report_path``."""
    from predictors.learned.fileio import atomic_write

    for key, row in report["relative_mse_at_80"].items():
        print(f"{key:30s} n={row['count']:4d}  MSE / constant turn at 80: learned {row['learned']:.3f}  blend {row['blend']:.3f}")
    model.info = {**model.info, name: {**blend.to_info(), "fit": report["fit"]}}
    setattr(model, name, blend)
    model.save(out)
    if report_path:
        atomic_write(report_path, lambda fh: fh.write(json.dumps(report, indent=1).encode()))
    print(f"wrote {out}")


if __name__ == "__main__":
    raise SystemExit(main())
