"""``covert-uav eval-predictors``: forecast error of every predictor on held-out flights.

For each preset ("paper" and "flocking", the mobility models predictors are
trained on, and "patrol" as a robustness row) the command cuts test-split
windows (a 10-position track, then 80 true positions; DESIGN.md section 5),
forecasts 80 steps with every predictor and reports

* RMSE in metres of the 3-D position error at steps 1, 10, 20, 40, 80;
* the paper's ``eps_pred`` at p = 80 (DESIGN.md section 7): squared error
  summed over steps 2..80, averaged over windows, UAVs and coordinates, with x
  and y min-max scaled to [0, 1] over that preset's test windows (tracks and
  futures). z is constant (its min-max range is zero), so it is left out of
  eps_pred; the RMSE still counts it.

It writes ``results.json`` and ``results.csv`` to ``--out`` and, unless
``--no-plots``, ``fig4_trajectories.png``: true against forecast trajectories
of 4 UAVs over 80 steps, one panel per mobility model (the paper's Fig. 4).
A predictor whose model cannot be loaded (e.g. a learned one not shipped yet)
is reported as missing, and the others still run.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

PRESETS = ("paper", "flocking", "patrol")
ROBUSTNESS_PRESETS = ("patrol",)  # not a training distribution of the learned predictors
HORIZONS = (1, 10, 20, 40, 80)  # steps at which RMSE is reported
P = 80  # forecast horizon, and the p of eps_pred
SCALING = (
    "eps_pred: sum over steps 2..80 of squared error, x and y min-max scaled to [0, 1] over each "
    "preset's test windows (tracks + futures), mean over windows, UAVs and x, y; z is constant "
    "(range 0) and left out. RMSE: metres, 3-D."
)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "eval-predictors",
        help="RMSE and eps_pred of every predictor on held-out flights; Fig. 4",
        description=(
            "Forecast 80 steps on test-split windows of the paper, flocking and patrol (robustness) presets; "
            "report RMSE (m) at steps 1, 10, 20, 40, 80 and eps_pred at p = 80; write results.json, "
            "results.csv and Fig. 4 (true against forecast trajectories) to --out."
        ),
    )
    parser.add_argument("--flights", type=int, default=10,
                        help="test flights per preset, 1200 steps each, 56 windows per flight (default 10)")
    parser.add_argument("--out", default="outputs/eval-predictors",
                        help="directory for results.json, results.csv and the figure (default %(default)s)")
    parser.add_argument("--predictors", default=None,
                        help="comma-separated registry names (default: every name in predictors.available())")
    parser.add_argument("--figure-predictor", default="gkae",
                        help="predictor drawn in Fig. 4 (default gkae; constant_turn if it cannot be loaded)")
    parser.add_argument("--no-plots", action="store_true", help="skip Fig. 4")
    from predictors.evaluation import add_sensed_arguments

    add_sensed_arguments(parser)  # noisy sensed episodes: noise levels, coverage, 8-UAV swarms
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import predictors
    from predictors.data import make_windows
    from predictors.metrics import eps_pred, minmax_bounds, rmse_by_horizon
    from rich.console import Console
    from rich.table import Table
    from tqdm import tqdm

    if isinstance(args.flights, bool) or not isinstance(args.flights, int) or args.flights < 1:
        raise ValueError(f"--flights must be a positive integer, got {args.flights!r}")
    names = _parse_names(args.predictors, predictors.available())
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)

    windows = {preset: make_windows(preset, "test", args.flights, horizon=P) for preset in PRESETS}
    bounds = {preset: minmax_bounds(w.tracks, w.futures) for preset, w in windows.items()}
    loaded, missing = _load(names)

    rows = []
    progress = tqdm(total=len(PRESETS) * len(loaded), desc="eval-predictors", unit="run")
    for preset in PRESETS:
        w = windows[preset]
        lo, hi = bounds[preset]
        for name in names:
            row = {"preset": preset, "role": "robustness" if preset in ROBUSTNESS_PRESETS else "main",
                   "predictor": name, "windows": len(w)}
            if name in missing:
                rows.append({**row, "status": "missing", "reason": missing[name]})
                continue
            forecast = loaded[name].predict_batch(w.tracks, P)
            rmse = rmse_by_horizon(forecast, w.futures)
            rows.append({**row, "status": "ok",
                         "rmse_m": {str(h): float(rmse[h - 1]) for h in HORIZONS},
                         "rmse_all_m": [float(v) for v in rmse],
                         "eps_pred": eps_pred(forecast, w.futures, lo, hi)})
            progress.update(1)
    progress.close()

    console = Console()
    if not console.is_terminal:  # a pipe or a log file: do not squeeze the table into 80 columns
        console = Console(width=max(console.width, 140))
    _print_table(rows, args.flights, console, Table)
    from predictors.evaluation import sensed_section

    sensed_rows = sensed_section(args, console, names)
    meta = {"flights_per_preset": args.flights, "split": "test", "track_length": int(windows["paper"].tracks.shape[1]),
            "horizon": P, "horizons_reported": list(HORIZONS), "scaling": SCALING,
            "minmax_bounds_m": {p: {"lo": b[0].tolist(), "hi": b[1].tolist()} for p, b in bounds.items()}}
    (out_dir / "results.json").write_text(json.dumps({"meta": meta, "rows": rows, "sensed_rows": sensed_rows}, indent=2))
    _write_csv(out_dir / "results.csv", rows)
    written = ["results.json", "results.csv"]

    if not args.no_plots:
        figure_name, figure_predictor = _figure_predictor(args.figure_predictor, loaded)
        _plot_fig4(out_dir / "fig4_trajectories.png", windows, figure_name, figure_predictor)
        written.append("fig4_trajectories.png")
        if sensed_rows:  # Fig. 4 for a noisy case: 1 m of noise, forecasts from the tracker
            from predictors.evaluation import plot_noisy_fig4

            own_tracker = getattr(figure_predictor, "tracker_config", None) is not None
            noisy_name = figure_name if own_tracker else f"{figure_name}+tracker"
            plot_noisy_fig4(out_dir / "fig4_trajectories_noisy.png", noisy_name, 1.0)
            written.append("fig4_trajectories_noisy.png")
    print(f"wrote {', '.join(written)} to {out_dir}")
    return 0


def _parse_names(text: str | None, available: list[str]) -> list[str]:
    if text is None:
        return list(available)
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ValueError(f"--predictors must name at least one predictor, got {text!r}")
    unknown = [n for n in names if n not in available]
    if unknown:
        raise ValueError(f"--predictors: unknown name(s) {unknown}; expected a comma list from {available}")
    return list(dict.fromkeys(names))


def _load(names: list[str]) -> tuple[dict, dict[str, str]]:
    """Ready predictors by name, and the reason for each one that cannot be loaded."""
    import predictors

    loaded, missing = {}, {}
    for name in names:
        try:
            loaded[name] = predictors.get(name)
        except Exception as err:  # a missing shipped model, or its optional dependency
            missing[name] = f"{type(err).__name__}: {err}"
    return loaded, missing


def _print_table(rows: list[dict], flights: int, console, Table) -> None:
    table = Table(title=f"Predictor error on test windows ({flights} flights per preset)", caption=SCALING)
    table.add_column("preset", no_wrap=True)
    table.add_column("predictor", no_wrap=True)
    for h in HORIZONS:
        table.add_column(f"RMSE@{h} (m)", justify="right")
    table.add_column(f"eps_pred p={P}", justify="right")
    last_preset = None
    for row in rows:
        if last_preset is not None and row["preset"] != last_preset:
            table.add_section()
        last_preset = row["preset"]
        preset = row["preset"] + (" (robustness)" if row["role"] == "robustness" else "")
        if row["status"] != "ok":
            table.add_row(preset, row["predictor"], *["missing"] * len(HORIZONS), "missing")
            continue
        table.add_row(preset, row["predictor"], *[f"{row['rmse_m'][str(h)]:.3g}" for h in HORIZONS],
                      f"{row['eps_pred']:.3g}")
    console.print(table)
    for row in rows:
        if row["status"] != "ok" and row["preset"] == PRESETS[0]:
            console.print(f"[yellow]{row['predictor']} missing[/yellow]: {row['reason']}")


def _write_csv(path: Path, rows: list[dict]) -> None:
    fields = ["preset", "role", "predictor", "status", *[f"rmse_{h}_m" for h in HORIZONS], "eps_pred", "windows", "reason"]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        for row in rows:
            flat = {k: row.get(k, "") for k in ("preset", "role", "predictor", "status", "windows", "reason")}
            if row["status"] == "ok":
                flat.update({f"rmse_{h}_m": row["rmse_m"][str(h)] for h in HORIZONS}, eps_pred=row["eps_pred"])
            writer.writerow(flat)


def _figure_predictor(requested: str, loaded: dict):
    """The predictor for Fig. 4: ``requested`` if it loads, else constant_turn (with a note)."""
    import predictors

    if requested in loaded:
        return requested, loaded[requested]
    try:
        return requested, predictors.get(requested)
    except Exception as err:
        print(f"figure predictor {requested!r} unavailable ({type(err).__name__}: {err}); drawing constant_turn instead")
        return "constant_turn", predictors.get("constant_turn")


def _plot_fig4(path: Path, windows: dict, name: str, predictor) -> None:
    """Fig. 4: sensed track, true and forecast 80-step trajectories of each UAV, one panel per preset."""
    try:
        from matplotlib.figure import Figure
    except ImportError as err:  # pragma: no cover - matplotlib is a dependency
        raise ImportError("Fig. 4 needs matplotlib: pip install matplotlib (or pass --no-plots)") from err

    fig = Figure(figsize=(5.0 * len(windows), 4.8), layout="constrained")
    axes = fig.subplots(1, len(windows))
    for ax, (preset, w) in zip(np.atleast_1d(axes), windows.items()):
        track, truth = w.tracks[0], w.futures[0]  # the first test window: deterministic
        forecast = predictor.predict(track, P)
        error = np.linalg.norm(forecast[-1] - truth[-1], axis=-1).mean()
        for l in range(track.shape[1]):
            colour = f"C{l % 10}"
            ax.plot(track[:, l, 0], track[:, l, 1], color=colour, lw=3, alpha=0.4)
            ax.plot(truth[:, l, 0], truth[:, l, 1], color=colour, lw=1.5, label="true" if l == 0 else None)
            ax.plot(forecast[:, l, 0], forecast[:, l, 1], color=colour, lw=1.5, ls="--",
                    label="forecast" if l == 0 else None)
            ax.plot(*track[-1, l, :2], "o", color=colour, ms=4)
        ax.set_title(f"{preset}: {name}, mean error at step {P} = {error:.2f} m", fontsize=10)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(f"True (solid) and forecast (dashed) trajectories over {P} steps; thick: the sensed track")
    fig.savefig(path, dpi=120)
