"""Learning curves of the shipped RL policies from their training logs.

Each ``baselines/models/ppo_*.csv`` is the log ``covert-uav train-rl --algo gate``
wrote (one row per rollout: the env's shared reward, detection rate and link
satisfaction of the stochastic training policy). Plots the three against env
steps, a running mean over ``--window`` rollouts, one line per policy.

Each ``baselines/models/rl_power*.csv`` is the log of ``train-rl --algo ppo``
(one row per episode; the deterministic policy on held-out seeds every few
episodes): its detection rate and link satisfaction against env steps and
against training CPU time (a policy trained on from another with ``--init-from``: the
start's curve from its metadata, then this run's), with the closed form's and ``covert_first``'s
levels (``--references``, a JSON written by ``benchmarks/rl_results.py``) as
horizontal lines, in a second figure (``--power-out``).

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
    power_out: str = "docs/figures/rl_power_learning_curves.png"
    references: str = "docs/results/rl_results.json"


def read_log(path: Path) -> dict[str, np.ndarray]:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"training log {str(path)!r} has no rows")
    # a power policy's log evaluates every few episodes: the other rows leave those cells empty (NaN here)
    return {k: np.array([float(r[k]) if r[k] not in ('', None) else np.nan for r in rows]) for k in rows[0]}


def running_mean(x: np.ndarray, window: int) -> np.ndarray:
    c = np.cumsum(np.insert(x, 0, 0.0))
    k = np.minimum(np.arange(1, len(x) + 1), window)
    return (c[1:] - c[np.arange(1, len(x) + 1) - k]) / k


def main(args: Args) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    power = sorted(Path(args.models).glob("rl_power*.csv"))
    if power:
        power_curves(power, args)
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


def power_curves(logs: list[Path], args: Args) -> None:
    """Held-out detection rate and link satisfaction of each power policy's log against env steps
    and against CPU time, with the references' levels per preset."""
    import json

    import matplotlib.pyplot as plt

    refs = {}
    if args.references and Path(args.references).is_file():
        for r in json.loads(Path(args.references).read_text()).get("rows", []):
            if r["controller"] in ("covert_first", "per_node"):
                refs[(r["preset"], r["controller"])] = r
    fig, axes = plt.subplots(2, 2, figsize=(12, 7.5))
    colours = plt.get_cmap("tab10").colors
    for i, path in enumerate(logs):
        log = read_log(path)
        meta = json.loads(path.with_suffix(".json").read_text()) if path.with_suffix(".json").is_file() else {}
        preset = meta.get("preset", "")
        start = meta.get("start")
        if start:  # trained on from another policy (--init-from): its held-out curve first, this run's after it
            keys = ("env_steps", "cpu_s", "eval_detection_rate", "eval_link_satisfaction")
            first = {k: np.array([r[k] for r in start["curve"]]) for k in keys}
            total = {"env_steps": start["total_env_steps"], "cpu_s": start["total_cpu_s"]}  # where this run began
            log = {k: np.concatenate([first[k] + (total[k] - start[k] if k in total else 0.0),
                                      log[k] + total.get(k, 0.0)]) for k in keys}
        keep = np.isfinite(log["eval_detection_rate"])
        style = {"color": colours[i % 10], "lw": 1.4, "ls": "-" if "shared" not in path.stem else "--"}
        for col, key in enumerate(("eval_detection_rate", "eval_link_satisfaction")):
            axes[0, col].plot(log["env_steps"][keep] / 1e6, 100 * log[key][keep], label=path.stem, **style)
            axes[1, col].plot(log["cpu_s"][keep] / 60, 100 * log[key][keep], label=path.stem, **style)
            metric = key.replace("eval_", "")
            for name, ls in (("covert_first", ":"), ("per_node", "-.")):
                if (preset, name) in refs:
                    for row in (0, 1):
                        axes[row, col].axhline(100 * refs[(preset, name)][metric], color=style["color"], ls=ls, lw=0.8)
    for row, xlabel in ((0, "env steps (millions)"), (1, "training CPU time (minutes, one core)")):
        for col, title in ((0, "steps detected (%)"), (1, "node-steps at C links (%)")):
            ax = axes[row, col]
            ax.set_xlabel(xlabel)
            ax.set_title(title)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("rl_power / rl_power_shared: deterministic policy on held-out seeds during training "
                 "(dotted: covert_first+gkae, dash-dot: per_node, on the benchmark's seeds)", fontsize=9)
    fig.tight_layout()
    Path(args.power_out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.power_out, dpi=110)
    print(f"wrote {args.power_out} from {len(logs)} logs")


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for name, default in Args().__dict__.items():
        p.add_argument("--" + name.replace("_", "-"), type=type(default), default=default)
    main(Args(**vars(p.parse_args())))
