"""The commands' plots: benchmark bars and rx_ratio boxes, one episode, Fig. 4.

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


def benchmark_plots(rows: list[dict[str, Any]], ratios: dict[tuple[str, str], np.ndarray], out_dir: str) -> list[str]:
    """Bar charts (detection, link satisfaction, connectivity per row and preset) and
    rx_ratio box plots; returns the paths written."""
    plt = _pyplot()

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    presets = list(dict.fromkeys(r["preset"] for r in rows))
    labels = list(dict.fromkeys(r["controller"] for r in rows))
    lookup = {(r["controller"], r["preset"]): r for r in rows}
    paths = []

    metrics = (("detection_rate", "detection rate"), ("link_satisfaction", "link satisfaction"),
               ("connected_fraction", "steps connected"))
    # one panel per metric side by side, one horizontal group of bars per row: readable for any row count
    fig, axes = plt.subplots(1, len(metrics), figsize=(15, max(4.0, 0.18 * len(labels) * len(presets) + 1.5)),
                             sharey=True)
    y = np.arange(len(labels))
    height = 0.8 / max(1, len(presets))
    for ax, (key, title) in zip(np.atleast_1d(axes), metrics):
        for k, preset in enumerate(presets):
            values = [lookup[(l, preset)][key] if (l, preset) in lookup else np.nan for l in labels]
            ax.barh(y + (k - (len(presets) - 1) / 2) * height, values, height, label=preset)
        ax.set_title(title)
        ax.set_xlim(0, 1.05)
        ax.grid(axis="x", alpha=0.3)
    first = np.atleast_1d(axes)[0]
    first.set_yticks(y, labels, fontsize=8)
    first.invert_yaxis()
    np.atleast_1d(axes)[-1].legend(title="preset", fontsize=8, loc="lower right")
    fig.tight_layout()
    path = out / "benchmark_bars.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(str(path))

    fig, axes = plt.subplots(len(presets), 1, figsize=(max(8, 0.6 * len(labels)), 3.8 * len(presets)), squeeze=False)
    for ax, preset in zip(axes[:, 0], presets):
        names = [l for l in labels if (l, preset) in ratios and ratios[(l, preset)].max() > 0]
        data = [np.maximum(ratios[(l, preset)], 1e-6) for l in names]
        if data:
            ax.boxplot(data, whis=(5, 95), showfliers=False)
            ax.set_xticks(np.arange(1, len(names) + 1), names, rotation=40, ha="right")
        ax.axhline(1.0, color="k", ls="--", lw=1, label="P_det")
        ax.axhline(0.82, color="gray", ls=":", lw=1, label="0.82 (paper: 18% below)")
        ax.set_yscale("log")
        ax.set_ylabel("max_l R_l / P_det")
        ax.set_title(f"preset {preset}: rx_ratio per step (box 25-75%, whiskers 5-95%)")
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    fig.tight_layout()
    path = out / "rx_ratio.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(str(path))
    return paths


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
