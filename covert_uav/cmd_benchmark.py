"""``covert-uav benchmark`` and ``covert-uav reproduce``.

``benchmark`` runs every controller/predictor pairing of
:data:`covert_uav.benchmark.DEFAULT_PAIRINGS` on the same seeds for the
``paper``, ``hard`` and ``hard_flocking`` presets, prints one table, and writes JSON, CSV and
plots (see :mod:`covert_uav.benchmark` for the metrics).

``reproduce`` draws the paper's Figs. 5a, 5b, 5c and 6 and prints, per
figure, how the measurement compares with the paper's claim (see
:mod:`covert_uav.reproduce`).
"""

from __future__ import annotations

import argparse
import sys


def register(subparsers: argparse._SubParsersAction) -> None:
    bench = subparsers.add_parser(
        "benchmark",
        help="every controller x predictor pairing on the same seeds; table, JSON, CSV, plots",
        description=(
            "Run each controller/predictor pairing (row names 'controller+predictor'; 'oracle' is the true "
            "future) for --episodes episodes of --steps steps on each preset, episode e with env seed "
            "--seed + e for every row. Report detection rate, detection rate on the steps the controller "
            "planned as feasible ('det | ok'), the fraction of such steps ('ok'), max and 95th percentile of "
            "max_l R_l / P_det, link satisfaction (node-steps with >= C out-links), fraction of steps "
            "connected (two-way links), mean transmit power and decision time per step. Rows whose predictor "
            "or controller cannot be loaded (gkae without a model file, rl without a policy) are skipped with "
            "a note."
        ),
    )
    bench.add_argument("--episodes", type=int, default=3, help="episodes per row and preset (default %(default)s)")
    bench.add_argument("--steps", type=int, default=400, help="steps per episode, 0.1 s each (default %(default)s)")
    bench.add_argument("--seed", type=int, default=0, help="env seed of episode 0; episode e uses seed + e (default %(default)s)")
    bench.add_argument("--preset", action="append", default=None,
                       help="preset name, repeatable or a comma list (default: paper, hard, hard_flocking)")
    bench.add_argument("--controllers", default=None,
                       help="comma list of controller names (all their default pairings) or controller+predictor "
                            "tokens, e.g. 'per_node,covert_first+constant_turn'; covert_first takes a variant "
                            "':nomargin' (trust the forecast) or ':speedmargin' (radius (v + v_wind) * time since "
                            "sensing, a guaranteed bound for last_seen) (default: every default pairing)")
    bench.add_argument("--out", default="outputs/benchmark", help="directory for results and plots (default %(default)s)")
    bench.add_argument("--json", default=None, help="JSON path (default OUT/results.json)")
    bench.add_argument("--csv", default=None, help="CSV path (default OUT/results.csv)")
    bench.add_argument("--no-plots", action="store_true", help="skip the plots")
    bench.add_argument("--quick", action="store_true", help="a tiny run: 1 episode of 40 steps (overrides --episodes, --steps)")
    bench.set_defaults(func=run_benchmark)

    rep = subparsers.add_parser(
        "reproduce",
        help="the paper's Figs. 5a, 5b, 5c and 6, with a line per figure against the paper's claim",
        description=(
            "Fig. 5a: received power at the UAVs over time against P_det under P2' uniform power with oracle "
            "(and gkae, when its model loads) forecasts. Fig. 5b: mean optimal uniform power against N for "
            "SNR targets 5, 10, 15 dB. Fig. 5c: the same against C. Fig. 6: topologies at N = 10 and 25 with "
            "C = 5 after the optimal uniform power. Writes PNGs and results.json to --out."
        ),
    )
    rep.add_argument("--out", default="outputs/reproduce", help="directory for the figures (default %(default)s)")
    rep.add_argument("--seed", type=int, default=0, help="base seed (default %(default)s)")
    rep.add_argument("--episodes", type=int, default=5, help="Fig. 5a: episodes of --steps steps (default %(default)s)")
    rep.add_argument("--steps", type=int, default=400, help="Fig. 5a: steps per episode (default %(default)s)")
    rep.add_argument("--layouts", type=int, default=40,
                     help="Figs. 5b, 5c, 6: random node layouts per point, 80 fading draws each (default %(default)s)")
    rep.add_argument("--quick", action="store_true", help="a tiny run (1 episode of 80 steps, 4 layouts)")
    rep.set_defaults(func=run_reproduce)


def run_benchmark(args: argparse.Namespace) -> int:
    from pathlib import Path

    from rich.console import Console

    from . import benchmark as bm

    episodes, steps = (1, 40) if args.quick else (args.episodes, args.steps)
    pairings = bm.parse_pairings(args.controllers)
    presets = bm.parse_presets(args.preset)
    out = Path(args.out)
    rows, ratios = bm.run_benchmark(pairings, presets, episodes, steps, args.seed)
    if not rows:
        print("covert-uav benchmark: no row could run (see the notes above)", file=sys.stderr)
        return 1
    console = Console(width=None if sys.stdout.isatty() else 170)
    console.print(bm.table(rows))
    json_path = args.json or str(out / "results.json")
    csv_path = args.csv or str(out / "results.csv")
    bm.write_json(rows, json_path)
    bm.write_csv(rows, csv_path)
    written = [json_path, csv_path]
    if not args.no_plots:
        written += bm.plot(rows, ratios, str(out))
    print("wrote " + ", ".join(written))
    return 0


def run_reproduce(args: argparse.Namespace) -> int:
    from . import reproduce

    if args.quick:
        episodes, steps, layouts = 1, 80, 4
    else:
        episodes, steps, layouts = args.episodes, args.steps, args.layouts
    reproduce.run(args.out, seed=args.seed, episodes=episodes, steps=steps, layouts=layouts)
    return 0
