"""Predictor data and training subcommands: ``make-dataset``, ``train-gkae``, ``eval-family``, ``sweep-koopman-dim``.

They parse arguments, call :mod:`predictors.training.datasets`, :mod:`predictors.training.trainer`
and :mod:`predictors.evaluation.family`, and print or write the results. Torch loads
inside the command functions, so the tool starts fast. The seed of a training
run seeds the run's one ``torch.Generator`` (see :mod:`predictors.training.trainer`).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

LEARNED = ("gkae", "kae", "gru", "transformer")


def register(subparsers: argparse._SubParsersAction) -> None:
    from predictors.training.families import MEMBERS

    p = subparsers.add_parser(
        "make-dataset", help="fly train/val/test flights of the swarm-behaviour family into one .npz",
        description="Fly flights of the family members (predictors.training.families) with 2-12 UAVs at the scenario's "
                    f"physical scale and save them with what they hold. Members: {', '.join(MEMBERS)}.")
    p.add_argument("--out", required=True, type=Path, help="output .npz path")
    p.add_argument("--members", default=",".join(MEMBERS),
                   help="comma-separated members, each optionally NAME:WEIGHT for a mixture (weight 1 without one)")
    p.add_argument("--flights", type=int, default=24, help="training flights per member at weight 1")
    p.add_argument("--val-flights", type=int, default=4, help="validation flights per member")
    p.add_argument("--test-flights", type=int, default=8, help="test flights per member")
    p.add_argument("--min-uavs", type=int, default=2, help="smallest swarm")
    p.add_argument("--max-uavs", type=int, default=12, help="largest swarm")
    p.add_argument("--flight-steps", type=int, default=600, help="steps per flight after warm-up")
    p.add_argument("--stride", type=int, default=20, help="steps between window starts")
    p.add_argument("--sensing-noise-m", type=float, default=0.0,
                   help="Gaussian std per coordinate of the sensed tracks, m")
    p.add_argument("--scale-preset", default="paper", help="preset giving speed, altitude, dt, turn-rate bound")
    p.add_argument("--seed", type=int, default=0, help="dataset seed")
    p.add_argument("--tracked", action="store_true",
                   help="sense each flight as the env does (noise, dropout, interval drawn per flight) and store what "
                        "the tracker feeds a NAME+tracker forecaster (predictors.training.tracked_data)")
    p.add_argument("--noise-range-m", default="0.2,8", help="--tracked: LOW,HIGH of the log-uniform noise std, m")
    p.add_argument("--max-dropout", type=float, default=0.3, help="--tracked: largest dropout probability")
    p.add_argument("--intervals", default="40,80,80,160", help="--tracked: sensing intervals, one drawn per flight")
    p.set_defaults(func=make_dataset_cmd)

    p = subparsers.add_parser("train-gkae", help="train a learned forecaster: gkae, kae, gru or transformer",
                              description="Train on a make-dataset file with one recipe for every model "
                                          "(predictors.training.trainer); resumable, atomic checkpoints, CSV log. Load the "
                                          "result with predictors.get(MODEL, path=OUT) or --predictor MODEL:OUT.")
    _training_args(p)
    p.add_argument("--out", required=True, type=Path, help="model file to write (checkpoint: OUT.ckpt)")
    p.add_argument("--epochs", type=int, default=20, help="training epochs")
    p.add_argument("--koopman-dim", type=int, default=32, help="Koopman dimension b, gkae/kae")
    p.add_argument("--hidden", type=int, default=None,
                   help="width: gkae/kae encoder, gru state, transformer d_model; None: the model's own")
    p.add_argument("--resume", action="store_true", help="continue from OUT.ckpt if it exists")
    p.add_argument("--no-tracker-features", action="store_true",
                   help="on a tracked data set (make-dataset --tracked), feed the model the smoothed tracks only, "
                        "not the tracker features (predictors.learned.features.tracker_features)")
    p.add_argument("--log-dir", type=Path, default=None, help="CSV log folder; None: next to OUT")
    p.add_argument("--export-unfinished", action="store_true",
                   help="do not train: write OUT from OUT.ckpt's best epoch so far (its info says how many epochs)")
    p.set_defaults(func=train_cmd)

    p = subparsers.add_parser("eval-family", help="per-member RMSE with intervals over flights; JSON",
                              description="RMSE (m) at 10, 20, 40, 80 steps of every predictor on each family "
                                          "member's test flights and on the flocking preset, 95%% bootstrap "
                                          "intervals over flights, ratios to constant turn. With --noise-levels: "
                                          "sensed flights through reset/sense at each noise level instead "
                                          "(predictors.evaluation.family_sensed), paired intervals of the ratios.")
    p.add_argument("--dataset", type=Path, default=None, help="a make-dataset .npz (its test split is used)")
    p.add_argument("--predictors", default=None,
                   help="comma-separated registry names, or NAME=PATH for a model file, or (with --noise-levels) "
                        "LABEL=NAME=PATH; None: constant_turn and every learned model (with --noise-levels their "
                        "+tracker forms)")
    p.add_argument("--noise-levels", default=None, help="sensed mode: sensing noise std (m) per coordinate, e.g. 0,1,5")
    p.add_argument("--swarm-sizes", default="4,8", help="sensed mode: UAVs per swarm")
    p.add_argument("--sensed-flights", type=int, default=20, help="sensed mode: flights per behaviour and swarm size")
    p.add_argument("--dropout", type=float, default=0.0,
                   help="sensed mode: chance that a UAV is missed at each sensing instant after the first")
    p.add_argument("--behaviours", type=Path, default=None,
                   help="sensed mode: a Python file with MEMBERS (name -> object with coupled, constant_turn_exact) "
                        "and simulate_flight(member, L, steps, rng), behaviours of one's own instead of the family")
    p.add_argument("--preset-flights", type=int, default=10, help="test flights of the flocking preset")
    p.add_argument("--physical-limits", action="store_true",
                   help="hold forecasts to the physical bounds as predictors.get does; without it, score the raw forecasts")
    p.add_argument("--out", "--json", dest="out", type=Path, default=Path("outputs/eval-family/predictors.json"), help="JSON file")
    p.set_defaults(func=eval_family_cmd)

    p = subparsers.add_parser("sweep-koopman-dim", help="paper Fig. 3: training loss and error against Koopman dimension b",
                              description="Train one GKAE/KAE per Koopman dimension b on a make-dataset file and draw "
                                          "Fig. 3a (training loss against epoch) and Fig. 3b (median RMSE@80 over the "
                                          "members, relative to constant turn, against b); write sweep.csv.")
    _training_args(p)
    p.add_argument("--out-dir", required=True, type=Path, help="folder for fig3a_loss.png, fig3b_rmse.png, sweep.csv")
    p.add_argument("--dims", default="2,4,8,16,32", help="comma-separated b values")
    p.add_argument("--epochs", type=int, default=8, help="epochs per b")
    p.add_argument("--max-train-windows", type=int, default=0, help="use about N evenly spaced training windows (0: all)")
    p.set_defaults(func=sweep_cmd)


def _training_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dataset", required=True, type=Path, help="a make-dataset .npz")
    p.add_argument("--model", choices=LEARNED, default="gkae", help="which forecaster")
    p.add_argument("--koopman", choices=("fixed", "auxiliary"), default="fixed", help="gkae/kae: fixed K or eigenvalues from g(0)")
    p.add_argument("--pred-steps", type=int, default=80, help="steps of the prediction loss (paper S_p = 20)")
    p.add_argument("--batch-uavs", type=int, default=512, help="UAV tracks per batch")
    p.add_argument("--lr", type=float, default=3e-3, help="Adam learning rate, cosine-decayed")
    p.add_argument("--seed", type=int, default=0, help="seed of the run's torch.Generator")
    p.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    p.add_argument("--normaliser", choices=("member", "member_noise", "step"), default="member",
                   help="loss normaliser: constant turn's error per member (and noise class: member_noise) or pooled")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _members(text: str) -> tuple[tuple[str, ...], tuple[float, ...]]:
    names, weights = [], []
    for item in (s.strip() for s in text.split(",") if s.strip()):
        name, _, weight = item.partition(":")
        names.append(name)
        try:
            weights.append(float(weight) if weight else 1.0)
        except ValueError:
            raise ValueError(f"--members: weight of {name!r} must be a number, got {weight!r}") from None
    return tuple(names), tuple(weights)


def make_dataset_cmd(args: argparse.Namespace) -> int:
    from predictors.training.datasets import DatasetConfig, make_dataset

    members, weights = _members(args.members)
    config = DatasetConfig(members=members, weights=weights, train_flights=args.flights, val_flights=args.val_flights,
                           test_flights=args.test_flights, min_uavs=args.min_uavs, max_uavs=args.max_uavs,
                           flight_steps=args.flight_steps, stride=args.stride, sensing_noise_m=args.sensing_noise_m,
                           scale_preset=args.scale_preset, seed=args.seed)
    if args.tracked:
        from predictors.training.tracked_data import SensingDraw, make_tracked_dataset

        try:
            lo, hi = (float(x) for x in args.noise_range_m.split(","))
            intervals = tuple(int(x) for x in args.intervals.split(",") if x.strip())
        except ValueError:
            raise ValueError(f"--noise-range-m must be LOW,HIGH and --intervals a comma list of integers, "
                             f"got {args.noise_range_m!r} and {args.intervals!r}") from None
        counts = make_tracked_dataset(args.out, config, SensingDraw(noise_range_m=(lo, hi), max_dropout=args.max_dropout,
                                                                    intervals=intervals))
    else:
        counts = make_dataset(args.out, config)
    print(f"wrote {args.out}: " + ", ".join(f"{k} {v} windows" for k, v in counts.items()))
    return 0


def model_config(args: argparse.Namespace, koopman_dim: int | None = None, tracked: bool = False):
    """The model's settings; ``tracked``: trained on a tracked data set, so it reads the tracker
    features unless ``--no-tracker-features``."""
    from predictors.learned.features import STATE_FEATURES
    from predictors.learned.gkae import GKAEConfig
    from predictors.learned.seq_gru import GRUConfig
    from predictors.learned.seq_transformer import TransformerConfig

    size = {} if args.hidden is None else {"hidden": args.hidden}
    state = {"state_features": STATE_FEATURES} if tracked and not getattr(args, "no_tracker_features", False) else {}
    if args.model in ("gkae", "kae"):
        return GKAEConfig(model=args.model, koopman=args.koopman, koopman_dim=koopman_dim or args.koopman_dim, **size, **state)
    if args.model == "gru":
        return GRUConfig(**size, **state)
    return TransformerConfig(**({} if args.hidden is None else {"d_model": args.hidden}), horizon=args.pred_steps, **state)


def train_config(args: argparse.Namespace, epochs: int, max_train_windows: int = 0):
    from predictors.training.trainer import TrainConfig

    return TrainConfig(epochs=epochs, batch_uavs=args.batch_uavs, learning_rate=args.lr, pred_steps=args.pred_steps,
                       seed=args.seed, threads=args.threads, max_train_windows=max_train_windows,
                       normaliser=getattr(args, "normaliser", "member"))


def train_cmd(args: argparse.Namespace) -> int:
    from predictors.training.tracked_data import load_training_data
    from predictors.training.trainer import train

    command = "covert-uav " + shlex.join(getattr(args, "argv", sys.argv[1:]))
    if getattr(args, "export_unfinished", False):
        from predictors.training.trainer import export_unfinished

        p = export_unfinished(args.out, command=command)
        print(f"wrote {args.out}: {p.info['unfinished']}")
        return 0
    t0 = time.perf_counter()
    data = load_training_data(args.dataset)
    if args.pred_steps > data["train"].horizon:  # a longer loss than the data set's windows: cut longer ones
        data = load_training_data(args.dataset, horizon=args.pred_steps)
    tracked = any(hasattr(g, "state_of") for g in data["train"].groups.values())
    predictor = train(data, args.out, model_config(args, tracked=tracked), train_config(args, args.epochs), resume=args.resume,
                      log_dir=args.log_dir, progress=not args.quiet, command=command)
    if predictor.info["epochs_done"] >= args.epochs:
        print(f"wrote {args.out} ({time.perf_counter() - t0:.0f} s; {predictor.info['train_seconds']} s of training)")
    return 0


def load_named(spec: str):
    """A registry name, or NAME=PATH: a learned model of kind NAME from PATH."""
    import predictors

    name, _, path = spec.partition("=")
    return name, (predictors.get(name, path=Path(path)) if path else predictors.get(name))


SENSED_PREDICTORS = "constant_turn,gkae+tracker,gkae_nograph+tracker,kae+tracker,gru+tracker,transformer+tracker"


def _behaviours(path: Path | None):
    """(members, fly) of the family, or of a behaviours file (:func:`predictors.evaluation.behaviours.load_behaviours`)."""
    from predictors.evaluation.behaviours import load_behaviours

    return load_behaviours(path)


def eval_family_sensed(args: argparse.Namespace) -> int:
    from predictors.evaluation.family_sensed import evaluate_behaviours
    from predictors.learned.fileio import atomic_write

    specs = [s.strip() for s in (args.predictors or SENSED_PREDICTORS).split(",") if s.strip()]
    # NAME, NAME=PATH, or LABEL=NAME=PATH (to compare two files of one kind)
    factories = {spec.partition("=")[0]: (lambda spec=spec: load_named(spec.partition("=")[2] if spec.count("=") > 1 else spec)[1])
                 for spec in specs}
    levels = [float(x) for x in args.noise_levels.split(",") if x.strip()]
    sizes = [int(x) for x in args.swarm_sizes.split(",") if x.strip()]
    members, fly = _behaviours(args.behaviours)
    t0 = time.perf_counter()
    rows = evaluate_behaviours(factories, members, fly, levels, sizes, flights=args.sensed_flights, dropout=args.dropout,
                               progress=lambda r: print(f"[{time.perf_counter() - t0:6.0f}s] {r['member']} L={r['num_uavs']}", flush=True))
    out = {"meta": {"behaviours": str(args.behaviours or "predictors.training.families"), "noise_levels_m": levels,
                    "dropout": args.dropout,
                    "swarm_sizes": sizes, "flights": args.sensed_flights, "steps": 800, "sensing_interval": 80,
                    "reference": "constant_turn (through its tracker)", "seconds": round(time.perf_counter() - t0, 1),
                    "interval": "95% bootstrap over flights (1000 resamples); ratios: paired resampling",
                    "rmse": "metres, 3-D, every sensing instant and UAV, flights weighted equally",
                    "predictors": specs}, "rows": rows}
    atomic_write(args.out, lambda fh: fh.write(json.dumps(out, indent=1).encode()))
    print(sensed_table(rows, list(factories)))
    print(f"wrote {args.out}")
    return 0


def sensed_table(rows: list[dict], names: list[str], horizon: str = "80") -> str:
    """Markdown: per behaviour, size and noise, RMSE at ``horizon`` and each predictor's ratio to constant turn."""
    by = {(r["member"], r["num_uavs"], r["noise_m"], r["predictor"]): r for r in rows}
    keys = list(dict.fromkeys((r["member"], r["num_uavs"], r["noise_m"]) for r in rows))
    lines = ["| member | L | noise | " + " | ".join(names) + " |", "|" + "---|" * (3 + len(names))]
    for k in keys:
        cells = []
        for n in names:
            r = by.get((*k, n))
            ratio = None if r is None else r["ratio"][horizon]
            cells.append("-" if r is None else f"{r['rmse_m'][horizon]:.2f}" + ("" if ratio is None or n == "constant_turn" else f" ({ratio:.3f})"))
        lines.append(f"| {k[0]} | {k[1]} | {k[2]:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def eval_family_cmd(args: argparse.Namespace) -> int:
    if args.noise_levels is not None:
        return eval_family_sensed(args)
    if args.dataset is None:
        raise ValueError("eval-family needs --dataset (windows of a data set) or --noise-levels (sensed flights)")
    args.predictors = args.predictors or "constant_turn,gkae,gkae_nograph,kae,gru,transformer"
    from predictors.training.datasets import dataset_meta
    from predictors.evaluation.family import HORIZONS, evaluate_members, evaluate_windows, preset_windows

    from predictors.tracking.limits import PhysicalLimits

    loaded = dict(load_named(s.strip()) for s in args.predictors.split(",") if s.strip())
    if not args.physical_limits:
        for p in loaded.values():
            p.limits = PhysicalLimits(1e9, 1e9)  # the forecasters themselves, not the bounds' projection
    from predictors.training.tracked_data import load_training_data

    split = load_training_data(args.dataset)["test"]
    t0 = time.perf_counter()
    rows = evaluate_members(loaded, split)
    rows += evaluate_windows(loaded, "preset:flocking", preset_windows("flocking", args.preset_flights))
    training = {name: {k: p.info.get(k) for k in ("train_seconds", "epochs_done", "train_windows", "parameters", "command")}
                for name, p in loaded.items() if getattr(p, "info", None)}
    out = {"meta": {"dataset": str(args.dataset), "dataset_config": dataset_meta(args.dataset)["config"], "split": "test",
                    "horizons": list(HORIZONS), "interval": "95% bootstrap over flights (1000 resamples)",
                    "rmse": "metres, 3-D, over windows and UAVs, flights weighted equally",
                    "preset:flocking": f"covert_env flocking preset, 4 UAVs, {args.preset_flights} test flights as in eval-predictors",
                    "physical_limits": bool(args.physical_limits), "seconds": round(time.perf_counter() - t0, 1)},
           "training": training, "rows": rows}
    from predictors.learned.fileio import atomic_write

    atomic_write(args.out, lambda fh: fh.write(json.dumps(out, indent=1).encode()))
    print(table(rows, list(loaded)))
    print(f"wrote {args.out}")
    return 0


def table(rows: list[dict], names: list[str], horizons=("20", "80")) -> str:
    """Markdown table: RMSE (m) at the given steps per member (rows) and predictor (columns)."""
    members = list(dict.fromkeys(r["member"] for r in rows))
    by = {(r["member"], r["predictor"]): r for r in rows}
    head = "| member | " + " | ".join(f"{n} @{h}" for n in names for h in horizons) + " |"
    lines = [head, "|" + "---|" * (1 + len(names) * len(horizons))]
    for m in members:
        cells = [f"{by[(m, n)]['rmse_m'][h]:.2f}" for n in names for h in horizons]
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def sweep_cmd(args: argparse.Namespace) -> int:
    import csv

    import numpy as np

    import predictors
    from predictors.training.datasets import load_dataset
    from predictors.evaluation.family import evaluate_members
    from predictors.training.trainer import train

    dims = [int(s) for s in args.dims.split(",") if s.strip()]
    if not dims or min(dims) < 2:
        raise ValueError(f"--dims must list even integers >= 2, got {args.dims!r}")
    data = load_dataset(args.dataset)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    curves, rows = {}, []
    for b in dims:
        run_dir = args.out_dir / f"b{b}"
        p = train(data, run_dir / "model.pt", model_config(args, b), train_config(args, args.epochs, args.max_train_windows),
                  log_dir=run_dir, progress=not args.quiet)
        with open(run_dir / "model_log.csv") as fh:
            curves[b] = [float(r["train_loss"]) for r in csv.DictReader(fh)]
        res = evaluate_members({"constant_turn": predictors.get("constant_turn"), "model": p}, data["test"], resamples=10)
        ratios = [r["ratio_to_constant_turn"]["80"] for r in res if r["predictor"] == "model" and r["ratio_to_constant_turn"]["80"]]
        rows.append({"koopman_dim": b, "final_train_loss": curves[b][-1], "median_ratio_80": float(np.median(ratios))})
        print(rows[-1])
    with open(args.out_dir / "sweep.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    _plot_sweep(args.out_dir, dims, curves, rows)
    print(f"wrote {args.out_dir}/fig3a_loss.png, fig3b_rmse.png, sweep.csv")
    return 0


def _plot_sweep(out_dir: Path, dims, curves, rows) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    for b, c in curves.items():
        ax.plot(range(1, len(c) + 1), c, label=f"b = {b}")
    ax.set(xlabel="epoch", ylabel="training loss (relative to constant turn)", yscale="log", title="Fig. 3a")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out_dir / "fig3a_loss.png", dpi=120)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(dims, [r["median_ratio_80"] for r in rows], "o-")
    ax.set(xlabel="Koopman dimension b", ylabel="median RMSE@80 / constant turn", title="Fig. 3b")
    fig.tight_layout()
    fig.savefig(out_dir / "fig3b_rmse.png", dpi=120)
    plt.close(fig)
