"""How the benchmark's tasks were chosen: candidate scenarios, measured.

For each candidate task (:data:`CANDIDATES`: sparse sensing, lower and more UAVs, larger
networks, sensing noise with dropouts and delay, the radiometer warden, other swarm
motions), run the bound ``covert_first+oracle:nomargin``, the safe baseline
``covert_first+last_seen:speedmargin`` and two forecasters with their calibrated radii,
on the same seeds, and print the value-of-forecasting gap (bound minus baseline,
node-steps at C links) with its paired 95% interval, and whether the two rows' own
intervals overlap. A task enters the suite when the gap is at least 5 points with
intervals apart (docs/benchmark.md shows the output)::

    python benchmarks/suite_selection.py --episodes 8 --json docs/results/suite_selection.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from covert_uav import results as res
from covert_uav import stats, suite
from covert_uav.suite import BASELINE, BOUND, Task

ROWS = (BOUND, BASELINE, "covert_first+gkae+tracker:calibrated", "covert_first+constant_turn:calibrated")
#: the suite's tasks, the shipped preset they harden and the candidate left out (every
#: threshold-detector candidate with a gap entered the suite; the radiometer's rows detect
#: on about a fifth of the steps whatever the forecast, so it stays a variant of the paper presets)
CANDIDATES = (
    Task("hard_flocking", "as shipped", "-", "hard_flocking"),
    *suite.TASKS.values(),
    Task("radiometer_warden", "-", "-", "hard_flocking", {"num_uavs": 8, "uav_altitude_m": 120.0, "sensing_interval": 120,
                                                          "prediction_horizon": 120, "detector": "radiometer"}),
)


def measure(tasks, episodes: int, steps: int, workers: int | None, progress: bool) -> list[dict]:
    tasks = [t.replace(episodes=episodes, steps=steps, seed=500) for t in tasks]
    out = []
    for result in res.run_tasks(tasks, rows=list(ROWS), frontiers=(), workers=workers, progress=progress):
        bound = result.estimate(BOUND, "link_satisfaction")
        base = result.estimate(BASELINE, "link_satisfaction")
        gap = result.difference(BOUND, "link_satisfaction", BASELINE)
        row = {"task": result.task.name, "overrides": result.task.overrides, "episodes": episodes, "steps": steps,
               "bound": bound.as_dict(), "baseline": base.as_dict(), "gap": gap.as_dict(),
               "apart": not stats.tied(bound, base),
               "rows": {label: {"links": r.intervals["link_satisfaction"].as_dict(),
                                "detected": r.intervals["detection_rate"].as_dict(),
                                "pairs": r.intervals["connected_pairs"].as_dict()} for label, r in result.rows.items()}}
        out.append(row)
    return out


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--steps", type=int, default=450)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--tasks", default=None, help="comma list of candidate names (default all)")
    parser.add_argument("--json", default=None)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    chosen = [t for t in CANDIDATES if args.tasks is None or t.name in args.tasks.split(",")]
    start = time.perf_counter()
    rows = measure(chosen, args.episodes, args.steps, args.workers, not args.no_progress)
    pct = lambda e: f"{100 * e['value']:.1f} [{100 * e['low']:.1f}, {100 * e['high']:.1f}]"
    print(f"{'candidate':<20} {'bound links %':>20} {'baseline links %':>20} {'gap, pts':>20} apart")
    for r in rows:
        print(f"{r['task']:<20} {pct(r['bound']):>20} {pct(r['baseline']):>20} {pct(r['gap']):>20} {r['apart']}")
        for label, v in r["rows"].items():
            if label not in (BOUND, BASELINE):
                print(f"    {label:<40} links {pct(v['links'])}, detected {pct(v['detected'])}")
    print(f"{time.perf_counter() - start:.0f} s; suite tasks: {[t.name for t in suite.SUITES['default']]}")
    if args.json:
        Path(args.json).write_text(json.dumps({"command": "python benchmarks/suite_selection.py "
                                               + " ".join(argv or []), "rows": rows,
                                               "wall_s": time.perf_counter() - start}, indent=2) + "\n")
    return rows


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
