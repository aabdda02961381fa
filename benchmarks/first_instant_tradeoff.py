"""The trade at a swarm's first noisy fix: what weight on the tracker's straight-line forecast the
training family asks for there, and what it costs where constant turn is exact.

    python benchmarks/first_instant_tradeoff.py
    python benchmarks/first_instant_tradeoff.py --uavs 4 --weights 0,0.05,0.1 --members scatter,tight_orbits
    python benchmarks/first_instant_tradeoff.py --near 150   # move only UAVs within 150 m of another

At a UAV's first fix under noise its turn weights are broad, and the shipped ``gkae+tracker``
forecasts the tracker's mixture there (the mean over a uniform prior on turn rates), unless the
UAV flies aligned with its swarm (then its aligned gains; docs/predictors.md, "The first noisy
instant of a swarm flying together"). This script replaces those mixture forecasts, the UAVs
whose first forecast is constant turn's bit for bit, by ``(1 - w) mixture + w straight line``
(``constant_velocity+tracker``'s forecast), and reports every member's RMSE at ``--horizon`` over
all sensing instants, over constant turn's (below 1 is better), for each w: the ``--weights``
given and ``fitted``, the least-squares weight on the training family's first-fix forecasts (every
family member and size given). Nothing else changes: later instants are the shipped forecasts.
``--near M`` moves (and fits on) only the mixture UAVs whose nearest neighbour, by the newest
positions of the first sensed tracks, is within M metres horizontally: whether UAVs close together
but not aligned, about to steer each other, ask for more of the straight line than the rest.

Flights, sensing and binding as in :mod:`predictors.evaluation.family_sensed` (the same flights as
``covert-uav eval-family``'s rows). ``--behaviours``: the held-out files reported beside the
family (default: the three in benchmarks/).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HELDOUT = ("benchmarks/heldout_swarms.py", "benchmarks/heldout_swarms_2.py", "benchmarks/heldout_swarms_3.py")
FORECASTERS = ("constant_turn", "constant_velocity+tracker", "gkae+tracker")


def first_fix_runs(fly, member: str, info: dict, num_uavs: int, noise_m: float, flights: int = 20,
                   steps: int = 800, horizon: int = 80) -> dict[str, np.ndarray]:
    """Forecasts at ``horizon`` of each of :data:`FORECASTERS` at every instant, (F, I, L, 3) m, and
    the true positions they forecast (``"future"``), for one member and swarm size."""
    import predictors
    from covert_env.config import make_config
    from predictors.evaluation.family_sensed import sensed_runs

    cfg = make_config(make_config("paper"), num_uavs=num_uavs)
    if not 1 <= horizon <= cfg.sensing.prediction_horizon:
        raise ValueError(f"horizon must be in 1..{cfg.sensing.prediction_horizon}, got {horizon}")
    runs = sensed_runs({name: predictors.get(name) for name in FORECASTERS}, fly, member, num_uavs, noise_m,
                       info["max_turn_rate_radps"], flights, steps, config=cfg, scenario=info.get("scenario"))
    out = {name: run.forecasts[:, :, horizon - 1] for name, run in runs.items()}
    out["future"] = runs["constant_turn"].futures[:, :, horizon - 1]
    out["nearest"] = nearest_neighbour(runs["constant_turn"].tracks[:, 0, -1])
    return out


def nearest_neighbour(positions: np.ndarray) -> np.ndarray:
    """(F, L) m: each UAV's horizontal distance to its nearest other UAV, from positions (F, L, 3)
    (inf for a swarm of one)."""
    xy = positions[..., :2]
    d = np.sqrt(((xy[:, :, None] - xy[:, None]) ** 2).sum(-1))
    d[:, np.arange(d.shape[1]), np.arange(d.shape[1])] = np.inf
    return d.min(-1)


def mixture_mask(run: dict[str, np.ndarray], near: float = np.inf) -> np.ndarray:
    """(F, L): the UAVs whose first forecast is constant turn's mixture bit for bit (not aligned),
    and, for a finite ``near``, whose nearest neighbour at the first fix is within ``near`` m."""
    mixture = np.all(run["gkae+tracker"][:, 0] == run["constant_turn"][:, 0], axis=-1)
    return mixture if np.isinf(near) else mixture & (run["nearest"] < near)


def fit_weight(runs: list[dict[str, np.ndarray]], near: float = np.inf) -> float:
    """The least-squares w of ``(1 - w) mixture + w straight line`` over the first-fix forecasts of
    the mixture UAVs of ``runs`` (those within ``near`` m of another)."""
    num = den = 0.0
    for run in runs:
        m = mixture_mask(run, near)
        toward = (run["constant_velocity+tracker"][:, 0] - run["constant_turn"][:, 0])[m]
        miss = (run["future"][:, 0] - run["constant_turn"][:, 0])[m]
        num += float((toward * miss).sum())
        den += float((toward * toward).sum())
    if den == 0.0:
        within = "" if np.isinf(near) else f" within {near:g} m of another UAV"
        raise ValueError(f"fit_weight: no first fix forecast by the mixture{within} in these runs")
    return num / den


def ratio(run: dict[str, np.ndarray], weight: float, near: float = np.inf) -> float:
    """RMSE over every instant of the shipped forecasts with the mixture UAVs' first forecasts
    (those within ``near`` m of another) moved ``weight`` of the way to the straight line, over
    constant turn's RMSE."""
    f = run["gkae+tracker"].copy()
    m = mixture_mask(run, near)
    f[:, 0][m] = ((1 - weight) * run["constant_turn"][:, 0] + weight * run["constant_velocity+tracker"][:, 0])[m]

    def rmse(x):
        return float(np.sqrt(((x - run["future"]) ** 2).sum(-1).mean()))

    return rmse(f) / rmse(run["constant_turn"])


