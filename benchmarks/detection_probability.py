"""The radiometer warden's detection probability over an episode, for a few controllers.

    python benchmarks/detection_probability.py                 # hard_flocking, 800 steps, seed 0
    python benchmarks/detection_probability.py --steps 200 --seeds 0 1 --covertness network

Every run uses ``detector="radiometer"`` (docs/model.md section 4): at each step
the network's detection probability is ``1 - prod_l (1 - p_l)`` with
``p_l = min(1, ln(1 + R_l / a) / (2 ln rho))``, the info key
``detection_probability``. The covertness-first controller plans on the
boundary p_l <= epsilon, so its mean probability hardly depends on the
forecast; what the forecast changes is how often and by how much the true
probability exceeds epsilon. Printed per controller, pooled over the seeds:
``detection_probability_mean``, ``covertness_violation_rate`` (share of steps
with network probability > epsilon) and ``excess_detection_probability``
(mean of max(0, P - epsilon)), as :func:`covert_uav.evaluation.run_episodes`
defines them. Each controller runs twice: holding every UAV's probability at
epsilon (``covertness="per_uav"``, the default) and holding the network's
(``"network"``). The figure has one panel per option and shows the first
seed, one line per controller (a 1 s moving average), with epsilon dashed.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: (label, controller, predictor, controller options)
RUNS: tuple[tuple[str, str, str, dict], ...] = (
    ("covert_first + oracle", "covert_first", "oracle", {}),
    ("covert_first + gkae", "covert_first", "gkae", {}),
    ("covert_first + last_seen", "covert_first", "last_seen", {}),
    ("covert_first + constant_velocity", "covert_first", "constant_velocity", {}),
    ("per_node + oracle", "per_node", "oracle", {}),
)


@dataclass(frozen=True)
class Args:
    preset: str = "hard_flocking"
    steps: int = 800
    seeds: tuple[int, ...] = (0,)
    covertness: tuple[str, ...] = ("per_uav", "network")  # what the controllers hold at epsilon
    out: str = "docs/figures/detection_probability.png"
    json_out: str | None = None
    runs: tuple = field(default=RUNS)


def run(controller_name: str, predictor: str, options: dict, args: Args,
        covertness: str) -> tuple[dict[str, float], list[np.ndarray]]:
    """The metrics (covert_uav.evaluation) pooled over the seeds, and the network's detection
    probability at every step of each episode."""
    import baselines
    from covert_env import make_config
    from covert_uav.evaluation import run_episodes

    config = make_config(args.preset, detector="radiometer")
    controller = baselines.get(controller_name, config, covertness=covertness, **options)
    result = run_episodes(controller, config, list(args.seeds), args.steps, predictor=predictor)
    records = result.records
    traces = [records.detection_probability[records.episode == k] for k in range(len(args.seeds))]
    return result.metrics.as_dict(), traces


def main(args: Args) -> dict[str, dict[str, dict[str, float]]]:
    """{covertness: {label: metrics}}, pooled over the seeds; prints a table, writes the figure."""
    from covert_env import make_config

    epsilon = make_config(args.preset).detection.covertness_epsilon
    summary: dict[str, dict[str, dict[str, float]]] = {}
    traces: dict[str, dict[str, list[np.ndarray]]] = {}
    print(f"{args.preset}, radiometer, epsilon = {epsilon}, {args.steps} steps x seeds {list(args.seeds)}")
    print(f"{'controller + forecast':36s} {'covertness':>10s} {'mean P':>8s} {'P > eps':>8s} {'excess':>8s}")
    for mode in args.covertness:
        summary[mode], traces[mode] = {}, {}
        for label, controller, predictor, options in args.runs:
            summary[mode][label], traces[mode][label] = run(controller, predictor, options, args, mode)
            row = summary[mode][label]
            print(f"{label:36s} {mode:>10s} {row['detection_probability_mean']:8.3f} "
                  f"{row['covertness_violation_rate']:8.1%} {row['excess_detection_probability']:8.4f}")
    if args.json_out:
        Path(args.json_out).write_text(json.dumps({"args": {k: v for k, v in vars(args).items() if k != "runs"},
                                                   "rows": summary}, indent=2))
    if args.out:
        plot(traces, epsilon, args)
    return summary


def plot(traces: dict[str, dict[str, list[np.ndarray]]], epsilon: float, args: Args) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from covert_env import make_config

    dt = make_config(args.preset).dt_s
    window = max(1, int(round(1.0 / dt)))
    fig, axes = plt.subplots(len(traces), 1, figsize=(8, 3.2 * len(traces)), sharex=True, sharey=True, squeeze=False)
    for ax, (mode, by_label) in zip(axes[:, 0], traces.items()):
        for label, runs in by_label.items():
            smooth = np.convolve(runs[0], np.ones(window) / window, mode="valid")
            ax.plot((np.arange(len(smooth)) + window) * dt, smooth, lw=1.2, label=label)
        ax.axhline(epsilon, color="k", ls="--", lw=1, label=f"epsilon = {epsilon}")
        ax.set_ylabel("P(network detected)\n(1 s mean)")
        ax.set_title(f"covertness={mode!r}", fontsize=10)
        ax.set_ylim(bottom=0.0)
    axes[0, 0].legend(fontsize=7, ncol=2)
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(f"Radiometer warden, {args.preset}, seed {args.seeds[0]}", fontsize=11)
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    plt.close(fig)
    print(f"wrote {args.out}")


def parse(argv=None) -> Args:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default=Args.preset)
    parser.add_argument("--steps", type=int, default=Args.steps)
    parser.add_argument("--seeds", type=int, nargs="+", default=list(Args.seeds))
    parser.add_argument("--covertness", choices=("per_uav", "network"), nargs="+", default=list(Args.covertness))
    parser.add_argument("--out", default=Args.out, help="figure path ('' for none)")
    parser.add_argument("--json", dest="json_out", default=None, help="write the summary as JSON here")
    ns = parser.parse_args(argv)
    return Args(preset=ns.preset, steps=ns.steps, seeds=tuple(ns.seeds), covertness=tuple(ns.covertness),
                out=ns.out, json_out=ns.json_out)


if __name__ == "__main__":
    main(parse())
