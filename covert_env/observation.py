"""Observations of the central unit (Gymnasium) and of each node (PettingZoo).

Both describe the *next* step t+1 from what the CU knows at step t: the power
each node needs for C out-links (from the link thresholds the CU can use),
the forecast UAV positions and the air-ground gains to them, the age of the
forecast, and last step's outcome. Positions are relative to the cluster
centre, so a policy does not depend on where the network is.

Everything that does not depend on the powers is converted once per sensing
window (:class:`covert_env.simulator.Window`), so a step only slices.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from .actions import power_to_action
from .config import ScenarioConfig
from .simulator import CovertSimulator, Window

DBM_LOW, DBM_HIGH = -120.0, 60.0  # clip range for powers in dBm
GAIN_DB_LOW = -200.0
RATIO_LOG_LOW, RATIO_LOG_HIGH = -6.0, 6.0  # log10 of rx_ratio, clipped


def to_dbm(power_w: np.ndarray) -> np.ndarray:
    """W -> dBm as float32 (the observations' precision), clipped to [DBM_LOW, DBM_HIGH]."""
    with np.errstate(divide="ignore"):
        dbm = np.log10(np.asarray(power_w, dtype=np.float32))
    dbm *= np.float32(10.0)
    dbm += np.float32(30.0)
    return np.clip(dbm, DBM_LOW, DBM_HIGH, out=dbm)


def to_db(gain: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.clip(10.0 * np.log10(gain), GAIN_DB_LOW, 0.0)


def log_ratio(rx_ratio: float) -> float:
    if rx_ratio <= 0.0:
        return RATIO_LOG_LOW
    return min(max(math.log10(rx_ratio), RATIO_LOG_LOW), RATIO_LOG_HIGH)


def relative(sim: CovertSimulator, positions: np.ndarray) -> np.ndarray:
    """Positions relative to the cluster centre (x, y only), clipped to +- 2 area_m."""
    rel = positions.copy()
    rel[..., :2] -= sim.centre_xy
    span = 2.0 * sim.config.area_m
    return np.clip(rel, -span, span)


#: relative headroom on the required power in ``required_action``: float32 rounding of
#: the action moves the power by at most ~4e-7, so the action always gives C links
REQUIRED_HEADROOM = 1e-5


def required_action(window: Window, config: ScenarioConfig) -> np.ndarray:
    """The action that gives each node C out-links (capped at Pmax)."""
    power = np.minimum(window.required_power * (1.0 + REQUIRED_HEADROOM), config.ground.max_power_w)
    return power_to_action(power, config)


# ----------------------------------------------------------------- central unit

def central_space(config: ScenarioConfig) -> spaces.Dict:
    """Observation space of the central unit. See :class:`covert_env.gym_env.CovertCommEnv`."""
    N, L = config.ground.num_nodes, config.uav.num_uavs
    span = 2.0 * config.area_m
    f32 = np.float32
    return spaces.Dict(
        {
            "required_power_dbm": spaces.Box(DBM_LOW, DBM_HIGH, (N,), f32),
            "required_action": spaces.Box(-1.0, 1.0, (N,), f32),
            "link_threshold_dbm": spaces.Box(DBM_LOW, DBM_HIGH, (N, N), f32),
            "node_xy": spaces.Box(-span, span, (N, 2), f32),
            "uav_forecast": spaces.Box(-span, span, (L, 3), f32),
            "uav_gain_db": spaces.Box(GAIN_DB_LOW, 0.0, (L, N), f32),
            "forecast_age": spaces.Box(0.0, 1.0, (1,), f32),
            "last_rx_ratio_log10": spaces.Box(RATIO_LOG_LOW, RATIO_LOG_HIGH, (1,), f32),
        }
    )


def central_blocks(sim: CovertSimulator) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The central observation's power-independent keys for every step of the
    current window, (S, ...) float32 each, and the node positions (N, 2)."""
    w = sim.window
    S = len(w.required_power)
    f32 = np.float32
    blocks = {
        "required_power_dbm": to_dbm(w.required_power).astype(f32),
        "required_action": required_action(w, sim.config).astype(f32),
        "link_threshold_dbm": to_dbm(w.known_threshold).astype(f32),
        "uav_forecast": relative(sim, w.forecast).astype(f32),
        "uav_gain_db": to_db(w.forecast_gain).astype(f32),
        "forecast_age": (np.arange(S, dtype=f32) / S)[:, None],
    }
    return blocks, (sim.node_positions[:, :2] - sim.centre_xy).astype(f32)


class CentralObserver:
    """Builds the central unit's observation; converts each window once."""

    def __init__(self, config: ScenarioConfig):
        self.config = config
        self._window: Window | None = None

    def _convert(self, sim: CovertSimulator) -> None:
        self._window = sim.window
        self._blocks, self._node_xy = central_blocks(sim)

    def observe(self, sim: CovertSimulator) -> dict[str, np.ndarray]:
        if sim.window is not self._window:
            self._convert(sim)
        j = sim.t - sim.sensed_at
        obs = {key: block[j] for key, block in self._blocks.items()}
        obs["node_xy"] = self._node_xy.copy()
        obs["last_rx_ratio_log10"] = np.array([log_ratio(sim.rx_ratio)], dtype=np.float32)
        return obs


# ------------------------------------------------------------------- one node

def node_layout(config: ScenarioConfig) -> dict[str, slice]:
    """Column layout of a node's observation (L UAVs, N nodes); see pettingzoo_env."""
    L, N = config.uav.num_uavs, config.ground.num_nodes
    names = [
        ("required_action", 1), ("required_power_dbm_over_10", 1), ("own_xy_over_cluster_side", 2),
        ("forecast_age", 1), ("last_rx_ratio_log10", 1), ("last_out_links_over_C", 1), ("last_detected", 1),
        ("uav_offset_km", 2 * L), ("uav_margin_db_over_10", L), ("link_threshold_dbm_over_10", N),
    ]
    out, k = {}, 0
    for name, width in names:
        out[name] = slice(k, k + width)
        k += width
    return out


def node_observation_size(config: ScenarioConfig) -> int:
    return 8 + 3 * config.uav.num_uavs + config.ground.num_nodes


def node_space(config: ScenarioConfig) -> spaces.Box:
    """Observation space of one node. See :mod:`covert_env.pettingzoo_env` for the layout."""
    return spaces.Box(-np.inf, np.inf, (node_observation_size(config),), np.float32)


class NodeObserver:
    """Builds every node's observation row; converts each window once."""

    def __init__(self, config: ScenarioConfig):
        self.config = config
        self._window: Window | None = None

    def _convert(self, sim: CovertSimulator) -> None:
        cfg = self.config
        w = sim.window
        S, N = w.required_power.shape
        L = cfg.uav.num_uavs
        pmax = cfg.ground.max_power_w
        block = np.zeros((S, N, node_observation_size(cfg)), dtype=np.float32)
        block[:, :, 0] = required_action(w, cfg)
        block[:, :, 1] = to_dbm(w.required_power) / 10.0
        block[:, :, 2:4] = (sim.node_positions[:, :2] - sim.centre_xy) / cfg.ground.cluster_side_m
        block[:, :, 4] = (np.arange(S) / S)[:, None]
        rel = w.forecast[:, None, :, :2] - sim.node_positions[None, :, None, :2]  # (S, N, L, 2) m
        block[:, :, 8 : 8 + 2 * L] = (rel / 1000.0).reshape(S, N, 2 * L)
        # power at each forecast UAV if this node alone sent Pmax, dB over P_det
        margin = w.forecast_gain.transpose(0, 2, 1) * (pmax / cfg.detection.detection_threshold_w)
        with np.errstate(divide="ignore"):
            block[:, :, 8 + 2 * L : 8 + 3 * L] = np.clip(10.0 * np.log10(margin), GAIN_DB_LOW, -GAIN_DB_LOW) / 10.0
        block[:, :, 8 + 3 * L :] = to_dbm(w.known_threshold) / 10.0
        self._window = w
        self._block = block

    def observe(self, sim: CovertSimulator) -> np.ndarray:
        """(N, obs_size) float32, a fresh array."""
        if sim.window is not self._window:
            self._convert(sim)
        rows = self._block[sim.t - sim.sensed_at].copy()
        rows[:, 5] = log_ratio(sim.rx_ratio)
        rows[:, 6] = sim.out_links / self.config.ground.required_links
        rows[:, 7] = float(sim.detected)
        return rows
