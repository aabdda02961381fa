"""``covert-uav eval-predictors``: forecast error of every predictor on held-out flights, and Fig. 4.

The windows, the scores and the tables are :mod:`predictors.evaluation.windows`;
this module parses, prints and writes.
"""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "eval-predictors",
        help="RMSE and eps_pred of every predictor on held-out flights; Fig. 4",
        description=(
            "Forecast 80 steps on test-split windows of the paper, flocking and patrol (robustness) presets; "
            "report RMSE (m) at steps 1, 10, 20, 40, 80 and eps_pred at p = 80; write results.json, "
            "results.csv and Fig. 4 (true against forecast trajectories) to a new folder "
            "outputs/eval-predictors/<UTC time> (or --out)."
        ),
    )
    parser.add_argument("--flights", type=int, default=10, help="test flights per preset, 1200 steps each, 56 windows per flight")
    parser.add_argument("--out", default=None, help="folder for every file of the run; None: a new outputs/eval-predictors/<UTC time>")
    parser.add_argument("--json", default=None, help="write the results as JSON to this path; without --out, nothing else is written")
    parser.add_argument("--predictors", default=None, help="comma-separated registry names; None: every name in predictors.available()")
    parser.add_argument("--model", action="append", default=[], metavar="NAME=PATH",
                        help="load predictor NAME from the model file PATH (e.g. gkae=my_models/gkae.pt), repeatable")
    parser.add_argument("--figure-predictor", default="gkae", help="predictor drawn in Fig. 4 (constant_turn if it cannot be loaded)")
    parser.add_argument("--no-plots", action="store_true", help="skip Fig. 4")
    parser.add_argument("--full", action="store_true",
                        help="print every sensed-episode row (preset x swarm size x noise x predictor), not the "
                             "one-line-per-predictor summary; the JSON always holds every row")
    from predictors.evaluation.sensed import add_sensed_arguments

    add_sensed_arguments(parser)  # sensed episodes: noise levels, coverage of the error radii, 8-UAV swarms
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    import predictors

    from predictors.evaluation import windows as pe
    from .cmd_benchmark import parse_models
    from .outputs import console, run_folder, write_csv, write_json
    from .plots import fig4_plot

    names = pe.parse_names(args.predictors, predictors.available())
    with tqdm(total=len(pe.PRESETS) * len(names), desc="eval-predictors", unit="run", smoothing=0) as bar:
        rows, meta, windows, loaded = pe.evaluate_predictors(names, args.flights, progress=bar.update,
                                                             model_paths=parse_models(args.model))
    screen = console()
    for item in pe.tables(rows, args.flights):
        screen.print(item)
    from predictors.evaluation.sensed import plot_noisy_fig4, sensed_section

    sensed_rows = sensed_section(args, screen, names, parse_models(args.model))
    payload = {"meta": meta, "rows": rows, "sensed_rows": sensed_rows}
    written = []
    if args.json:
        written.append(write_json(payload, args.json))
    if args.out is not None or not args.json:
        out = run_folder("eval-predictors", args.out)
        written.append(write_json(payload, out / "results.json"))
        written.append(write_csv(pe.csv_rows(rows), out / "results.csv", pe.CSV_FIELDS))
        if not args.no_plots:
            name, predictor = pe.figure_predictor(args.figure_predictor, loaded)
            fig4_plot(out / "fig4_trajectories.png", windows, name, predictor, pe.P)
            written.append(out / "fig4_trajectories.png")
            if sensed_rows:  # Fig. 4 for a noisy case: 1 m of noise, forecasts from the tracker
                own_tracker = getattr(predictor, "tracker_config", None) is not None
                plot_noisy_fig4(out / "fig4_trajectories_noisy.png", name if own_tracker else f"{name}+tracker", 1.0)
                written.append(out / "fig4_trajectories_noisy.png")
    print("wrote " + ", ".join(str(p) for p in written))
    return 0
