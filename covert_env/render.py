"""Matplotlib rendering of the ground network, its links and the UAVs, and the
render()/close() methods both environments share.

matplotlib is imported only when an environment first renders. ``rgb_array`` draws off-screen
(Agg); ``human`` opens a window when the backend is interactive.
"""

from __future__ import annotations

import numpy as np
from gymnasium import logger

from .config import ScenarioConfig


def _pyplot(human: bool):
    try:
        import matplotlib

        if not human:
            matplotlib.use("Agg", force=False) if matplotlib.get_backend() == "" else None
        import matplotlib.pyplot as plt
    except ImportError as err:  # pragma: no cover - matplotlib is a dependency
        raise ImportError("rendering needs matplotlib: pip install matplotlib") from err
    return plt


def draw_scene(ax, sim, history: np.ndarray | None = None, b: int = 0) -> None:
    """Draw one step of sub-env ``b`` of ``sim`` on a matplotlib axis: nodes coloured by
    whether they have C out-links, two-way links (blue) and one-way links (grey), UAVs (red
    when the network is detected) with their recent true path, and the CU's forecast (dashed)."""
    cfg = sim.config
    c = sim.centre_xy
    nodes = sim.node_positions[b, :, :2] - c
    from matplotlib.collections import LineCollection

    reach, two_way = sim.out_link_matrix[b], sim.two_way[b]
    detected = bool(sim.detected[b])
    one_way = (reach | reach.T) & ~two_way
    for matrix, style in ((one_way, dict(colors="0.75", linewidths=0.4)), (two_way, dict(colors="tab:blue", linewidths=0.7))):
        i, j = np.nonzero(np.triu(matrix, 1))
        if len(i):
            ax.add_collection(LineCollection(np.stack([nodes[i], nodes[j]], axis=1), **style))
    sat = sim.satisfied[b]
    ax.scatter(nodes[sat, 0], nodes[sat, 1], s=18, c="tab:blue", zorder=3, label="node, >= C links")
    ax.scatter(nodes[~sat, 0], nodes[~sat, 1], s=18, c="tab:orange", zorder=3, label="node, < C links")
    uav = sim.uav_positions[b, :, :2] - c
    colour = "tab:red" if detected else "tab:green"
    if history is not None and len(history) > 1:
        for l in range(uav.shape[0]):
            ax.plot(history[:, l, 0] - c[0], history[:, l, 1] - c[1], color="0.6", lw=0.8)
    forecast = sim.window.forecast[b, sim.steps_since_sensing :, :, :2] - c
    for l in range(uav.shape[0]):
        ax.plot(forecast[:, l, 0], forecast[:, l, 1], ls="--", color="tab:purple", lw=0.8)
    ax.scatter(uav[:, 0], uav[:, 1], marker="^", s=70, c=colour, zorder=4,
               label="UAV (detected)" if detected else "UAV (not detected)")
    half = max(cfg.uav.surveillance_zone_m, cfg.ground.cluster_side_m) * 0.75
    ax.set_xlim(-half, half)
    ax.set_ylim(-half, half)
    ax.set_aspect("equal")
    ax.set_xlabel("x - centre (m)")
    ax.set_ylabel("y - centre (m)")
    ax.set_title(
        f"t = {sim.t * cfg.dt_s:.1f} s   rx/P_det = {sim.rx_ratio[b]:.2f}   "
        f"{'DETECTED' if detected else 'covert'}   "
        f"{'connected' if sim.connected[b] else f'{sim.num_components(b)} components'}",
        color=colour, fontsize=9,
    )
    ax.legend(loc="lower left", fontsize=7)


class Renderer:
    """Keeps one figure and a short history of UAV positions for the tracks."""

    def __init__(self, config: ScenarioConfig, mode: str, trail_steps: int = 200):
        self.config = config
        self.mode = mode
        self.trail_steps = trail_steps
        self.plt = _pyplot(mode == "human")
        self.fig, self.ax = self.plt.subplots(figsize=(6, 6), dpi=80)
        self._history: list[np.ndarray] = []
        self._last_t = None

    def draw(self, sim):
        if self._last_t is not None and sim.t < self._last_t:
            self._history = []
        self._last_t = sim.t
        self._history.append(sim.uav_positions[0].copy())
        self._history = self._history[-self.trail_steps :]
        self.ax.clear()
        draw_scene(self.ax, sim, np.array(self._history))
        self.fig.canvas.draw()
        if self.mode == "rgb_array":
            buf = np.asarray(self.fig.canvas.buffer_rgba())
            return buf[:, :, :3].copy()
        if self.plt.isinteractive() or self.plt.get_backend().lower() not in ("agg", "pdf", "svg", "ps", "cairo"):
            self.plt.pause(1.0 / 10)
        return None

    def close(self):
        self.plt.close(self.fig)


class RenderingMixin:
    """Needs ``self.render_mode``, ``self.config``, ``self.sim`` and ``self._renderer = None``;
    draws sub-env 0 (the only one of a single env)."""

    _renderer = None  # also when a constructor failed before setting it (close() runs at deletion)

    def render(self):
        if self.render_mode is None:
            logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self._renderer is None:
            self._renderer = Renderer(self.config, self.render_mode)
        return self._renderer.draw(self.sim)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
