"""``covert-uav simulate``: one episode under one controller, a summary table and a plot."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate",
        help="run one episode of a scenario under one controller; print metrics, save a plot",
        description="Run one episode of CovertComm-v0 under one power controller, print the metrics "
        "of DESIGN.md section 7 and save a plot of the received power at the UAVs, the links and the scene.",
    )
    p.add_argument("--preset", default="paper", help="scenario preset (default: paper)")
    p.add_argument("--controller", default="per_node", help="controller name in baselines.available() (default: per_node)")
    p.add_argument("--predictor", default="constant_turn", help="the CU's forecaster: 'oracle' or a name in predictors.available()")
    p.add_argument("--steps", type=int, default=800, help="episode length in steps of 0.1 s (default: 800)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="outputs/simulate", help="folder for the plot and the episode's metrics")
    p.add_argument("--no-plot", action="store_true")
    p.set_defaults(func=run)


def run_episode(env: Any, controller: Any, seed: int, steps: int) -> dict[str, np.ndarray]:
    """Step ``env`` (a CovertCommEnv) for ``steps`` under ``controller``; return per-step traces."""
    obs, info = env.reset(seed=seed)
    keys = ("rx_ratio", "detected", "connected", "link_satisfaction")
    trace: dict[str, list] = {k: [] for k in keys}
    trace.update(mean_power_w=[], received_power=[], decision_s=[], uav_positions=[])
    for _ in range(steps):
        start = time.perf_counter()
        action, _ = controller.predict(obs, deterministic=True)
        trace["decision_s"].append(time.perf_counter() - start)
        obs, _, terminated, truncated, info = env.step(action)
        for k in keys:
            trace[k].append(info[k])
        trace["mean_power_w"].append(float(info["tx_power"].mean()))
        trace["received_power"].append(info["received_power"])
        trace["uav_positions"].append(info["uav_positions"])
        if terminated or truncated:
            break
    return {k: np.asarray(v) for k, v in trace.items()}


def summarise(trace: dict[str, np.ndarray]) -> dict[str, float]:
    return {
        "detection_rate": float(trace["detected"].mean()),
        "rx_ratio_max": float(trace["rx_ratio"].max()),
        "rx_ratio_p95": float(np.percentile(trace["rx_ratio"], 95)),
        "rx_ratio_median": float(np.median(trace["rx_ratio"])),
        "link_satisfaction": float(trace["link_satisfaction"].mean()),
        "connected_fraction": float(trace["connected"].mean()),
        "mean_power_w": float(trace["mean_power_w"].mean()),
        "decision_ms": float(np.median(trace["decision_s"]) * 1e3),
    }


def run(args: argparse.Namespace) -> int:
    import json

    from rich.console import Console
    from rich.table import Table

    import baselines
    import covert_env

    if args.steps < 1:
        raise ValueError(f"--steps must be at least 1, got {args.steps}")
    env = covert_env.CovertCommEnv(preset=args.preset, predictor=args.predictor)
    controller = baselines.get(args.controller, env.config)
    trace = run_episode(env, controller, args.seed, args.steps)
    metrics = summarise(trace)

    table = Table(title=f"{args.controller} with {args.predictor} forecasts, preset {args.preset}, seed {args.seed}, {len(trace['rx_ratio'])} steps")
    table.add_column("metric")
    table.add_column("value", justify="right")
    labels = {
        "detection_rate": "steps detected (fraction)",
        "rx_ratio_max": "max rx_ratio (max_l R_l / P_det)",
        "rx_ratio_p95": "95th percentile rx_ratio",
        "rx_ratio_median": "median rx_ratio",
        "link_satisfaction": "node-steps with >= C links (fraction)",
        "connected_fraction": "steps with a connected network (fraction)",
        "mean_power_w": "mean transmit power (W)",
        "decision_ms": "decision time per step (ms, median)",
    }
    for key, label in labels.items():
        value = metrics[key]
        table.add_row(label, f"{value:.3g}" if key != "mean_power_w" else f"{value:.3e}")
    Console().print(table)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps({"args": vars(args) | {"func": None}, **metrics}, indent=2, default=str))
    if not args.no_plot:
        path = plot_episode(env, trace, out / "episode.png", title=table.title)
        print(f"plot: {path}")
    env.close()
    return 0


def smooth(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average over ``window`` steps (shorter at the start)."""
    c = np.cumsum(np.asarray(x, dtype=float))
    lagged = np.concatenate([np.zeros(min(window, len(c))), c[:-window]]) if len(c) > window else np.zeros(len(c))
    return (c - lagged) / np.minimum(np.arange(1, len(c) + 1), window)


def plot_episode(env: Any, trace: dict[str, np.ndarray], path: Path, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from covert_env.render import draw_scene

    cfg = env.config
    t = np.arange(1, len(trace["rx_ratio"]) + 1) * cfg.dt_s
    fig = plt.figure(figsize=(13, 4.5))
    ax1 = fig.add_subplot(1, 3, 1)
    rx = np.asarray(trace["received_power"]) / cfg.detection.detection_threshold_w
    for l in range(rx.shape[1]):
        ax1.plot(t, rx[:, l], lw=0.8, label=f"UAV {l}")
    ax1.axhline(1.0, color="k", ls="--", lw=1, label="P_det")
    for s in np.arange(cfg.sensing.sensing_interval, len(t) + 1, cfg.sensing.sensing_interval):
        ax1.axvline(s * cfg.dt_s, color="0.85", lw=0.6, zorder=0)
    ax1.set_xlabel("time (s)")
    ax1.set_ylabel("received power / P_det")
    ax1.set_title("received power at the UAVs (grey: sensing instants)", fontsize=9)
    ax1.legend(fontsize=7)
    ax2 = fig.add_subplot(1, 3, 2)
    window = max(1, int(round(1.0 / cfg.dt_s)))
    ax2.plot(t, smooth(trace["link_satisfaction"], window), lw=1, label="nodes with >= C links")
    ax2.plot(t, smooth(trace["connected"], window), lw=1, label="network connected (two-way)")
    ax2.plot(t, smooth(trace["detected"], window), lw=1, color="tab:red", label="detected")
    ax2.set_ylim(-0.05, 1.05)
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("fraction of steps (trailing 1 s average)")
    ax2.set_title("links and detection", fontsize=9)
    ax2.legend(fontsize=7)
    ax3 = fig.add_subplot(1, 3, 3)
    draw_scene(ax3, env.sim, history=np.asarray(trace["uav_positions"])[-200:])
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
