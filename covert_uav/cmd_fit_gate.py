"""``fit-gate``: fit a learned model's correction gate with its network frozen.

Parses arguments, calls :func:`predictors.training.gate_fit.fit_gate_for`, prints the
per-candidate validation table and writes the gated model file (and a JSON report).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

LEARNED = ("gkae", "kae", "gru", "transformer")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("fit-gate", help="fit the correction gate of a learned model (network frozen)",
                              description="Fit a gate g in [0, 1] on each UAV's correction (predictors.learned.gate) "
                                          "on a data set's training split, choose among candidates on its validation "
                                          "split (predictors.training.gate_fit), and write the model with its gate.")
    p.add_argument("--model", choices=LEARNED, required=True, help="the model's kind")
    p.add_argument("--model-file", type=Path, required=True, help="the ungated model file")
    p.add_argument("--dataset", type=Path, required=True, help="the data set it was trained on (make-dataset .npz)")
    p.add_argument("--out", type=Path, required=True, help="the gated model file to write")
    p.add_argument("--pred-steps", type=int, default=80, help="steps of the loss (the model's training pred_steps)")
    p.add_argument("--normaliser", default="member", choices=("member", "member_noise", "step"),
                   help="the trainer's loss normaliser the model was trained with")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--report", type=Path, default=None, help="JSON report of every candidate (None: OUT with .json)")
    since = "a tracked data set made since round 4"
    for flag, text in (("--skip-broad", "fit on the settled instants only: leave out the rows where the tracker's turn "
                                        f"weights were broad (the tracked forecast there is the tracker's own; {since})"),
                       ("--history", f"add candidates that also read the turn history of the last instants ({since})")):
        p.add_argument(flag, action="store_true", help=text)
    p.set_defaults(func=fit_gate_cmd)


def fit_gate_cmd(args: argparse.Namespace) -> int:
    import predictors
    from predictors.learned.fileio import atomic_write
    from predictors.training.gate_fit import fit_gate_for
    from predictors.training.trainer import TrainConfig
    from predictors.training.tracked_data import load_training_data

    model = predictors.get(args.model, path=args.model_file)
    if model.gate is not None:
        raise ValueError(f"--model-file: {args.model_file} already has a gate; fit on the ungated model")
    data = load_training_data(args.dataset)
    if args.pred_steps > data["train"].horizon:
        data = load_training_data(args.dataset, horizon=args.pred_steps)
    config = TrainConfig(pred_steps=args.pred_steps, normaliser=args.normaliser, threads=args.threads)
    gate, report = fit_gate_for(model, data, config, skip_broad=args.skip_broad, history=args.history)
    command = "covert-uav " + shlex.join(getattr(args, "argv", sys.argv[1:]))
    if gate is not None:
        gate = type(gate)(gate.features, gate.mean, gate.scale, gate.layers, {**gate.info, "command": command})
    model.set_gate(gate).save(args.out)
    report_path = args.report or args.out.with_suffix(".json")
    atomic_write(report_path, lambda fh: fh.write(json.dumps({"command": command, **report}, indent=1).encode()))
    members = list(report["ungated"]["rmse_m"])
    rows = [("ungated", report["ungated"]["rmse_m"])] + [
        (f"h{c['candidate']['hidden']} x{c['candidate']['exact_weight']:g}{' +history' if c['candidate'].get('history') else ''}", c["rmse_m"]) for c in report["candidates"]]
    print("validation, step 80: RMSE over constant turn's (where constant turn's is under 1 m: the RMSE in m)")
    print("| candidate | " + " | ".join(members) + " |")
    for name, r in rows:
        print(f"| {name} | " + " | ".join(f"{r[m][0]:.2f} m" if r[m][1] < 1.0 else f"{r[m][0] / r[m][1]:.3f}"
                                           for m in members) + " |")
    print(f"chosen: {report['chosen'] or 'ungated'}; wrote {args.out} and {report_path}")
    return 0