def _kind(info: dict) -> str:
    if info.get("constant_turn_exact"):
        return "exact"
    return "coupled" if info.get("coupled") else ("drift" if info.get("drift") else "uncoupled")


def _floats(text: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",") if x]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--weights must be a comma list of numbers, got {text!r}") from None
    if not values or any(not 0.0 <= v <= 1.0 for v in values):
        raise argparse.ArgumentTypeError(f"--weights must be numbers in [0, 1], got {text!r}")
    return values


def main(argv: list[str] | None = None) -> int:
    from predictors.evaluation.behaviours import load_behaviours as _behaviours

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--behaviours", default=",".join(HELDOUT), help="comma list of held-out behaviours files")
    p.add_argument("--members", default="", help="comma list: report only these (the fit uses every family member)")
    p.add_argument("--uavs", default="4,8")
    p.add_argument("--noise", type=float, default=1.0, help="sensing noise std per coordinate, m")
    p.add_argument("--flights", type=int, default=20)
    p.add_argument("--steps", type=int, default=800, help="steps per flight")
    p.add_argument("--horizon", type=int, default=80)
    p.add_argument("--weights", type=_floats, default=[0.0, 0.05, 0.1, 0.2])
    p.add_argument("--near", type=float, default=np.inf,
                   help="move only the mixture UAVs within this many m of another at the first fix (default: all)")
    a = p.parse_args(argv)
    sizes = [int(x) for x in a.uavs.split(",") if x]
    if not sizes or min(sizes) < 1 or a.flights < 1 or a.steps < 1 or a.noise <= 0:
        p.error(f"--uavs, --flights, --steps must be positive and --noise > 0, got {a.uavs!r}, {a.flights}, "
                f"{a.steps}, {a.noise}")
    if not a.near > 0:
        p.error(f"--near must be a positive distance in m, got {a.near}")
    sources = [("family", *_behaviours(None))]
    for text in (x for x in a.behaviours.split(",") if x):
        path = Path(text) if Path(text).is_file() else ROOT / text
        sources.append((path.stem, *_behaviours(path)))
    wanted = set(x for x in a.members.split(",") if x)
    known = {m for _, members, _ in sources for m in members}
    if wanted - known:
        p.error(f"--members: unknown {sorted(wanted - known)}; known: {sorted(known)}")
    from tqdm import tqdm

    jobs = [(source, fly, member, info, L) for source, members, fly in sources for member, info in members.items()
            if source == "family" or not wanted or member in wanted for L in sizes]
    rows, family_runs = [], []
    for source, fly, member, info, L in tqdm(jobs, desc="member x size", unit="run", leave=False):
        run = first_fix_runs(fly, member, info, L, a.noise, a.flights, a.steps, a.horizon)
        if source == "family":
            family_runs.append(run)
        if not wanted or member in wanted:
            rows.append((source, member, _kind(info), L, run))
    try:
        fitted = fit_weight(family_runs, a.near)
        fit_note = f"fitted on the family: w = {fitted:.3f}"
    except ValueError as err:  # a tiny budget or a small --near: no family UAV to fit on
        fitted, fit_note = None, f"nothing to fit ({err})"
    which = "the mixture UAVs'" if np.isinf(a.near) else f"the mixture UAVs within {a.near:g} m of another:"
    print(f"{a.noise:g} m, RMSE at {a.horizon} steps over constant turn's, {which} first forecasts moved "
          f"w of the way to the straight line; {fit_note}")
    print("| set | member | kind | L | moved UAVs | " + " | ".join(f"w = {w:g}" for w in a.weights) + " | fitted |")
    print("|---|---|---|---|---|" + "---|" * (len(a.weights) + 1))
    for source, member, kind, L, run in rows:
        share = float(mixture_mask(run, a.near).mean())
        cells = [f"{ratio(run, w, a.near):.3f}" for w in a.weights] + ["-" if fitted is None else f"{ratio(run, fitted, a.near):.3f}"]
        print(f"| {source} | {member} | {kind} | {L} | {share:.2f} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
