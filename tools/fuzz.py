"""Fuzz the package's inputs and print a table of outcomes per kind of input.

Random configurations (and every real field at an end of its range),
malformed actions for the single and the vector env, controller options and
observations, and predictor tracks and horizons. Each case is judged by
:func:`tools.fuzzing.judge`: a valid input must be accepted with finite
outputs, an invalid one refused with a ValueError/TypeError naming the
parameter. Failures are ``silent``, ``unclear``, ``nonfinite`` and ``rejected``::

    python -m tools.fuzz                       # >= 1,000 configurations and 1,000 actions
    python -m tools.fuzz --seed 1 --learned    # also the GKAE and KAE predictors
    python -m tools.fuzz --json fuzz.json      # the table and every failure as JSON

The process caps its own address space (``--memory-gib``) so that a case that
allocates without bound fails with a MemoryError instead of exhausting the machine.
Exit status 1 when any case fails.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import resource
import time
from dataclasses import asdict, dataclass

import numpy as np

from tools import fuzzing, fuzzing_arrays

CLASSICAL = ("constant_velocity", "constant_turn", "last_seen", "dmd")


@dataclass(frozen=True)
class Args:
    seed: int = 0
    configs: int = 1200  # random configurations (1-3 fields overridden on a preset)
    corners: int = 300  # every real field at an end of its range
    actions: int = 1000  # malformed actions, single env
    vector_actions: int = 300  # malformed actions, vector env of 2
    controllers: int = 400  # controller options and observations
    predictors: int = 600  # tracks and horizons for the classical predictors
    learned: bool = False  # also GKAE and KAE (loads torch)
    memory_gib: float = 6.0  # address-space cap of this process
    json: str = ""  # write the table and the failures here
    examples: int = 3  # failures printed per kind and outcome


def parse() -> Args:
    d = Args()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for name, value in asdict(d).items():
        flag = "--" + name.replace("_", "-")
        if isinstance(value, bool):
            p.add_argument(flag, action="store_true")
        else:
            p.add_argument(flag, type=type(value), default=value)
    return Args(**vars(p.parse_args()))


def cases(args: Args):
    """Every kind of case, each from its own generator seeded from ``args.seed``."""
    seeds = np.random.SeedSequence(args.seed).spawn(7)
    rng = [np.random.default_rng(s) for s in seeds]
    yield "config", lambda: fuzzing.config_cases(rng[0], args.configs)
    yield "corner", lambda: fuzzing.corner_cases(rng[1], args.corners)
    yield "action", lambda: fuzzing_arrays.action_cases(rng[2], args.actions)
    yield "vector action", lambda: fuzzing_arrays.action_cases(rng[3], args.vector_actions, vector=True)
    yield "controller", lambda: fuzzing_arrays.controller_cases(rng[4], args.controllers)
    yield "predictor", lambda: fuzzing_arrays.predictor_cases(rng[5], args.predictors, CLASSICAL)
    if args.learned:
        yield "learned predictor", lambda: fuzzing_arrays.predictor_cases(rng[6], args.predictors // 2, ("gkae", "kae"), kind="learned predictor")


def main(args: Args) -> dict:
    if args.memory_gib > 0:
        cap = int(args.memory_gib * 2**30)
        resource.setrlimit(resource.RLIMIT_AS, (cap, resource.getrlimit(resource.RLIMIT_AS)[1]))
    rows, failed = [], []
    for group, make in cases(args):
        start = time.perf_counter()
        try:
            results = fuzzing.run_cases(make())
        except Exception as err:  # noqa: BLE001 - a generator that cannot even start is reported, not hidden
            rows.append({"kind": group, "cases": 0, "error": f"{type(err).__name__}: {err}"})
            continue
        seconds = time.perf_counter() - start
        for row in fuzzing.table(results):
            rows.append({**row, "seconds": round(seconds, 2)})
        for case, outcome, detail in results:
            if outcome in fuzzing.FAILURES:
                failed.append({"kind": case.kind, "outcome": outcome, "case": case.label[:300], "detail": detail})
    print_table(rows)
    shown: dict[tuple[str, str], int] = {}
    for f in failed:
        key = (f["kind"], f["outcome"])
        shown[key] = shown.get(key, 0) + 1
        if shown[key] <= args.examples:
            print(f"{f['kind']:24s} {f['outcome']:9s} {f['case'][:90]}\n{'':34s} {f['detail'][:120]}")
    summary = {"args": asdict(args), "rows": rows, "failures": failed}
    if args.json:
        with open(args.json + ".tmp", "w") as fh:
            json.dump(summary, fh, indent=1, default=str)
        os.replace(args.json + ".tmp", args.json)
    return summary


def print_table(rows: list[dict]) -> None:
    columns = ["kind", "cases", *fuzzing.OUTCOMES, "seconds"]
    print("| " + " | ".join(columns) + " |")
    print("|" + "|".join("---" for _ in columns) + "|")
    for row in rows:
        if "error" in row:
            print(f"| {row['kind']} | generator failed: {row['error'][:100]} |")
            continue
        print("| " + " | ".join(str(row.get(c, "")) for c in columns) + " |")
    total = {c: sum(r.get(c, 0) for r in rows if "error" not in r) for c in ["cases", *fuzzing.OUTCOMES]}
    print("| **total** | " + " | ".join(str(total[c]) for c in ["cases", *fuzzing.OUTCOMES]) + " | |")


if __name__ == "__main__":
    summary = main(parse())
    raise SystemExit(1 if summary["failures"] or any("error" in r for r in summary["rows"]) else 0)
