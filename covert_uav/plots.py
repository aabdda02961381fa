"""The commands' plots: benchmark bars, frontiers and rx_ratio boxes, one episode, Fig. 4.

matplotlib is imported inside each function (Agg backend), so importing this
module costs nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def benchmark_plots(results: list[Any], out_dir: str) -> list[str]:
    """Per task: bars of detection (symlog axis) and node-steps at C links (zoomed) with their
    intervals, the frontiers (:func:`frontier_plot`) and rx_ratio box plots; returns the paths."""
    plt = _pyplot()

    from .tables import core_labels

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    height = sum(max(2.0, 0.28 * len(core_labels(r)) + 1.0) for r in results)
    fig, axes = plt.subplots(len(results), 2, figsize=(13, height), squeeze=False)
    for (ax_d, ax_l), result in zip(axes, results):
        labels = core_labels(result)
        y = np.arange(len(labels))
        for ax, metric, title in ((ax_d, "detection_rate", "steps detected %"),
                                  (ax_l, "link_satisfaction", "node-steps at C links %")):
            est = [result.estimate(l, metric) for l in labels]
            value = np.array([100 * e.value for e in est])
            err = np.array([[100 * (e.value - e.low) for e in est], [100 * (e.high - e.value) for e in est]])
            ax.barh(y, value, xerr=err, color=["tab:green" if result.rows[l].role == "bound" else "tab:blue"
                                               for l in labels], capsize=2)
            ax.set_yticks(y, labels if ax is ax_d else [""] * len(labels), fontsize=7)
            ax.invert_yaxis()
            ax.set_title(f"{result.task.name}: {title} (bars: 95% intervals)", fontsize=9)
            ax.grid(axis="x", alpha=0.3)
        ax_d.set_xscale("symlog", linthresh=0.1)
        ax_d.set_xlim(0, 100)
        low = min(100 * result.estimate(l, "link_satisfaction").low for l in labels)
        ax_l.set_xlim(max(0.0, 5 * np.floor(low / 5) - 5), 100)
    fig.tight_layout()
    path = out / "benchmark_bars.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(str(path))
    if any(r.forecasters() for r in results):
        paths.append(frontier_plot(results, out / "frontiers.png"))

    fig, axes = plt.subplots(len(results), 1, figsize=(12, 3.8 * len(results)), squeeze=False)
    for ax, result in zip(axes[:, 0], results):
        labels = [l for l in core_labels(result) if result.rows[l].evaluation.records.rx_ratio.max() > 0]
        data = [np.maximum(result.rows[l].evaluation.records.rx_ratio, 1e-6) for l in labels]
        if data:
            ax.boxplot(data, whis=(5, 95), showfliers=False)
            ax.set_xticks(np.arange(1, len(labels) + 1), labels, rotation=30, ha="right", fontsize=7)
        ax.axhline(1.0, color="k", ls="--", lw=1, label="P_det")
        ax.set_yscale("log")
        ax.set_ylabel("max_l R_l / P_det")
        ax.set_title(f"{result.task.name}: rx_ratio per step (box 25-75%, whiskers 5-95%)", fontsize=9)
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    fig.tight_layout()
    path = out / "rx_ratio.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(str(path))
    return paths


def frontier_plot(results: list[Any], path: str | Path) -> str:
    """One panel per task: each forecaster's covert_first frontier, detection (symlog, %) against
    node-steps at C links (%), with 95% intervals; the bound, the baseline and 1% detection marked."""
    plt = _pyplot()

    from .suite import BASELINE, BOUND

    results = [r for r in results if r.forecasters()]
    fig, axes = plt.subplots(1, len(results), figsize=(5.2 * len(results), 4.4), squeeze=False)
    for ax, result in zip(axes[0], results):
        for k, f in enumerate(result.forecasters()):
            points = [p for p in result.curve(f).points if p.label != "silence"]
            d = np.array([100 * p.detection.value for p in points])
            l = np.array([100 * p.links.value for p in points])
            xerr = np.array([[100 * (p.detection.value - p.detection.low) for p in points],
                             [100 * (p.detection.high - p.detection.value) for p in points]])
            yerr = np.array([[100 * (p.links.value - p.links.low) for p in points],
                             [100 * (p.links.high - p.links.value) for p in points]])
            vop = result.value_of_prediction(f)
            tag = "" if vop is None or vop.value is None else f" (value {vop.value:.2f})"
            ax.errorbar(d, l, xerr=xerr, yerr=yerr, marker="o", ms=4, lw=1.2, capsize=2, color=f"C{k}", label=f + tag)
        for label, marker, name in ((BOUND, "*", "bound: oracle, no margin"), (BASELINE, "s", "baseline: last_seen, speed margin")):
            if label in result.rows:
                e_d, e_l = result.estimate(label, "detection_rate"), result.estimate(label, "link_satisfaction")
                ax.plot(100 * e_d.value, 100 * e_l.value, marker, ms=12 if marker == "*" else 8, color="k",
                        mfc="gold" if marker == "*" else "none", label=name, zorder=5)
        ax.axvline(1.0, color="tab:red", ls=":", lw=1, label="1% detected")
        ax.set_xscale("symlog", linthresh=0.1)
        ax.set_xlim(-0.01, 100)
        ax.set_xlabel("steps detected % (symlog)")
        ax.set_ylabel("node-steps at C links %")
        ax.set_title(f"{result.task.name}: covert_first over its margin", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def smooth(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average over ``window`` steps (shorter at the start)."""
    c = np.cumsum(np.asarray(x, dtype=float))
    lagged = np.concatenate([np.zeros(min(window, len(c))), c[:-window]]) if len(c) > window else np.zeros(len(c))
    return (c - lagged) / np.minimum(np.arange(1, len(c) + 1), window)


def episode_plot(env: Any, records: Any, path: Path, title: str = "") -> Path:
    """Received power at the UAVs, links and detection over time, and the scene, for one
    episode's :class:`~covert_uav.evaluation.StepRecords` (kept with ``received_power``
    and ``uav_positions``)."""
    plt = _pyplot()

    from covert_env.render import draw_scene

    cfg = env.config
    t = np.arange(1, len(records.rx_ratio) + 1) * cfg.dt_s
    fig = plt.figure(figsize=(13, 4.5))
    ax1 = fig.add_subplot(1, 3, 1)
    rx = records.extra["received_power"] / cfg.detection.detection_threshold_w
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
    ax2.plot(t, smooth(records.link_satisfaction, window), lw=1, label="nodes with >= C links")
    ax2.plot(t, smooth(records.connected, window), lw=1, label="network connected (two-way)")
    ax2.plot(t, smooth(records.detected, window), lw=1, color="tab:red", label="detected")
    ax2.set_ylim(-0.05, 1.05)
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("fraction of steps (trailing 1 s average)")
    ax2.set_title("links and detection", fontsize=9)
    ax2.legend(fontsize=7)
    ax3 = fig.add_subplot(1, 3, 3)
    draw_scene(ax3, env.sim, history=records.extra["uav_positions"][-200:])
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig4_plot(path: Path, windows: dict, name: str, predictor: Any, P: int = 80) -> None:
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
