"""The covert-communication simulator: UAV swarm, ground channel, detection
and the central unit's sensing, in plain numpy with no RL API.

Timeline. At step t the central unit (CU) knows the ground positions, the
fading that step t+1 will apply (drawn in advance; hidden with
``fading_known=False``) and a forecast of the UAV positions at t+1. It picks
the transmit powers; :meth:`CovertSimulator.step` applies them at t+1 with the
true UAV positions and fading, and records the metrics of the info contract.

Sensing (DESIGN.md section 5): at t = 0 and every ``sensing_interval`` steps
the CU receives each UAV's last ``track_length`` true positions and asks its
predictor for ``prediction_horizon`` steps; until the next sensing instant it
acts on that forecast. The ``"oracle"`` predictor gives the true future. The
swarm is rolled out ahead of time with its own generator, so UAV motion is the
same for a given seed whatever the predictor or the powers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from . import channel
from .config import ScenarioConfig
from .mobility import UAVSwarm

ORACLE = "oracle"


def resolve_predictor(predictor: Any) -> Any:
    """``"oracle"`` stays a string; any other name goes through :func:`predictors.get`."""
    if predictor == ORACLE:
        return ORACLE
    import predictors

    if isinstance(predictor, str):
        return predictors.get(predictor)
    if not callable(getattr(predictor, "predict", None)):
        raise ValueError(
            f"predictor must be 'oracle', a name in {predictors.available()} or an object with "
            f"predict(track, horizon), got {predictor!r}"
        )
    return predictor


@dataclass(frozen=True)
class Window:
    """Everything about steps ``start+1 .. start+S`` that does not depend on the
    powers, computed at the sensing instant ``start`` in one vectorised pass
    (S = sensing_interval). Row j is step start + j + 1."""

    start: int
    uav_positions: np.ndarray  # (S, L, 3) m, true
    forecast: np.ndarray  # (S, L, 3) m, the CU's forecast
    threshold: np.ndarray  # (S, N, N) W, true link thresholds (with that step's fading)
    known_threshold: np.ndarray  # (S, N, N) W, what the CU can use (true, or an outage target)
    required_power: np.ndarray  # (S, N) W, tau_i(C) from known_threshold
    gain: np.ndarray  # (S, L, N) true air-ground gains
    forecast_gain: np.ndarray  # (S, L, N) gains to the forecast positions


class CovertSimulator:
    """One scenario: call :meth:`reset` with a generator, then :meth:`step` with powers (W)."""

    def __init__(self, config: ScenarioConfig, predictor: Any = "constant_velocity"):
        self.config = config
        self.predictor = resolve_predictor(predictor)
        self.t = 0
        self._ready = False
        self._required_links = config.ground.required_links

    # ------------------------------------------------------------------ reset
    def reset(self, rng: np.random.Generator) -> None:
        cfg = self.config
        self.rng = rng
        self.node_positions = channel.place_nodes(cfg, rng)
        self.centre_xy = np.full(2, cfg.area_m / 2.0)
        distance = channel.pairwise_distance(self.node_positions)
        self._mean_threshold = channel.mean_link_threshold(cfg, distance)
        # Threshold a controller sees when fading is hidden: an outage target on Rayleigh links.
        self._outage_threshold = self._mean_threshold / -np.log1p(-cfg.ground.outage_probability)
        self._swarm = UAVSwarm(cfg, self.centre_xy, rng.spawn(1)[0])
        H = cfg.sensing.track_length
        # Trajectory buffer; row k holds time self._traj_t0 + k. The track at t = 0 needs H-1 steps of history.
        self._traj = np.concatenate([self._swarm.positions[None], self._swarm.rollout(H - 1)])
        self._traj_t0 = -(H - 1)
        self.t = 0
        self._ready = True
        self._sense()
        N = cfg.ground.num_nodes
        self.uav_positions = self._traj[-self._traj_t0]
        self.tx_power = np.zeros(N)
        self.out_links = np.zeros(N, dtype=int)
        self.two_way = np.zeros((N, N), dtype=bool)
        self.out_link_matrix = self.two_way
        self.connected = False
        self.num_satisfied = 0
        self.received_power = np.zeros(cfg.uav.num_uavs)
        self.rx_ratio = 0.0
        self.detected = False
        self.uav_detection_probability = np.zeros(cfg.uav.num_uavs)

    # ------------------------------------------------------------------- step
    def step(self, power: np.ndarray) -> None:
        """Apply transmit powers (N,) W at the next time step."""
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        w, j = self.window, self.t - self.sensed_at
        self.uav_positions = w.uav_positions[j]
        self.tx_power = power
        reach = power[:, None] >= w.threshold[j]
        self.out_link_matrix = reach
        self.out_links = reach.sum(axis=1)
        self.num_satisfied = int(np.count_nonzero(self.out_links >= self._required_links))
        self.two_way = reach & reach.T
        self.connected = channel.is_connected(self.two_way)
        self.received_power, rx_ratio, detected = channel.detection(self.config, w.gain[j], power)
        self.rx_ratio, self.detected = float(rx_ratio), bool(detected)
        if self.config.detection.detector == "aggregate":
            self.uav_detection_probability = (self.received_power > self.config.detection.detection_threshold_w).astype(float)
        else:
            self.uav_detection_probability = ((w.gain[j] * power[None, :]).max(axis=1) > self.config.detection.detection_threshold_w).astype(float)
        self.advance()

    def advance(self) -> bool:
        """Move the clock one step (the physics is :meth:`step`'s); at a sensing
        instant, sense and compute the next window. Returns whether it sensed."""
        self.t += 1
        if self.t - self.sensed_at >= self.config.sensing.sensing_interval:
            self._sense()
            return True
        return False

    # ---------------------------------------------------------------- helpers
    def _ensure_trajectory(self, t_end: int) -> None:
        """Roll the swarm ahead so that time ``t_end`` exists; forget what no track needs."""
        missing = t_end - (self._traj_t0 + len(self._traj) - 1)
        if missing <= 0:
            return
        s = self.config.sensing
        keep_from = max(0, self.t - s.track_length - self._traj_t0)
        block = max(missing, s.prediction_horizon + s.sensing_interval)
        self._traj = np.concatenate([self._traj[keep_from:], self._swarm.rollout(block)])
        self._traj_t0 += keep_from

    def _sense(self) -> None:
        """A sensing instant: the CU receives tracks and forecasts the next p steps;
        the window of the next S steps is computed."""
        cfg = self.config
        s = cfg.sensing
        S = s.sensing_interval
        self.sensed_at = self.t
        self._ensure_trajectory(self.t + s.prediction_horizon)
        k = self.t - self._traj_t0
        self.track = self._traj[k - s.track_length + 1 : k + 1].copy()
        if self.predictor == ORACLE:
            self.forecast = self._traj[k + 1 : k + 1 + s.prediction_horizon].copy()
        else:
            self.forecast = np.asarray(self.predictor.predict(self.track, s.prediction_horizon), dtype=float)
        N = cfg.ground.num_nodes
        threshold = self._mean_threshold / channel.draw_fading(cfg, N, S, self.rng)
        if cfg.ground.fading_known or cfg.ground.fading == "none":
            known = threshold
        else:
            known = np.broadcast_to(self._outage_threshold, threshold.shape)
        C = cfg.ground.required_links
        true_positions = self._traj[k + 1 : k + 1 + S]
        forecast = self.forecast[:S]
        self.window = Window(
            start=self.t,
            uav_positions=true_positions,
            forecast=forecast,
            threshold=threshold,
            known_threshold=known,
            required_power=np.partition(known, C - 1, axis=2)[:, :, C - 1],
            gain=channel.air_gain(cfg, true_positions, self.node_positions),
            forecast_gain=channel.air_gain(cfg, forecast, self.node_positions),
        )

    # ------------------------------------------------- what the CU knows now
    @property
    def steps_since_sensing(self) -> int:
        return self.t - self.sensed_at

    @property
    def forecast_next(self) -> np.ndarray:
        """The CU's forecast of the UAV positions at t+1, (L, 3) m."""
        return self.forecast[self.t - self.sensed_at]

    @property
    def known_threshold_next(self) -> np.ndarray:
        """Link thresholds (N, N) W the CU can use for step t+1: the true ones when
        fading is known, the outage-target ones otherwise."""
        return self.window.known_threshold[self.t - self.sensed_at]

    @property
    def required_power_next(self) -> np.ndarray:
        """tau_i(C) (N,) W for step t+1 from the known thresholds."""
        return self.window.required_power[self.t - self.sensed_at]

    @property
    def satisfied(self) -> np.ndarray:
        """Nodes with at least C out-links at the last step, (N,) bool."""
        return self.out_links >= self.config.ground.required_links

    @property
    def num_components(self) -> int:
        """Components of the last step's two-way link graph (computed on demand)."""
        return channel.components(self.two_way)[0]

    def info(self) -> dict[str, Any]:
        """The info contract of both environments (fresh arrays)."""
        return {
            "uav_positions": self.uav_positions.copy(),
            "node_positions": self.node_positions.copy(),
            "tx_power": np.array(self.tx_power, dtype=float),
            "received_power": self.received_power,
            "rx_ratio": self.rx_ratio,
            "detected": self.detected,
            "detection_probability": float(self.uav_detection_probability.max()),
            "uav_detection_probability": self.uav_detection_probability.copy(),
            "out_links": self.out_links,
            "connected": self.connected,
            "link_satisfaction": self.num_satisfied / len(self.out_links),
            "forecast_next": self.forecast_next.copy(),
            "steps_since_sensing": self.t - self.sensed_at,
        }


def shared_reward(sim: CovertSimulator) -> float:
    """RewardConfig's shared reward for the last step."""
    return float(reward(sim.config, sim.num_satisfied, sim.detected, sim.tx_power.sum()))


def reward(config: ScenarioConfig, num_satisfied: Any, detected: Any, total_power_w: Any) -> Any:
    """satisfaction_reward * (fraction of nodes with >= C links) - detection_penalty * detected
    - power_penalty * mean(P) / Pmax; scalars or arrays (one value per environment)."""
    r, g = config.reward, config.ground
    return (
        r.satisfaction_reward * (num_satisfied / g.num_nodes)
        - r.detection_penalty * detected
        - r.power_penalty * total_power_w / (g.num_nodes * g.max_power_w)
    )
