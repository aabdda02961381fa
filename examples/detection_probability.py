"""The radiometer warden's detection probability over an episode, for a few controllers.

    python examples/detection_probability.py                 # hard_flocking, 800 steps
    python examples/detection_probability.py --steps 200 --seeds 0 1

Every run uses ``detector="radiometer"`` (DESIGN.md section 4): at each step
the network's detection probability is ``1 - prod_l (1 - p_l)`` with
``p_l = min(1, ln(1 + R_l / a) / (2 ln rho))``, the info key
``detection_probability``. The covertness-first controller plans on the
boundary p_l <= epsilon, so its mean probability hardly depends on the
forecast; what the forecast changes is how often and by how much the true
probability exceeds epsilon. Printed per controller, pooled over the seeds:
``detection_probability_mean``, ``covertness_violation_rate`` (share of steps
with network probability > epsilon) and ``excess_detection_probability``
(mean of max(0, P - epsilon)). The figure shows the first seed, one line per
controller (a 1 s moving average), with epsilon dashed.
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
    covertness: str = "per_uav"  # or "network": the controllers hold the network's probability at epsilon
    out: str = "docs/figures/detection_probability.png"
    json_out: str | None = None
    runs: tuple = field(default=RUNS)


def episode(controller_name: str, predictor: str, options: dict, args: Args, seed: int) -> np.ndarray:
    """The network's detection probability at every step of one episode, (steps,)."""
    import gymnasium as gym

    import baselines

    env = gym.make("covert_env:CovertComm-v0", preset=args.preset, detector="radiometer",
                   predictor=predictor, max_episode_steps=args.steps)
    config = env.unwrapped.config
    extra = {"covertness": args.covertness} if controller_name in ("covert_first", "two_way") else {}
    controller = baselines.get(controller_name, config, **options, **extra)
    obs, _ = env.reset(seed=seed)
    probability = np.empty(args.steps)
    for t in range(args.steps):
        action, _ = controller.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        probability[t] = info["detection_probability"]
        if terminated or truncated:
            break
    env.close()
    return probability[: t + 1]


def summarise(probability: np.ndarray, epsilon: float) -> dict[str, float]:
    return {
        "detection_probability_mean": float(probability.mean()),
        "covertness_violation_rate": float((probability > epsilon).mean()),
        "excess_detection_probability": float(np.maximum(probability - epsilon, 0.0).mean()),
    }


def main(args: Args) -> dict[str, dict[str, float]]:
    from covert_env import make_config

    epsilon = make_config(args.preset).detection.covertness_epsilon
    traces: dict[str, list[np.ndarray]] = {}
    for label, controller, predictor, options in args.runs:
        traces[label] = [episode(controller, predictor, options, args, seed) for seed in args.seeds]
    summary = {label: summarise(np.concatenate(runs), epsilon) for label, runs in traces.items()}
    print(f"{args.preset}, radiometer, epsilon = {epsilon}, covertness = {args.covertness}, "
          f"{args.steps} steps x seeds {list(args.seeds)}")
    print(f"{'controller + forecast':36s} {'mean P':>8s} {'P > eps':>8s} {'excess':>8s}")
    for label, row in summary.items():
        print(f"{label:36s} {row['detection_probability_mean']:8.3f} {row['covertness_violation_rate']:8.1%} "
              f"{row['excess_detection_probability']:8.4f}")
    if args.json_out:
        Path(args.json_out).write_text(json.dumps({"args": {k: v for k, v in vars(args).items() if k != "runs"},
                                                   "rows": summary}, indent=2))
    if args.out:
        plot(traces, epsilon, args)
    return summary


def plot(traces: dict[str, list[np.ndarray]], epsilon: float, args: Args) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from covert_env import make_config

    dt = make_config(args.preset).dt_s
    window = max(1, int(round(1.0 / dt)))
    fig, ax = plt.subplots(figsize=(8, 4))
    for label, runs in traces.items():
        p = runs[0]
        smooth = np.convolve(p, np.ones(window) / window, mode="valid")
        ax.plot((np.arange(len(smooth)) + window) * dt, smooth, lw=1.2, label=label)
    ax.axhline(epsilon, color="k", ls="--", lw=1, label=f"epsilon = {epsilon}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("network detection probability (1 s mean)")
    ax.set_title(f"Radiometer warden, {args.preset}, seed {args.seeds[0]}, covertness={args.covertness}")
    ax.set_ylim(bottom=0.0)
    ax.legend(fontsize=8)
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
    parser.add_argument("--covertness", choices=("per_uav", "network"), default=Args.covertness)
    parser.add_argument("--out", default=Args.out, help="figure path ('' for none)")
    parser.add_argument("--json", dest="json_out", default=None, help="write the summary as JSON here")
    ns = parser.parse_args(argv)
    return Args(preset=ns.preset, steps=ns.steps, seeds=tuple(ns.seeds), covertness=ns.covertness,
                out=ns.out, json_out=ns.json_out)


if __name__ == "__main__":
    main(parse())
