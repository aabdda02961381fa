"""Fit the clean-track blend of a clean-track learned model (:mod:`predictors.learned.clean_blend`).

On the family's flights sensed perfectly (every member and swarm size, at each interval of the fit,
``flights`` flights from seed ``seed``, not the flights of the family evaluation), the model runs
as shipped (without a blend) through ``reset``/``sense``; at every UAV-instant after a UAV's first
the fit records its turn miss c, the learned forecast l, constant turn m and the straight line s
from the same sensed track (as the blend computes them at run time), and the truth y. Then:

* the bin edges are the ``quantiles`` of c over every such UAV-instant;
* per bin and horizon step k, the gains (a_k, b_k) minimise the sum over groups (member, size,
  interval) of each group's squared error of l + a (m - l) + b (s - l) relative to constant turn's
  own mean squared error (floored at :data:`ERROR_FLOOR_M2`: constant turn is exact on some
  members), a member where constant turn is exact weighted ``exact_weight`` times
  (:func:`predictors.training.consistency_blend.solve_gains`, the tracked blend's solver);
* the gains are smoothed over ``smooth`` steps and clipped to the tracked blend's ranges.

Run (one process, a few minutes)::

    python -m predictors.training.clean_blend --model gkae --out outputs/models/clean/gkae.pt

prints the gains at step 80 and, per group (member, size, interval), the MSE at step 80 relative to
constant turn of the learned forecast and of the blend, and writes the model file with the gains
(``--report``: a JSON of the fit).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
from dataclasses import dataclass

import numpy as np

from covert_env.config import make_config
from covert_env.validation import check_integer, check_real
from predictors.learned.clean_blend import CleanTrackBlend, turn_miss
from predictors.training.consistency_blend import relative_mse, save_fitted, solve_gains


#: a group's constant-turn MSE below this (m^2) counts as this in its weight: on clean tracks constant
#: turn is exact on some members, and a weight over an MSE of zero would let them decide every gain
ERROR_FLOOR_M2 = 1.0


@dataclass(frozen=True)
class CleanFit:
    """Settings of the fit (see the module docstring)."""

    intervals: tuple[int, ...] = (80, 150)
    swarm_sizes: tuple[int, ...] = (4, 8)
    flights: int = 8
    instants: int = 6
    horizon: int = 160
    exact_weight: float = 4.0
    quantiles: tuple[float, ...] = (10.0, 25.0, 50.0, 75.0, 90.0)
    smooth: int = 9
    seed: int = 2
    reference_steps: int = 80

    def validate(self) -> None:
        for field in ("intervals", "swarm_sizes", "quantiles"):
            if not getattr(self, field):
                raise ValueError(f"{field} must name at least one value, got {getattr(self, field)!r}")
        q = [check_real("quantiles", x, minimum=0.0, maximum=100.0) for x in self.quantiles]
        if any(b <= a for a, b in zip(q, q[1:])):
            raise ValueError(f"quantiles must be increasing, got {self.quantiles!r}")
        for s in self.intervals:
            check_integer("intervals", s, minimum=1, maximum=10_000)
        for L in self.swarm_sizes:
            check_integer("swarm_sizes", L, minimum=1, maximum=64)
        check_integer("flights", self.flights, minimum=1)
        check_integer("instants", self.instants, minimum=2)
        check_integer("horizon", self.horizon, minimum=2, maximum=2000)
        check_real("exact_weight", self.exact_weight, minimum=0.0)
        check_integer("smooth", self.smooth, minimum=1)
        check_integer("reference_steps", self.reference_steps, minimum=1, maximum=2000)
        if self.horizon < max(self.intervals):
            raise ValueError(f"horizon={self.horizon} must be at least the longest interval, {max(self.intervals)}: "
                             "a forecast lasts until the next sensing instant")


def group_stats(model, member: str, num_uavs: int, interval: int, fit: CleanFit) -> dict:
    """Per UAV-instant after a first sight, of one group: its turn miss ``c`` (n,), and per horizon
    step the normal equations' terms ``A`` (n, K, 2, 2) and ``b`` (n, K, 2) of the gains, and the
    squared errors of constant turn ``ct`` and of the learned forecast ``learned`` (n, K)."""
    from predictors.evaluation.family_sensed import bind, family_fly, fly_flights
    from predictors.evaluation.sensed import run_sensed
    from predictors.training.families import PRESET_MEMBERS, turn_rate_bound

    cfg = make_config("paper", num_uavs=num_uavs, sensing_interval=interval, prediction_horizon=fit.horizon)
    steps = interval * fit.instants
    truth = fly_flights(family_fly, member, num_uavs, fit.flights, cfg.sensing.track_length - 1 + steps + fit.horizon, fit.seed)
    plain = copy.deepcopy(model)
    plain.clean_blend = None
    p = bind(plain, turn_rate_bound(member), cfg, member if member in PRESET_MEMBERS else None)
    run = run_sensed(p, cfg, truth, steps, 0.0, 0.0, seed=fit.seed + 3, scenario_aware=False)
    turn, straight = p._plain_forecasters()  # bound as the model is: what the blend uses at run time
    F, I, H, L, _ = run.tracks.shape
    tracks = run.tracks.reshape(F * I, H, L, 3)
    m = turn.predict_batch(tracks, fit.horizon).reshape(run.forecasts.shape)
    s = straight.predict_batch(tracks, fit.horizon).reshape(run.forecasts.shape)
    c = np.full((F, I, L), np.nan)
    c[:, 1:] = turn_miss(turn, run.tracks[:, :-1].reshape(-1, H, L, 3), np.full(((I - 1) * F, L), interval),
                         run.tracks[:, 1:, -1].reshape(-1, L, 3), fit.reference_steps).reshape(F, I - 1, L)
    use = np.isfinite(c)
    pick = lambda a: np.moveaxis(a, 2, -2)[use]  # noqa: E731  (F, I, K, L, 3) -> (n, K, 3)
    learned, y = pick(run.forecasts), pick(run.futures)
    D = np.stack([pick(m) - learned, pick(s) - learned], -1)
    r = y - learned
    ct = ((y - learned - D[..., 0]) ** 2).sum(-1).astype(np.float32)
    return {"c": c[use], "A": np.einsum("nkxi,nkxj->nkij", D, D).astype(np.float32),
            "b": np.einsum("nkxi,nkx->nki", D, r).astype(np.float32), "ct": ct, "learned": (r**2).sum(-1).astype(np.float32),
            "ct_mean": np.maximum(ct.mean(0), ERROR_FLOOR_M2)}


def fit(model, fit: CleanFit = CleanFit(), members=None, progress=print) -> tuple[CleanTrackBlend, dict]:
    """Fit the blend for ``model`` (a clean-track learned predictor): the blend and a report (the
    settings and, per group, the MSE relative to constant turn at step 80 of the learned forecast
    and of the blend)."""
    from predictors.training.families import MEMBERS

    fit.validate()
    if getattr(model, "tracker_config", None) is not None or getattr(model.config, "state_features", 0):
        raise ValueError("the clean-track blend is for a clean-track model (no tracker, no tracker features); "
                         f"{type(model).__name__} reads the tracker's input: fit its consistency blend instead")
    names = list(members or MEMBERS)
    unknown = [m for m in names if m not in MEMBERS]
    if unknown:
        raise ValueError(f"members must be family members ({sorted(MEMBERS)}), got {unknown}")
    groups, weights, keys = [], [], []
    for member in names:
        for L in fit.swarm_sizes:
            for S in fit.intervals:
                groups.append(group_stats(model, member, L, S, fit))
                weights.append(fit.exact_weight if MEMBERS[member].constant_turn_exact else 1.0)
                keys.append(f"{member}/{L}/{S}")
        if progress:
            progress(f"{member}: {sum(len(g['c']) for g, key in zip(groups, keys) if key.startswith(member + '/'))} UAV-instants")
    pooled = np.concatenate([g["c"] for g in groups])
    if not len(pooled):
        raise ValueError("no UAV-instant past its first sight: raise instants or flights")
    edges = np.percentile(pooled, fit.quantiles)
    a, b = solve_gains(groups, weights, edges, fit.smooth)
    k = min(80, fit.horizon) - 1
    table = {key: {"count": len(g["c"]), "learned": float(g["learned"][:, k].sum() / max(g["ct"][:, k].sum(), 1e-12)),
                   "blend": relative_mse(g, a, b, edges, k)} for key, g in zip(keys, groups) if len(g["c"])}
    blend = CleanTrackBlend(edges, a, b, reference_steps=fit.reference_steps)
    return blend, {"fit": dataclasses.asdict(fit), "relative_mse_at_80": table}


def main(argv: list[str] | None = None) -> int:
    import torch

    import predictors
    from predictors.training.broad_blend import comma_numbers

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default="gkae", help="a learned registry name; its shipped clean-track model is fitted")
    p.add_argument("--model-file", default=None, help="fit this clean-track model file instead of the shipped one")
    p.add_argument("--out", required=True, help="the model file with the fitted gains")
    p.add_argument("--report", default="", help="also write the fit (settings, per-group errors) to this JSON file")
    p.add_argument("--flights", type=int, default=CleanFit.flights)
    p.add_argument("--instants", type=int, default=CleanFit.instants)
    p.add_argument("--exact-weight", type=float, default=CleanFit.exact_weight,
                   help="weight of a member where constant turn is exact, against 1 for the others")
    p.add_argument("--members", default="", help="comma list of family members (default: all)")
    p.add_argument("--intervals", type=comma_numbers, default=CleanFit.intervals, help="comma list of sensing intervals (steps)")
    p.add_argument("--sizes", type=comma_numbers, default=CleanFit.swarm_sizes, help="comma list of swarm sizes")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    if a.model not in predictors.LEARNED:
        raise ValueError(f"--model must be a learned predictor ({sorted(predictors.LEARNED)}), got {a.model!r}")
    model = predictors.get(a.model, **({"path": a.model_file} if a.model_file else {}))
    as_int = lambda xs, name: tuple(int(x) if float(x).is_integer() else check_integer(name, x) for x in xs)  # noqa: E731
    settings = CleanFit(intervals=as_int(a.intervals, "--intervals"), swarm_sizes=as_int(a.sizes, "--sizes"),
                        flights=a.flights, instants=a.instants, exact_weight=a.exact_weight)
    blend, report = fit(model, settings, [m.strip() for m in a.members.split(",") if m.strip()] or None)
    k = min(79, blend.ct_gain.shape[1] - 1)
    print(f"edges {np.round(blend.edges, 2).tolist()} m; at step {k + 1} a {np.round(blend.ct_gain[:, k], 2).tolist()} "
          f"b {np.round(blend.cv_gain[:, k], 2).tolist()}")
    save_fitted(model, "clean_blend", blend, report, a.out, a.report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
