"""Replace one controller's rows of a ``covert-uav benchmark --json`` file by a later run's.

When one controller changes and the suite's other rows are too slow to rerun, rerun that
controller's rows (with the reference row, for the paired differences) on the same tasks and
seeds, then::

    python -m tools.replace_rows docs/results/connectivity.json NEW.json --controller covert_connected \\
        --csv docs/results/connectivity.csv

The rows of BASE named ``CONTROLLER+...`` are replaced by NEW's of the same task and name. Every
other row both runs hold must agree in every metric and interval that does not depend on the
machine (:data:`covert_uav.evaluation.TIMING_METRICS` aside), each task's episodes, steps and seed
must match, and no headline line of BASE may name the controller; else nothing is written. The
result keeps BASE's command and records NEW's under ``replaced``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    return a == b


def replace_rows(base: dict[str, Any], new: dict[str, Any], controller: str) -> tuple[dict[str, Any], list[str]]:
    """BASE with CONTROLLER's rows from NEW, and the names of the shared rows that were checked equal."""
    prefix = controller + "+"
    timing = set(base["intervals"].get("timing_metrics", ()))
    tasks = {t["task"]["name"]: t["task"] for t in base["tasks"]}
    for t in new["tasks"]:
        name, task = t["task"]["name"], t["task"]
        old = tasks.get(name)
        if old is None or any(old[k] != task[k] for k in ("preset", "overrides", "episodes", "steps", "seed")):
            raise ValueError(f"task {name!r} of the new run differs from the base's ({task} vs {old})")
    for name, lines in base.get("headline", {}).items():
        if any(prefix in line for line in lines):
            raise ValueError(f"the headline of task {name!r} names {controller}: rerun the whole suite")
    fresh = {(r["task"], r["controller"]): r for r in new["rows"]}
    checked = []
    for r in base["rows"]:
        other = fresh.get((r["task"], r["controller"]))
        if other is None or r["controller"].startswith(prefix):
            continue
        keep = {k: v for k, v in r.items() if k not in timing and k not in ("ci", "difference")}
        for part in ("ci", "difference"):
            keep[part] = {k: v for k, v in (r.get(part) or {}).items() if k not in timing}
        theirs = {k: v for k, v in other.items() if k not in timing and k not in ("ci", "difference")}
        for part in ("ci", "difference"):
            theirs[part] = {k: v for k, v in (other.get(part) or {}).items() if k not in timing}
        if not _same(keep, theirs):
            differ = sorted(k for k in keep if not _same(keep[k], theirs.get(k)))
            raise ValueError(f"row {r['controller']!r} of task {r['task']!r} differs between the runs in {differ}: "
                             f"the rows are not from the same code, tasks and seeds")
        checked.append(f"{r['task']}/{r['controller']}")
    rows, replaced = [], 0
    for r in base["rows"]:
        if r["controller"].startswith(prefix) and r["task"] in {t["task"]["name"] for t in new["tasks"]}:
            other = fresh.get((r["task"], r["controller"]))
            if other is None:
                raise ValueError(f"the new run has no row {r['controller']!r} on task {r['task']!r}")
            rows.append(other)
            replaced += 1
        else:
            rows.append(r)
    if not replaced:
        raise ValueError(f"no row of the base is named {prefix}...")
    out = dict(base, rows=rows)
    out["replaced"] = {"controller": controller, "rows": replaced, "checked_equal": checked,
                       "command": new.get("command"), "run": new.get("run")}
    return out, checked


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("base", type=Path, help="the benchmark JSON to update (rewritten in place)")
    parser.add_argument("new", type=Path, help="the later run's JSON")
    parser.add_argument("--controller", required=True, help="the controller whose rows to take from the new run")
    parser.add_argument("--csv", type=Path, default=None, help="also rewrite this CSV of the rows")
    args = parser.parse_args(argv)
    from covert_uav import results as res
    from covert_uav.outputs import write_csv

    out, checked = replace_rows(json.loads(args.base.read_text()), json.loads(args.new.read_text()), args.controller)
    tmp = args.base.with_suffix(".tmp")
    tmp.write_text(json.dumps(out, indent=2) + "\n")
    tmp.replace(args.base)
    if args.csv is not None:
        write_csv(res.csv_rows(out["rows"]), args.csv, res.csv_keys())
    print(f"{args.base}: {out['replaced']['rows']} rows of {args.controller} replaced; "
          f"{len(checked)} shared rows equal in both runs: {', '.join(checked)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
