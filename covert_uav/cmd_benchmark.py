"""``covert-uav benchmark``: the task suite, every row on the same seeds, with intervals.

The tasks are :mod:`covert_uav.suite`'s, the rows :mod:`covert_uav.benchmark`'s, the
runs :mod:`covert_uav.results`' and the tables :mod:`covert_uav.tables`'. This module
parses, prints and writes.
"""

from __future__ import annotations

import argparse
import sys
import time

from .settings import add_set_argument

DETECTORS = ("aggregate", "per_node", "radiometer")


def register(subparsers: argparse._SubParsersAction) -> None:
    bench = subparsers.add_parser(
        "benchmark",
        help="the task suite: every row on the same seeds, headline, intervals, frontiers; tables, JSON, CSV, plots",
        description=(
            "Run the rows of each task of a suite (row names 'controller+predictor[:variant]'; 'oracle' is the "
            "true future; covert_first+oracle:nomargin is the bound) on the task's seed block, every row on the "
            "same seeds, and each forecaster's margin frontier. Per task: a three-line headline (best covert "
            "row and its ties, each forecaster's value of prediction, GKAE-driven control against constant turn, the RL rows "
            "and the bound), then a table of value [95% interval] cells (episode bootstrap; paired differences "
            "against the bound). Writes results.json, results.csv and plots to a new folder "
            "outputs/benchmark/<UTC time> (or --out). Tasks and their measurements: docs/benchmark.md."
        ),
    )
    bench.add_argument("--suite", default="default",
                       help="task suite: default (the main job: three tasks, 16 episodes x 300 steps, no margin "
                            "sweeps), paper (the presets), connectivity or full")
    bench.add_argument("--full", action="store_true",
                       help="the full suite (the same as --suite full): every task at its own length with its "
                            "margin frontiers, the presets with their RL rows, covert connectivity")
    bench.add_argument("--task", action="append", default=None,
                       help="run only these tasks (repeatable or a comma list; any suite's task, or preset_<preset>)")
    bench.add_argument("--preset", action="append", default=None,
                       help="run presets as tasks with the preset rows instead of a suite (repeatable or a comma list)")
    bench.add_argument("--controllers", default=None,
                       help="rows for every task instead of each task's own: a comma list of controller names "
                            "(with --preset: all their preset rows) or controller+predictor[:variant][*scale] "
                            "tokens, e.g. 'per_node+oracle,covert_first+constant_turn:calibrated'; covert_first "
                            "takes ':nomargin' (trust the forecast), ':speedmargin' ((v + v_wind) * time since "
                            "sensing, a guaranteed bound for last_seen), ':calibrated' (the predictor's 95%% error "
                            "radius, calibrated on demand where no shipped table covers the task), ':network' "
                            "(radiometer: hold the network at epsilon) and '*S' (margin times S)")
    bench.add_argument("--frontiers", default=None,
                       help="comma list of forecasters whose covert_first margin to sweep, or 'none'; "
                            "None: each task's own")
    bench.add_argument("--scales", default=None, help="margin scales of the sweep, comma list; None: 0,0.25,0.5,1,1.5,2")
    bench.add_argument("--episodes", type=int, default=None, help="episodes per row; None: each task's own (16)")
    bench.add_argument("--steps", type=int, default=None, help="steps per episode, 0.1 s each; None: each task's own")
    bench.add_argument("--seed", type=int, default=None, help="env seed of episode 0 (episode e: seed + e); None: the task's")
    add_set_argument(bench)
    bench.add_argument("--detector", choices=DETECTORS, default=None,
                       help="the wardens' detector (the same as --set detector=...); None: each task's own")
    bench.add_argument("--reference", default=None,
                       help="the row paired differences are against; None: the bound covert_first+oracle:nomargin")
    bench.add_argument("--workers", type=int, default=None, help="worker processes; None: all cores")
    bench.add_argument("--address", default=None,
                       help="run the episodes on the Ray cluster at HOST:PORT ('local': a local Ray); needs ray")
    bench.add_argument("--wide", action="store_true", help="print every metric (one table per metric group)")
    bench.add_argument("--model", action="append", default=[], metavar="NAME=PATH",
                       help="load predictor NAME from the model file PATH (e.g. gkae=my_gkae.pt), repeatable")
    bench.add_argument("--out", default=None,
                       help="folder for every file of the run; None: a new outputs/benchmark/<UTC time>")
    bench.add_argument("--json", default=None,
                       help="write the results as JSON to this path; without --out, nothing else is written")
    bench.add_argument("--csv", default=None,
                       help="write the rows as CSV to this path; without --out, nothing else is written")
    bench.add_argument("--no-plots", action="store_true", help="skip the plots")
    bench.add_argument("--no-progress", action="store_true", help="no progress bars")
    bench.add_argument("--quick", action="store_true",
                       help="a tiny run: 1 episode of 40 steps, no frontiers (overrides --episodes and --steps)")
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


