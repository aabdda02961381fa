"""GKAE training commands: ``make-dataset``, ``train-gkae``, ``sweep-koopman-dim`` (paper Fig. 3).

Torch and the training code load inside the command functions, so the tool
starts fast. The seed of a training run is used here, at the entry point, to
seed the run's one ``torch.Generator`` (see :mod:`predictors.training`).
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "make-dataset", help="simulate train/val/test windows (paper + flocking) into one .npz",
        description="Simulate swarm flights of each preset, cut them into track/future windows and split them "
                    "by flight seed into train, val and test; write one .npz atomically.")
    p.add_argument("--out", required=True, type=Path, help="output .npz path")
    p.add_argument("--presets", default="paper,flocking", help="comma-separated scenario presets")
    p.add_argument("--flights", type=int, default=200, help="training flights per preset")
    p.add_argument("--val-flights", type=int, default=20, help="validation flights per preset")
    p.add_argument("--test-flights", type=int, default=40, help="test flights per preset")
    p.add_argument("--flight-steps", type=int, default=1200, help="steps per flight")
    p.add_argument("--stride", type=int, default=20, help="steps between window starts")
    p.add_argument("--seed-offset", type=int, default=0, help="added to every flight seed")
    p.set_defaults(func=make_dataset_cmd)

    p = subparsers.add_parser(
        "train-gkae", help="train a GKAE (or the KAE ablation) predictor",
        description="Train a GKAE or KAE on a make-dataset file; checkpoint every epoch (resumable with --resume), "
                    "log to CSV and TensorBoard, and print the test error. Load the result with "
                    "predictors.get('gkae', path=OUT) or --predictor gkae:OUT.")
    _training_args(p)
    p.add_argument("--out", required=True, type=Path, help="model file to write (checkpoint: OUT.ckpt)")
    p.add_argument("--epochs", type=int, default=60, help="training epochs")
    p.add_argument("--koopman-dim", type=int, default=10, help="Koopman dimension b")
    p.add_argument("--resume", action="store_true", help="continue from OUT.ckpt if it exists")
    p.add_argument("--log-dir", type=Path, default=None, help="folder for the CSV log and TensorBoard events; None: next to OUT")
    p.set_defaults(func=train_cmd)

    p = subparsers.add_parser(
        "sweep-koopman-dim", help="paper Fig. 3: training loss and eps_pred against Koopman dimension b",
        description="Train one model per Koopman dimension b and draw Fig. 3a (training loss against epoch) "
                    "and Fig. 3b (eps_pred against b); write sweep.csv.")
    _training_args(p)
    p.add_argument("--out-dir", required=True, type=Path, help="folder for fig3a_loss.png, fig3b_eps_pred.png, sweep.csv")
    p.add_argument("--dims", default="2,4,6,10,16", help="comma-separated b values")
    p.add_argument("--epochs", type=int, default=8, help="epochs per b")
    p.add_argument("--horizon", type=int, default=40, help="eps_pred horizon p (paper Fig. 3b: 40)")
    p.add_argument("--max-train-windows", type=int, default=0, help="use N evenly spaced training windows (0: all)")
    p.set_defaults(func=sweep_cmd)


def _training_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dataset", required=True, type=Path, help="a make-dataset .npz")
    p.add_argument("--model", choices=("gkae", "kae"), default="gkae", help="gkae (graph encoder) or kae (per-UAV MLP encoder)")
    p.add_argument("--koopman", choices=("fixed", "auxiliary"), default="fixed", help="fixed K or eigenvalues from g(0)")
    p.add_argument("--pred-steps", type=int, default=80, help="steps of the prediction loss (paper S_p = 20)")
    p.add_argument("--batch-size", type=int, default=256, help="windows per Adam step")
    p.add_argument("--lr", type=float, default=3e-3, help="Adam learning rate (cosine-decayed)")
    p.add_argument("--seed", type=int, default=0, help="seed of the run's torch.Generator (weights, batch order)")
    p.add_argument("--threads", type=int, default=2, help="torch.set_num_threads")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def make_dataset_cmd(args: argparse.Namespace) -> int:
    from predictors.training import DatasetConfig, make_dataset

    config = DatasetConfig(
        presets=tuple(s.strip() for s in args.presets.split(",") if s.strip()),
        train_flights=args.flights,
        val_flights=args.val_flights,
        test_flights=args.test_flights,
        flight_steps=args.flight_steps,
        stride=args.stride,
        seed_offset=args.seed_offset,
    )
    counts = make_dataset(args.out, config)
    print(f"wrote {args.out}: " + ", ".join(f"{k} {v} windows" for k, v in counts.items()))
    return 0


def _configs(args: argparse.Namespace, koopman_dim: int, epochs: int, max_train_windows: int = 0):
    from predictors.gkae import GKAEConfig
    from predictors.training import TrainConfig

    model = GKAEConfig(model=args.model, koopman=args.koopman, koopman_dim=koopman_dim)
    train = TrainConfig(
        epochs=epochs,
        batch_size=args.batch_size,
        learning_rate=args.lr,
        pred_steps=args.pred_steps,
        seed=args.seed,
        threads=args.threads,
        max_train_windows=max_train_windows,
    )
    return model, train


def train_cmd(args: argparse.Namespace) -> int:
    import torch

    from predictors.training import evaluate, load_dataset, train

    torch.set_num_threads(args.threads)
    model, config = _configs(args, args.koopman_dim, args.epochs)
    command = "covert-uav " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    t0 = time.perf_counter()
    data = load_dataset(args.dataset)
    predictor = train(
        data, args.out, model, config, resume=args.resume, log_dir=args.log_dir, progress=not args.quiet, command=command
    )
    print(f"wrote {args.out} ({time.perf_counter() - t0:.0f} s)")
    for preset, res in evaluate(predictor, data["test"]).items():
        r = res["rmse_m"]
        print(
            f"test {preset}: RMSE@1/10/20/40/80 = "
            + "/".join(f"{r[k - 1]:.2f}" for k in (1, 10, 20, 40, 80) if k <= len(r))
            + f" m, eps_pred(p={len(r)}) = {res['eps_pred']:.6f} (min-max scaled per preset over the test windows)"
        )
    return 0


def sweep_cmd(args: argparse.Namespace) -> int:
    import csv

    import numpy as np
    import torch

    from predictors.training import evaluate, load_dataset, train

    torch.set_num_threads(args.threads)
    dims = [int(s) for s in args.dims.split(",") if s.strip()]
    if not dims or min(dims) < 1:
        raise ValueError(f"--dims must list positive integers, got {args.dims!r}")
    data = load_dataset(args.dataset)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    curves, rows = {}, []
    for b in dims:
        model, config = _configs(args, b, args.epochs, args.max_train_windows)
        run_dir = args.out_dir / f"b{b}"
        predictor = train(data, run_dir / "model.pt", model, config, log_dir=run_dir, progress=not args.quiet)
        with open(run_dir / "model_log.csv") as fh:
            log = list(csv.DictReader(fh))
        curves[b] = [float(r["train_loss"]) for r in log]
        res = evaluate(predictor, data["test"], horizon=args.horizon)
        row = {"koopman_dim": b, "final_train_loss": curves[b][-1]}
        for preset, r in res.items():
            row[f"eps_pred_{preset}"] = r["eps_pred"]
            row[f"rmse_{args.horizon}_{preset}_m"] = float(r["rmse_m"][-1])
        rows.append(row)
        print(row)
    with open(args.out_dir / "sweep.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    for b, c in curves.items():
        ax.plot(np.arange(1, len(c) + 1), c, label=f"b = {b}")
    ax.set_xlabel("epoch")
    ax.set_ylabel("training loss (scaled)")
    ax.set_yscale("log")
    ax.legend()
    ax.set_title("Fig. 3a: training loss against epoch")
    fig.tight_layout()
    fig.savefig(args.out_dir / "fig3a_loss.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 3.5))
    for key in [k for k in rows[0] if k.startswith("eps_pred_")]:
        ax.plot(dims, [r[key] for r in rows], "o-", label=key.removeprefix("eps_pred_"))
    ax.set_xlabel("Koopman dimension b")
    ax.set_ylabel(f"eps_pred (p = {args.horizon}, min-max scaled)")
    ax.set_yscale("log")
    ax.legend()
    ax.set_title("Fig. 3b: prediction error against b")
    fig.tight_layout()
    fig.savefig(args.out_dir / "fig3b_eps_pred.png", dpi=120)
    plt.close(fig)
    print(f"wrote {args.out_dir}/fig3a_loss.png, fig3b_eps_pred.png, sweep.csv")
    return 0
