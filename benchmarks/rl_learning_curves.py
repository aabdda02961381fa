"""Learning curves of the shipped RL policies from their training logs.

Each ``baselines/models/ppo_*.csv`` is the log ``covert-uav train-rl`` wrote
(one row per rollout: the env's shared reward, detection rate and link
satisfaction of the stochastic training policy). Plots the three against env
steps, a running mean over ``--window`` rollouts, one line per policy.

    python benchmarks/rl_learning_curves.py --out docs/figures/rl_learning_curves.png
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MODELS = Path(__file__).resolve().parent.parent / "baselines" / "models"


@dataclass(frozen=True)
class Args:
    models: str = str(MODELS)
    out: str = "docs/figures/rl_learning_curves.png"
    window: int = 20


def read_log(path: Path) -> dict[str, np.ndarray]:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"training log {str(path)!r} has no rows")
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def running_mean(x: np.ndarray, window: int) -> np.ndarray:
    c = np.cumsum(np.insert(x, 0, 0.0))
    k = np.minimum(np.arange(1, len(x) + 1), window)
    return (c[1:] - c[np.arange(1, len(x) + 1) - k]) / k


def main(args: Args) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    logs = sorted(Path(args.models).glob("ppo_*.csv"))
    if not logs:
        raise FileNotFoundError(f"no ppo_*.csv training logs in {args.models!r}")
    panels = [("reward", "env reward per step"), ("detection_rate", "detection rate"),
              ("link_satisfaction", "link satisfaction")]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    colours = plt.get_cmap("tab20").colors
    for i, path in enumerate(logs):
        log = read_log(path)
        style = {"color": colours[(2 * i) % 20 + (2 * i) // 20], "lw": 1.2, "ls": "--" if "last_seen" in path.stem else "-"}
        for ax, (key, _) in zip(axes, panels):
            ax.plot(log["env_steps"] / 1e3, running_mean(log[key], args.window), label=path.stem, **style)
    for ax, (key, title) in zip(axes, panels):
        ax.set_xlabel("env steps (thousands)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[1].set_yscale("log")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"training logs, running mean over {args.window} rollouts (stochastic policy)")
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out} from {len(logs)} logs")
    return [p.stem for p in logs]


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for name, default in Args().__dict__.items():
        p.add_argument("--" + name.replace("_", "-"), type=type(default), default=default)
    main(Args(**vars(p.parse_args())))