def parse_scales(text: str) -> tuple[float, ...]:
    """``--scales 0,0.5,1`` -> margin scales, each a number in [0, 1000]."""
    out = []
    for word in _names([text]):
        try:
            value = float(word)
        except ValueError:
            value = -1.0
        if not 0.0 <= value <= 1e3:
            raise ValueError(f"--scales takes a comma list of numbers in [0, 1000], got {word!r} in {text!r}")
        out.append(value)
    if not out:
        raise ValueError(f"--scales selected no scale from {text!r}")
    return tuple(out)


def _names(values: list[str] | None) -> list[str]:
    return [n.strip() for v in values or () for n in v.split(",") if n.strip()]


def select_tasks(args: argparse.Namespace) -> tuple[list, dict | list | None]:
    """The tasks to run (with --episodes/--steps/--seed applied) and their rows (None: each task's own)."""
    from . import benchmark as bm
    from . import suite

    if args.preset:
        presets = bm.parse_presets(args.preset)
        tasks = [suite.get_task(f"preset_{p}") for p in presets]
        pairings = bm.parse_pairings(args.controllers)
        rows = {t.name: [p for p in pairings if p.runs_on(t.preset)] for t in tasks}
    else:
        name = "full" if args.full else args.suite
        tasks = [suite.get_task(n) for n in _names(args.task)] if args.task else list(suite.get_suite(name))
        rows = bm.parse_pairings(args.controllers) if args.controllers else None
    episodes, steps = (1, 40) if args.quick else (args.episodes, args.steps)
    changes = {k: v for k, v in (("episodes", episodes), ("steps", steps), ("seed", args.seed)) if v is not None}
    return [t.replace(**changes) if changes else t for t in tasks], rows


def _cpu_s() -> float:
    """CPU seconds of this process and of its finished worker processes (user + system)."""
    try:
        import resource
    except ImportError:  # pragma: no cover - not on POSIX: this process only
        return time.process_time()
    own, workers = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + workers.ru_utime + workers.ru_stime


def run(args: argparse.Namespace) -> int:
    from . import results as res
    from . import tables
    from .frontier import SCALES
    from .outputs import console, run_folder, write_csv, write_json
    from .plots import benchmark_plots
    from .runner import check_workers
    from .settings import parse_sets

    start = time.perf_counter()
    overrides = parse_sets(args.set)
    if args.detector is not None:
        overrides["detector"] = args.detector
    tasks, rows = select_tasks(args)
    for task in tasks:  # every task's config with the settings, before anything runs
        try:
            task.config(**overrides)
        except ValueError as err:
            raise ValueError(f"--set on task {task.name!r}: {err}") from None
    frontiers = None if args.frontiers is None else [f for f in _names([args.frontiers]) if f != "none"]
    if args.quick or args.preset:
        frontiers = [] if frontiers is None else frontiers
    scales = SCALES if args.scales is None else parse_scales(args.scales)
    if args.reference is not None:
        from .benchmark import parse_token

        parse_token(args.reference)  # a typo is an error naming the token
    workers = check_workers(args.workers)
    results = res.run_tasks(tasks, rows=rows, frontiers=frontiers, scales=scales, overrides=overrides,
                            workers=workers, address=args.address, progress=not args.no_progress,
                            model_paths=parse_models(args.model), reference=args.reference or res.BOUND)
    if not any(r.rows for r in results):
        print("covert-uav benchmark: no row could run (see the notes above)", file=sys.stderr)
        return 1
    screen = console()
    for item in tables.render(results, wide=args.wide):
        screen.print(item)
        screen.print()
    payload = res.payload(results, command=["covert-uav", *getattr(args, "argv", ["benchmark", *sys.argv[2:]])],
                          suite="full" if args.full else args.suite,
                          overrides=overrides, run={"workers": workers, "address": args.address,
                                                    "wall_s": time.perf_counter() - start, "cpu_s": _cpu_s()})
    written = []
    if args.json:
        written.append(write_json(payload, args.json))
    if args.csv:
        written.append(write_csv(res.csv_rows(payload["rows"]), args.csv, res.csv_keys()))
    if args.out is not None or not (args.json or args.csv):
        out = run_folder("benchmark", args.out, tag="quick" if args.quick else "")
        if not args.json:
            written.append(write_json(payload, out / "results.json"))
        if not args.csv:
            written.append(write_csv(res.csv_rows(payload["rows"]), out / "results.csv", res.csv_keys()))
        if not args.no_plots:
            written += benchmark_plots(results, str(out))
    print(f"{time.perf_counter() - start:.0f} s ({_cpu_s():.0f} s CPU) with {workers} worker(s); wrote "
          + ", ".join(str(p) for p in written))
    return 0
