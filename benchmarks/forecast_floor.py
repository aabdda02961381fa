"""The forecast floor per swarm behaviour: how much of the error at 80 steps no forecaster can remove.

For each behaviour (the family, or a behaviours file as ``covert-uav eval-family
--behaviours`` reads it) and swarm size, :func:`predictors.evaluation.forecast_floor.floor_rows`
flies the flights ``eval-family`` scores, branches each at every sensing instant into
fresh futures, and reports the floor's RMSE (what even a forecaster that knew each UAV's
exact state and the behaviour's hidden parameters would miss by, since the future draws
are not in the past), constant turn's RMSE through its tracker at each noise level, and
the floor's ratio to it: the smallest ratio to constant turn any forecaster could reach,
on average. ``--compare`` adds the ratios of an ``eval-family`` JSON of the same flights
(checked: its constant-turn errors must be these). With ``--json`` every member and size is
saved as it finishes (``.NAME.partial`` beside the file, rewritten atomically), so an interrupted
run given the same command resumes where it stopped. The floors depend on the flights only, so
after a forecaster changes, ``--refresh FLOOR.json --compare NEW.json ...`` puts the new ratios
beside a stored floor table without branching a flight again (the same checks, the file rewritten)::

    python benchmarks/forecast_floor.py --behaviours benchmarks/heldout_swarms_3.py \\
        --compare docs/results/heldout3_sensed.json --json /tmp/forecast_floor3.json
    python benchmarks/forecast_floor.py --members circles,flock --sizes 4 --flights 4   # a quick look
    python benchmarks/forecast_floor.py --refresh docs/results/forecast_floor_family.json \
        --compare docs/results/family_sensed.json
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

#: ratios of these predictors are taken from a --compare file, where it has them
COMPARED = ("gkae", "gkae+tracker")


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--behaviours", type=Path, action="append", default=None,
                   help="a behaviours file (MEMBERS and simulate_flight, as eval-family --behaviours), repeatable; "
                        "default: the family")
    p.add_argument("--members", default="", help="comma list of members (default: every one that can be branched)")
    p.add_argument("--sizes", default="4,8", help="swarm sizes, comma list")
    p.add_argument("--noise-levels", default="0,1,5", help="sensing noise (m) of constant turn's rows, comma list")
    p.add_argument("--flights", type=int, default=20, help="flights per member and size (eval-family's 20 by default)")
    p.add_argument("--branches", type=int, default=8, help="fresh futures per sensing instant")
    p.add_argument("--compare", type=Path, action="append", default=None,
                   help="an eval-family JSON of the same flights: its ratios beside the floor's (repeatable, any order)")
    p.add_argument("--refresh", type=Path, default=None,
                   help="a floor JSON this script wrote: replace its rows' compared ratios by those of --compare "
                        "and rewrite it (or write --json), branching nothing")
    p.add_argument("--workers", type=int, default=1, help="processes over members and sizes (the results do not depend on it)")
    p.add_argument("--json", type=Path, default=None, help="write the rows to this JSON file")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar (it goes to stderr)")
    args = p.parse_args(argv)
    for name in ("flights", "branches", "workers"):
        if getattr(args, name) < 1:
            p.error(f"--{name} must be at least 1, got {getattr(args, name)}")
    try:
        args.sizes = [int(x) for x in args.sizes.split(",") if x.strip()]
        args.noise_levels = [float(x) for x in args.noise_levels.split(",") if x.strip()]
    except ValueError as err:
        p.error(f"--sizes and --noise-levels must be comma lists of numbers ({err})")
    if not args.sizes or min(args.sizes) < 1 or not args.noise_levels or min(args.noise_levels) < 0:
        p.error(f"--sizes must be positive and --noise-levels non-negative, got {args.sizes} and {args.noise_levels}")
    if args.refresh is not None and not args.compare:
        p.error("--refresh needs at least one --compare file (the ratios to put beside the stored floors)")
    if args.refresh is not None and not args.refresh.is_file():
        p.error(f"--refresh: no such file {str(args.refresh)!r}")
    return args


def refresh(args: argparse.Namespace) -> int:
    """Replace the compared ratios of a stored floor JSON by those of the --compare files."""
    from covert_uav.outputs import write_json

    payload = json.loads(args.refresh.read_text())
    if not isinstance(payload, dict) or "rows" not in payload or "meta" not in payload:
        raise SystemExit(f"--refresh: {args.refresh} is not a floor table this script wrote (no meta and rows)")
    rows = payload["rows"]
    for row in rows:
        row.pop("compared", None)
    try:
        for path in args.compare:
            attach(rows, json.loads(path.read_text()))
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    payload["meta"]["compare"] = [str(c) for c in args.compare]
    print(table(rows))
    out = args.json or args.refresh
    write_json(payload, out)
    print(f"wrote {out}")
    return 0


def _one(behaviours: Path | None, member: str, L: int, args: argparse.Namespace) -> tuple[list[dict], str]:
    """The rows of one member and size, or none and why (a behaviour that cannot be branched)."""
    from predictors.evaluation.behaviours import load_behaviours as _behaviours
    from predictors.evaluation.forecast_floor import floor_rows

    members, fly = _behaviours(behaviours)
    info = dict(members[member])
    wmax = info.pop("max_turn_rate_radps")
    try:
        return floor_rows(fly, member, L, args.noise_levels, wmax, args.flights, branches=args.branches, info=info), ""
    except ValueError as err:
        if "cannot be branched" not in str(err):
            raise
        return [], str(err)


def attach(rows: list[dict], compare: dict[str, Any]) -> None:
    """Add to each row the 80-step ratios of :data:`COMPARED` from an eval-family JSON of the same flights."""
    theirs = compare.get("meta", {}).get("flights")
    if rows and theirs is not None and theirs != rows[0]["flights"]:
        raise ValueError(f"--compare: that file scored {theirs} flights per row, these rows {rows[0]['flights']}: "
                         f"give --flights {theirs}")
    by = {(r["member"], r["num_uavs"], r["noise_m"], r["predictor"]): r for r in compare["rows"]}
    for row in rows:
        key = (row["member"], row["num_uavs"], row["noise_m"])
        ref = by.get((*key, "constant_turn"))
        if ref is None:  # not a member of that file
            continue
        if abs(ref["rmse_m"]["80"] - row["reference_m"]["80"]) > 1e-6 * max(1.0, ref["rmse_m"]["80"]):
            raise ValueError(f"--compare: constant turn's RMSE for {key} is {ref['rmse_m']['80']:.6f} m there and "
                             f"{row['reference_m']['80']:.6f} m here: not the same flights")
        row.setdefault("compared", {}).update({name: {"ratio": by[(*key, name)]["ratio"]["80"], "ratio_ci95": by[(*key, name)]["ratio_ci95"]["80"]}
                                               for name in COMPARED if (*key, name) in by})


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    if args.refresh is not None:
        return refresh(args)
    from predictors.evaluation.behaviours import load_behaviours as _behaviours

    files = args.behaviours or [None]
    members = {m: file for file in files for m in _behaviours(file)[0]}  # member -> the file that flies it
    chosen = [m.strip() for m in args.members.split(",") if m.strip()] or list(members)
    unknown = [m for m in chosen if m not in members]
    if unknown:
        raise SystemExit(f"--members: unknown {unknown}; the behaviours are {sorted(members)}")
    jobs = [(members[m], m, L) for m in chosen for L in args.sizes]
    t0 = time.perf_counter()
    partial = Partial(args)
    todo = [job for job in jobs if partial.key(job) not in partial.done]
    if len(todo) < len(jobs):
        print(f"resuming {partial.path}: {len(jobs) - len(todo)} of {len(jobs)} members x sizes already done", file=sys.stderr)
    bar = None
    if args.progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), desc="members x sizes", file=sys.stderr)
    with ProcessPoolExecutor(args.workers) if args.workers > 1 else _Serial() as pool:
        for job, result in zip(todo, pool.map(_one, *zip(*[(f, m, L, args) for f, m, L in todo])) if todo else ()):
            partial.add(job, result)  # written at once: an interrupted run resumes from here
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    rows: list[dict] = []
    skipped: dict[str, str] = {}
    for job in jobs:
        got, why = partial.done[partial.key(job)]
        rows += got
        if why:
            skipped[job[1]] = why
    failed = ""
    if args.compare is not None:
        try:
            for path in args.compare:
                attach(rows, json.loads(path.read_text()))
        except ValueError as err:  # the floors are still written: they took long to compute
            failed = str(err)
    print(table(rows))
    for member, why in skipped.items():
        print(f"skipped {member}: {why}")
    if args.json is not None:
        from covert_uav.outputs import write_json

        payload = {"meta": {"behaviours": [str(f or "predictors.training.families") for f in files], "flights": args.flights,
                            "branches": args.branches, "steps": 800, "sensing_interval": 80, "noise_levels_m": args.noise_levels,
                            "swarm_sizes": args.sizes, "compare": [str(c) for c in args.compare or []],
                            "seconds": round(time.perf_counter() - t0, 1),
                            "floor": "3-D RMSE (m) of the mean over the futures branched at each sensing instant",
                            "interval": "95% bootstrap over flights (1000 resamples); ratios: paired resampling"},
                   "rows": rows, "skipped": skipped}
        write_json(payload, args.json)
        partial.remove()
        print(f"wrote {args.json}")
    if failed:
        print(f"error: {failed}", file=sys.stderr)
        return 1
    return 0


class Partial:
    """The members x sizes done so far, beside ``--json`` (``.NAME.partial``), rewritten atomically
    after each: a rerun with the same settings skips them; other settings start afresh."""

    def __init__(self, args: argparse.Namespace):
        self.path = None if args.json is None else args.json.with_name(f".{args.json.name}.partial")
        self.settings = {"flights": args.flights, "branches": args.branches, "noise_levels_m": args.noise_levels}
        self.done: dict[str, tuple[list[dict], str]] = {}
        if self.path is not None and self.path.is_file():
            saved = json.loads(self.path.read_text())
            if saved.get("settings") == self.settings:
                self.done = {k: (v["rows"], v["why"]) for k, v in saved["done"].items()}
            else:
                print(f"note: {self.path} holds other settings ({saved.get('settings')}): starting afresh", file=sys.stderr)

    @staticmethod
    def key(job: tuple) -> str:
        file, member, L = job
        return f"{file or 'family'}|{member}|{L}"

    def add(self, job: tuple, result: tuple[list[dict], str]) -> None:
        self.done[self.key(job)] = result
        if self.path is not None:
            from covert_uav.outputs import write_json

            write_json({"settings": self.settings,
                        "done": {k: {"rows": rows, "why": why} for k, (rows, why) in self.done.items()}}, self.path)

    def remove(self) -> None:
        if self.path is not None and self.path.is_file():
            self.path.unlink()


class _Serial:
    """The pool's map in this process."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    @staticmethod
    def map(fn, *iterables):
        return map(fn, *iterables)


def table(rows: list[dict]) -> str:
    from tools.forecast_tables import forecast_floor_table

    return forecast_floor_table({"rows": rows})


if __name__ == "__main__":
    raise SystemExit(main())
