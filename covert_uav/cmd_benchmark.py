"""``covert-uav benchmark``: every controller/predictor pairing on the same seeds.

The rows, the runs and the table are :mod:`covert_uav.benchmark`; the metrics
are :mod:`covert_uav.evaluation`'s. This module parses, prints and writes.
"""

from __future__ import annotations

import argparse
import sys

DETECTORS = ("aggregate", "per_node", "radiometer")


def register(subparsers: argparse._SubParsersAction) -> None:
    bench = subparsers.add_parser(
        "benchmark",
        help="every controller x predictor pairing on the same seeds; tables, JSON, CSV, plots",
        description=(
            "Run each controller/predictor pairing (row names 'controller+predictor'; 'oracle' is the true "
            "future) for --episodes episodes of --steps steps on each preset, episode e with env seed "
            "--seed + e for every row, and print one table per preset: detection rate, detection rate on the "
            "steps the controller planned as feasible, mean detection probability and the covertness metrics, "
            "max and 95th percentile of max_l R_l / P_det, link satisfaction, connectivity, mean power and "
            "median decision time (definitions: covert_uav.evaluation). Writes results.json, results.csv and "
            "plots to a new folder outputs/benchmark/<UTC time> (or --out). Rows whose model cannot be loaded "
            "(a missing optional dependency) are skipped with a note; an unknown name is an error."
        ),
    )
    bench.add_argument("--episodes", type=int, default=3, help="episodes per row and preset")
    bench.add_argument("--steps", type=int, default=400, help="steps per episode, 0.1 s each")
    bench.add_argument("--seed", type=int, default=0, help="env seed of episode 0; episode e uses seed + e")
    bench.add_argument("--preset", action="append", default=None,
                       help="preset name, repeatable or a comma list; None: paper, hard, hard_flocking, hard_flocking_noisy")
    bench.add_argument("--controllers", default=None,
                       help="comma list of controller names (all their default pairings) or "
                            "controller+predictor[:variant] tokens, e.g. 'per_node,covert_first+constant_turn'; "
                            "covert_first takes a variant ':nomargin' (trust the forecast), ':speedmargin' "
                            "(radius (v + v_wind) * time since sensing, a guaranteed bound for last_seen), "
                            "':calibrated' (the predictor's calibrated error radius) or "
                            "':network' (hold the network's detection probability at epsilon, radiometer); "
                            "None: every default pairing")
    bench.add_argument("--detector", choices=DETECTORS, default=None,
                       help="the wardens' detector (config field detector=); None: each preset's own")
    bench.add_argument("--model", action="append", default=[], metavar="NAME=PATH",
                       help="load predictor NAME from the model file PATH (e.g. gkae=my_gkae.pt), repeatable")
    bench.add_argument("--out", default=None,
                       help="folder for every file of the run; None: a new outputs/benchmark/<UTC time>")
    bench.add_argument("--json", default=None,
                       help="write the rows as JSON to this path; without --out, nothing else is written")
    bench.add_argument("--csv", default=None,
                       help="write the rows as CSV to this path; without --out, nothing else is written")
    bench.add_argument("--no-plots", action="store_true", help="skip the plots")
    bench.add_argument("--no-progress", action="store_true", help="no progress bars")
    bench.add_argument("--quick", action="store_true",
                       help="a tiny run: 1 episode of 40 steps (overrides --episodes and --steps)")
    bench.set_defaults(func=run)


def parse_models(values: list[str]) -> dict[str, str]:
    """``--model NAME=PATH`` options -> {name: path}."""
    import predictors
    from covert_env.validation import unknown_name

    out = {}
    for value in values:
        name, sep, path = value.partition("=")
        if not sep or not path:
            raise ValueError(f"--model must be NAME=PATH, got {value!r}")
        if name not in predictors.available():
            raise unknown_name("predictor", name, predictors.available(), prefix="--model: ")
        out[name] = path
    return out


def run(args: argparse.Namespace) -> int:
    from . import benchmark as bm
    from .outputs import console, run_folder, write_csv, write_json
    from .plots import benchmark_plots

    episodes, steps = (1, 40) if args.quick else (args.episodes, args.steps)
    pairings = bm.parse_pairings(args.controllers)
    presets = bm.parse_presets(args.preset)
    models = parse_models(args.model)
    overrides = {} if args.detector is None else {"detector": args.detector}
    rows, ratios = bm.run_benchmark(pairings, presets, episodes, steps, args.seed, progress=not args.no_progress,
                                    overrides=overrides, model_paths=models)
    if not rows:
        print("covert-uav benchmark: no row could run (see the notes above)", file=sys.stderr)
        return 1
    screen = console()
    for item in bm.tables(rows):
        screen.print(item)
    written = []
    if args.json:
        written.append(write_json(rows, args.json))
    if args.csv:
        written.append(write_csv(rows, args.csv, bm.RESULT_KEYS))
    if args.out is not None or not (args.json or args.csv):
        out = run_folder("benchmark", args.out, tag="quick" if args.quick else "")
        if not args.json:
            written.append(write_json(rows, out / "results.json"))
        if not args.csv:
            written.append(write_csv(rows, out / "results.csv", bm.RESULT_KEYS))
        if not args.no_plots:
            written += benchmark_plots(rows, ratios, str(out))
    print("wrote " + ", ".join(str(p) for p in written))
    return 0
