"""What a better forecast buys in control: frontiers of covertness-first per forecaster on benchmark tasks.

For each task (a :mod:`covert_uav.suite` task, optionally with configuration fields
over it) and forecaster, :func:`covert_uav.frontier.run_frontier` sweeps
``covert_first`` over the margin scale of the forecaster's calibrated radius; this
script reports per forecaster the node-steps at C links reachable at a detection
rate of at most 1% (with its paired episode-bootstrap interval), its value of
prediction (the share of the last_seen-to-oracle gap it closes) and the share of
the **constant-turn-to-oracle** gap it closes, (x_F - x_CT) / (x_oracle - x_CT),
paired over the same resampled episodes::

    python benchmarks/forecast_control.py                              # the default tasks
    python benchmarks/forecast_control.py --task sparse_sensing --set sensing_noise_m=2 \\
        --forecasters constant_turn,gkae+tracker --episodes 16 --json docs/results/forecast_control.json
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import time
from dataclasses import dataclass

#: (task, configuration fields over it, forecasters) run by default: the suite's sparse-sensing task, clean
#: (where the clean-track GKAE runs) and with 2 m of sensing noise (where every learned name runs tracked)
DEFAULT_RUNS = (
    ("sparse_sensing", {}, ("constant_turn", "gkae", "gkae+tracker")),
    ("sparse_sensing", {"sensing_noise_m": 2.0}, ("constant_turn", "gkae+tracker")),
    ("noisy_tracks", {}, ("constant_turn", "gkae+tracker")),
)
#: margin scales of the sweep: up to 4x the calibrated radius, so that every forecaster's sweep
#: reaches a detection rate of 1% (one that does not is read against silence)
SCALES = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0)


@dataclass(frozen=True)
class Args:
    task: str = ""  # one task instead of the defaults
    set: tuple[str, ...] = ()  # FIELD=VALUE over the task's configuration
    forecasters: tuple[str, ...] = ("constant_turn", "gkae+tracker")
    episodes: int = 16
    steps: int = 0  # 0: the task's own
    json: str = ""
    workers: int = 1  # episode workers (the results do not depend on it)
    scales: tuple[float, ...] = SCALES  # margin scales of the sweep
    progress: bool = True  # a progress bar of the episodes' steps on stderr


def parse(argv: list[str] | None = None) -> Args:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="", help="a task of covert_uav.suite (default: the runs of DEFAULT_RUNS)")
    p.add_argument("--set", action="append", default=[], help="FIELD=VALUE over the task's configuration (repeatable)")
    p.add_argument("--forecasters", default="constant_turn,gkae+tracker", help="with --task: comma list (constant_turn first)")
    p.add_argument("--episodes", type=int, default=16)
    p.add_argument("--steps", type=int, default=0, help="steps per episode (0: the task's own)")
    p.add_argument("--json", default="", help="write the results to this JSON file")
    p.add_argument("--workers", type=int, default=1, help="episode workers (the results do not depend on it)")
    p.add_argument("--scales", default=",".join(f"{x:g}" for x in SCALES),
                   help="comma list of margin scales of the sweep; a sweep that never reaches 1%% detection is read against silence")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (it goes to stderr)")
    a = p.parse_args(argv)
    try:
        scales = tuple(float(x) for x in a.scales.split(",") if x.strip())
    except ValueError:
        p.error(f"--scales: expected comma-separated numbers, got {a.scales!r}")
    if any(x < 0 for x in scales):
        p.error(f"--scales: margin scales must be >= 0, got {a.scales!r}")
    return Args(a.task, tuple(a.set), tuple(f.strip() for f in a.forecasters.split(",") if f.strip()), a.episodes, a.steps, a.json,
                a.workers, scales, not a.no_progress)


def _value(text: str):
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def run(task_name: str, overrides: dict, forecasters, episodes: int, steps: int = 0, workers: int = 1,
        scales: tuple[float, ...] = SCALES, progress: bool = False) -> dict:
    """One task's frontiers and the comparisons of this script's docstring (JSON-ready)."""
    from covert_uav import frontier, suite

    if "constant_turn" not in forecasters:
        raise ValueError(f"forecasters must include 'constant_turn' (the reference of the gap), got {list(forecasters)}")
    task = suite.get_task(task_name)
    suffix = "".join(f"_{k}_{str(v).replace('.', 'p')}" for k, v in overrides.items())
    task = task.replace(name=task.name + suffix, overrides={**task.overrides, **overrides}, episodes=episodes,
                        **({"steps": steps} if steps else {}))
    t0 = time.perf_counter()
    result = frontier.run_frontier(task, list(forecasters), scales=scales, progress=progress, workers=workers)
    bound = result.estimate(suite.BOUND, "link_satisfaction")
    links = {f: result.value_at_detection(f) for f in forecasters}
    out = {"task": task.name, "base_task": task_name, "set": overrides, "episodes": episodes, "steps": task.steps,
           "bound": bound.as_dict(), "baseline": result.estimate(suite.BASELINE, "link_satisfaction").as_dict(),
           "links_at_1pct": {f: v.as_dict() for f, v in links.items()},
           "value_of_prediction": {f: _plain(result.value_of_prediction(f)) for f in forecasters},
           "share_of_ct_gap": {f: frontier.value_of_prediction(links[f], links["constant_turn"], bound).as_dict()
                               for f in forecasters if f != "constant_turn"},
           "difference_to_ct": {f: _difference(links[f], links["constant_turn"]) for f in forecasters if f != "constant_turn"},
           "frontiers": {f: result.curve(f).as_dict() for f in forecasters if result.curve(f) is not None},
           "seconds": round(time.perf_counter() - t0, 1)}
    return out


def _plain(estimate) -> dict | None:
    return None if estimate is None else estimate.as_dict()


def _difference(a, b) -> dict:
    from covert_uav.stats import difference

    return difference(a, b).as_dict()


def _fmt(e: dict | None, pct: bool = True) -> str:
    if e is None or e.get("value") is None:
        return "-"
    k = 100.0 if pct else 1.0
    lo, hi = e.get("low"), e.get("high")
    d = 1 if pct else 2
    return f"{k * e['value']:.{d}f} [{k * lo:.{d}f}, {k * hi:.{d}f}]" if lo is not None else f"{k * e['value']:.{d}f}"


def table(results: list[dict]) -> str:
    lines = ["| task | forecaster | links at <= 1% detection (%) | value of prediction | share of the CT-to-oracle gap | minus CT (points) |",
             "|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r['task']} | bound (oracle:nomargin) | {_fmt(r['bound'])} | | | |")
        for f, x in r["links_at_1pct"].items():
            share = r["share_of_ct_gap"].get(f)
            lines.append(f"| {r['task']} | {f} | {_fmt(x)} | {_fmt(r['value_of_prediction'][f], pct=False)} | "
                         f"{_fmt(share, pct=False) if share else '-'} | {_fmt(r['difference_to_ct'].get(f)) if f != 'constant_turn' else '-'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> list[dict]:
    import torch

    torch.set_num_threads(1)
    torch.manual_seed(0)
    args = parse(argv)
    if args.task:
        overrides = dict((k, _value(v)) for k, _, v in (s.partition("=") for s in args.set))
        runs = [(args.task, overrides, args.forecasters)]
    else:
        runs = list(DEFAULT_RUNS)
    results = []
    for name, overrides, forecasters in runs:
        results.append(run(name, overrides, forecasters, args.episodes, args.steps, args.workers, args.scales, args.progress))
        print(table(results[-1:]), flush=True)
    if args.json:
        from predictors.learned.fileio import atomic_write

        import sys

        payload = {"command": ["python", "benchmarks/forecast_control.py", *(sys.argv[1:] if argv is None else argv)], "load_average_1min": os.getloadavg()[0],
                   "detection_level": 0.01, "results": results}
        atomic_write(args.json, lambda fh: fh.write(json.dumps(payload, indent=1, default=str).encode()))
    return results


if __name__ == "__main__":
    main()
