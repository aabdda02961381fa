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


class CovertSimulator:
    """One scenario: call :meth:`reset` with a generator, then :meth:`step` with powers (W)."""

    def __init__(self, config: ScenarioConfig, predictor: Any = "constant_velocity"):
        self.config = config
        self.predictor = resolve_predictor(predictor)
        self.t = 0
        self._ready = False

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
        self._next_fading()
        self._sense()
        zeros = np.zeros(cfg.ground.num_nodes)
        self._record(zeros, self._threshold_next, measure=False)

    # ------------------------------------------------------------------- step
    def step(self, power: np.ndarray) -> None:
        """Apply transmit powers (N,) W at the next time step."""
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        self.t += 1
        threshold = self._threshold_next
        self._next_fading()
        self._record(power, threshold, measure=True)
        if self.t - self.sensed_at >= self.config.sensing.sensing_interval:
            self._sense()

    # ---------------------------------------------------------------- helpers
    def _positions_at(self, t: int) -> np.ndarray:
        k = t - self._traj_t0
        if k >= len(self._traj):
            self._extend(k - len(self._traj) + 1)
            k = t - self._traj_t0
        return self._traj[k]

    def _extend(self, at_least: int) -> None:
        """Roll the swarm ahead in blocks; forget what no track can need any more."""
        block = max(at_least, self.config.sensing.prediction_horizon + self.config.sensing.sensing_interval)
        keep_from = max(0, self.t - self.config.sensing.track_length - self._traj_t0)
        self._traj = np.concatenate([self._traj[keep_from:], self._swarm.rollout(block)])
        self._traj_t0 += keep_from

    def _next_fading(self) -> None:
        nu = channel.draw_fading(self.config, self.config.ground.num_nodes, self.rng)
        self._threshold_next = self._mean_threshold / nu

    def _sense(self) -> None:
        """A sensing instant: the CU receives tracks and forecasts the next p steps."""
        s = self.config.sensing
        self.sensed_at = self.t
        k = self.t - self._traj_t0
        self._positions_at(self.t + s.prediction_horizon)  # make sure the future exists
        k = self.t - self._traj_t0
        self.track = self._traj[k - s.track_length + 1 : k + 1].copy()
        if self.predictor == ORACLE:
            self.forecast = self._traj[k + 1 : k + 1 + s.prediction_horizon].copy()
        else:
            self.forecast = np.asarray(self.predictor.predict(self.track, s.prediction_horizon), dtype=float)

    def _record(self, power: np.ndarray, threshold: np.ndarray, measure: bool) -> None:
        cfg = self.config
        self.uav_positions = self._positions_at(self.t)
        self.tx_power = power
        reach = power[:, None] >= threshold
        self.out_links = reach.sum(axis=1)
        self.two_way = reach & reach.T
        if measure:
            self.num_components, _ = channel.components(self.two_way)
        else:
            self.num_components = cfg.ground.num_nodes
        gain = channel.air_gain(cfg, self.uav_positions, self.node_positions)
        self.received_power = gain @ power
        p_det = cfg.detection.detection_threshold_w
        self.rx_ratio = float(self.received_power.max() / p_det)
        if cfg.detection.detector == "aggregate":
            self.detected = self.rx_ratio > 1.0
        else:
            self.detected = bool((gain * power).max() > p_det)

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
        if self.config.ground.fading_known or self.config.ground.fading == "none":
            return self._threshold_next
        return self._outage_threshold

    @property
    def satisfied(self) -> np.ndarray:
        """Nodes with at least C out-links at the last step, (N,) bool."""
        return self.out_links >= self.config.ground.required_links

    @property
    def connected(self) -> bool:
        return self.num_components == 1

    def info(self) -> dict[str, Any]:
        """The info contract of both environments (fresh arrays)."""
        return {
            "uav_positions": self.uav_positions.copy(),
            "node_positions": self.node_positions.copy(),
            "tx_power": np.array(self.tx_power, dtype=float),
            "received_power": self.received_power.copy(),
            "rx_ratio": self.rx_ratio,
            "detected": self.detected,
            "out_links": self.out_links.copy(),
            "connected": self.connected,
            "num_components": self.num_components,
            "link_satisfaction": float(self.satisfied.mean()),
            "forecast_next": self.forecast_next.copy(),
            "steps_since_sensing": self.steps_since_sensing,
        }
