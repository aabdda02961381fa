"""The covert-communication simulator: B independent scenarios stepped as one numpy batch.

Batch-first, as VMAS: every state array has the sub-environment index b first,
and a single environment is a batch of one. The Gymnasium env, the PettingZoo
envs and the vector env are thin layers over this one core; nothing here
imports an RL library or a predictor (names are resolved in the env layer).

Timeline. At step t the central unit (CU) knows the ground positions, the
fading that step t+1 will apply (drawn in advance; hidden with
``fading_known=False``) and a forecast of the UAV positions at t+1. It picks
the transmit powers; :meth:`CovertSimulator.step` applies them at t+1 with the
true UAV positions and fading, and records the metrics of the info contract.

Sensing (docs/model.md section 5): at t = 0 and every ``sensing_interval`` steps
the CU receives each UAV's last ``track_length`` positions, ending
``sensing_delay_steps`` steps ago, with Gaussian noise of ``sensing_noise_m``
per coordinate; a UAV is missed with probability ``sensing_dropout`` (never at
the first instant). Its predictor forecasts until the next sensing instant;
the ``"oracle"`` predictor gives the true future. Everything about the next
S = ``sensing_interval`` steps that does not depend on the powers is computed
then, for all B at once (:class:`Window`).

Randomness. Sub-env b draws from its own generator ``rngs[b]`` (node layout,
fading) and from three children spawned from it at reset: the swarm, the
sensing noise and dropouts, and the radiometer's detection draws. So UAV motion
and fading for a seed are the same whatever the predictor, the powers, the
sensing settings and the detector, and sub-env b equals a batch of one reset
with the same generator.

Kernels. The loops over nodes and node pairs run in :mod:`covert_env.kernels`
(``backend="numba"``: compiled; ``"numpy"``: the reference), which give the same
numbers bit for bit; the draws stay here, in numpy. A window's thresholds are built lazily
(:mod:`covert_env.window`): a sensing instant of a large batch builds its first
``window.BLOCK_STEPS`` steps, the step that enters the rest builds the rest, and a reset that
continues a sub-env's generator first draws what its abandoned window had not, so every
stream, and every episode, is the one a build of the whole window at once gives. Nothing
else may draw from ``rngs[b]`` during an episode (it never could without changing the
next window; now it would change the current one from its next block on).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from . import channel, kernels, radiometer
from .config import ScenarioConfig
from .mobility import SwarmBatch
from .window import Window, WindowBuilder

ORACLE = "oracle"

_TINY_W = np.array(1e-300)  # the floor of powers before log10: 0 W is about -2970 dBm


class CovertSimulator:
    """``num_envs`` scenarios of one configuration: :meth:`reset` with one generator per
    sub-env, then :meth:`step` with powers (B, N) W. All sub-envs share the clock.

    ``predictor`` is ``"oracle"`` or an object with ``reset(batch_size)`` and
    ``sense(tracks, horizon, *, visible, elapsed_steps)`` (see :mod:`predictors.base`);
    the environments resolve names. ``backend``: the kernels, ``"numba"`` or ``"numpy"``
    (None: :data:`covert_env.kernels.BACKEND`). ``block_steps``: the window is built lazily in
    two blocks, its first ``block_steps`` steps and the rest (:class:`covert_env.window.WindowBuilder`);
    every choice gives the same numbers."""

    def __init__(self, config: ScenarioConfig, predictor: Any, num_envs: int = 1, backend: str | None = None,
                 block_steps: int | None = None):
        if predictor != ORACLE and not callable(getattr(predictor, "sense", None)):
            raise ValueError(f"predictor must be 'oracle' or have sense(tracks, horizon, ...), got {predictor!r}")
        self.backend = kernels.check_backend(backend)
        self._kernels = kernels.get(self.backend)  # numba compiles (or loads its cache) now, not in the first step
        self.config = config
        self.predictor = predictor
        self.num_envs = int(num_envs)
        self.t = 0
        self._ready = False
        N = config.ground.num_nodes
        self._pair_i, self._pair_j = channel.pair_indices(N)
        self.dense_pair_index = channel.dense_pair_index(N)
        self._dense_flat = self.dense_pair_index.ravel()
        self._radiometer = config.detection.detector == "radiometer"
        self._detector_code = kernels.DETECTOR_CODES[config.detection.detector]
        self._sinks = np.array(config.ground.sink_nodes, dtype=np.int64)
        self._reward_weights = np.array(_reward_weights(config))
        self._unit_gain = config.detection.air_path_loss_exponent == 2.0  # the gains are 1 / d^2, in the kernel
        self._draws: np.ndarray | None = None
        self._windows = WindowBuilder(config, self.num_envs, self._kernels, block_steps)
        self.window: Window | None = None

    # ------------------------------------------------------------------ reset
    def reset(self, rngs: Sequence[np.random.Generator]) -> None:
        """Start every sub-env afresh; ``rngs[b]`` is sub-env b's generator."""
        cfg = self.config
        if len(rngs) != self.num_envs:
            raise ValueError(f"reset needs one generator per sub-env ({self.num_envs}), got {len(rngs)}")
        B, N, L = self.num_envs, cfg.ground.num_nodes, cfg.uav.num_uavs
        s = cfg.sensing
        self._windows.abandon(self.window, rngs)
        self._rngs = list(rngs)
        self.node_positions = np.stack([channel.place_nodes(cfg, rng) for rng in self._rngs])  # (B, N, 3)
        self.centre_xy = np.full(2, cfg.area_m / 2.0)
        children = [rng.spawn(3) for rng in self._rngs]  # as three spawn(1) calls, in this order
        swarm_rngs = [c[0] for c in children]
        self._sensing_rngs = [c[1] for c in children]
        self._detection_rngs = [c[2] for c in children]
        diff = self.node_positions[:, self._pair_i] - self.node_positions[:, self._pair_j]
        distance = np.sqrt((diff * diff).sum(axis=-1))  # (B, P)
        g = cfg.ground
        self._mean_threshold = g.target_snr_linear * g.noise_power_w * distance**g.ground_path_loss_exponent
        self._windows.start(self._rngs, np.ascontiguousarray(_dbm_f32(self._mean_threshold)))
        if not (g.fading_known or g.fading == "none"):  # what the CU sees then: an outage target on Rayleigh links
            outage = self._with_diagonal(_dbm_f32(self._mean_threshold / -np.log1p(-g.outage_probability)))[None]
            self._outage_threshold_dbm = outage.transpose(1, 0, 2)  # (B, 1, P+1), stored step-major
            self._outage_required_dbm = np.empty((B, 1, N), dtype=np.float32)
            kernels.get(self.backend).required_power(outage, g.required_links, self._outage_required_dbm)
        self._swarm = SwarmBatch(cfg, self.centre_xy, swarm_rngs)
        # The swarm starts early enough for the longest track any sensing setting asks for,
        # so its flight does not depend on the delay.
        history = s.track_length - 1 + s.sensing_interval - 1
        self._traj = np.concatenate([self._swarm.positions[:, None], self._swarm.rollout(history)], axis=1)
        self._traj_t0 = -history
        self.t = 0
        self._ready = True
        if self.predictor != ORACLE:
            self.predictor.reset(B)
        self._threshold_row: np.ndarray | None = None  # the last step's pair thresholds (B, P+1)
        self._sense()
        self.uav_positions = self._traj[:, -self._traj_t0].copy()
        self.tx_power = np.zeros((B, N))
        self.out_links = np.zeros((B, N), dtype=np.intp)
        self.connected = np.zeros(B, dtype=bool)
        self.connected_pairs = np.zeros(B)
        self.largest_component = np.zeros(B)
        self.sink_reach = np.zeros(B)
        self.num_satisfied = np.zeros(B, dtype=np.intp)
        self.received_power = np.zeros((B, L))
        self.rx_ratio = np.zeros(B)
        self.uav_detection_probability = np.zeros((B, L))
        self.detection_probability = np.zeros(B)
        self.detected = np.zeros(B, dtype=bool)
        self.reward = np.zeros(B)
        self._total_power = np.zeros(B)
        self._log10_power = np.zeros((B, N))
        self._gain = np.zeros((B, 1, L, N))

    # ------------------------------------------------------------------- step
    def step(self, power: np.ndarray) -> None:
        """Apply transmit powers (B, N) W (checked by the env layer) at the next time step."""
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        cfg, k = self.config, self._kernels
        w, j = self.window, self.t - self.sensed_at  # row j is built (the last step or the reset built it)
        self.uav_positions = w.uav_positions[:, j]
        self.tx_power = power = np.ascontiguousarray(power, dtype=np.float64)
        by_step = w.threshold_buffer
        self._threshold_row = by_step[j]
        uav = w.uav_positions[:, j : j + 1]  # one kernel writes the step's outcome over the last (info() copies)
        if not self._unit_gain:  # d^-eta' with eta' != 2: numpy's power, then the kernel
            k.squared_distance(uav, self.node_positions, self._gain)
            channel.gain_of_squared_distance(cfg, self._gain, out=self._gain)
        log10_power = np.log10(np.maximum(power, _TINY_W), out=self._log10_power)
        k.step(by_step, j, log10_power, power, cfg.ground.required_links, self._sinks,
               uav, self.node_positions, self._gain, self._unit_gain, self._detector_code, cfg.detection.detection_threshold_w,
               self._reward_weights, self.out_links, self.num_satisfied, self.connected_pairs, self.largest_component,
               self.sink_reach, self.connected, self.received_power, self.rx_ratio, self._total_power,
               self.uav_detection_probability, self.detection_probability, self.detected, self.reward)
        if self._radiometer:  # detected is drawn from the network's probability
            self.uav_detection_probability = radiometer.uav_detection_probability(self.received_power, cfg.detection)
            self.detection_probability = channel.network_detection_probability(self.uav_detection_probability)
            self.detected = w.detection_draw[:, j] < self.detection_probability
            k.reward(self.num_satisfied, self.detection_probability, self._total_power, self._reward_weights, self.reward)
        self.t += 1
        if self.t - self.sensed_at >= cfg.sensing.sensing_interval:
            self._sense()
        elif self.t - self.sensed_at >= w.built:  # the next step enters the next block
            w.ensure(self.t - self.sensed_at + 1)

    # ---------------------------------------------------------------- sensing
    def _with_diagonal(self, pairs: np.ndarray) -> np.ndarray:
        """Pair values (..., P) as float32 with the diagonal's +inf appended, (..., P+1)."""
        out = np.empty(pairs.shape[:-1] + (pairs.shape[-1] + 1,), dtype=np.float32)
        out[..., :-1] = pairs
        out[..., -1] = np.inf
        return out

    def _ensure_trajectory(self, t_end: int) -> None:
        """Roll the swarms ahead so that time ``t_end`` exists; forget what no track needs."""
        last = self._traj_t0 + self._traj.shape[1] - 1
        if t_end <= last:
            return
        s = self.config.sensing
        oldest_needed = self.t - s.sensing_delay_steps - s.track_length + 1
        keep_from = max(0, oldest_needed - self._traj_t0)
        self._traj = np.concatenate([self._traj[:, keep_from:], self._swarm.rollout(t_end - last)], axis=1)
        self._traj_t0 += keep_from

    def _sensed_tracks(self, true_tracks: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """What the CU receives: the true tracks (B, H, L, 3) with noise, and the visible mask
        (B, L) (None: all seen); a missed UAV's rows are NaN."""
        s = self.config.sensing
        tracks = true_tracks.copy()
        if s.sensing_noise_m > 0.0:
            noise = np.empty_like(tracks)
            for b, rng in enumerate(self._sensing_rngs):
                rng.standard_normal(out=noise[b])
            tracks += s.sensing_noise_m * noise
        if s.sensing_dropout <= 0.0 or self.t == 0:
            return tracks, None
        draws = np.empty(true_tracks.shape[0:1] + true_tracks.shape[2:3])
        for b, rng in enumerate(self._sensing_rngs):
            rng.random(out=draws[b])
        visible = draws >= s.sensing_dropout
        return np.where(visible[:, None, :, None], tracks, np.nan), visible

    def _forecast(self, k: int) -> np.ndarray:
        """The CU's forecast for steps t+1 .. t+S, (B, S, L, 3) m (a view: the caller copies)."""
        s = self.config.sensing
        S, H, d = s.sensing_interval, s.track_length, s.sensing_delay_steps
        if self.predictor == ORACLE:
            return self._traj[:, k + 1 : k + 1 + S]
        true_tracks = self._traj[:, k - d - H + 1 : k - d + 1]
        tracks, visible = self._sensed_tracks(true_tracks)
        elapsed = 0 if self.t == 0 else S
        out = np.asarray(self.predictor.sense(tracks, s.prediction_horizon + d, visible=visible, elapsed_steps=elapsed))
        B, L = self.num_envs, self.config.uav.num_uavs
        expected = (B, s.prediction_horizon + d, L, 3)
        if out.shape != expected:
            raise RuntimeError(f"predictor {self.predictor!r} returned shape {out.shape}, expected {expected}")
        forecast = out[:, d : d + S]
        if not np.isfinite(forecast).all():
            raise RuntimeError(f"predictor {self.predictor!r} returned non-finite positions")
        return forecast

    def _sense(self) -> None:
        """A sensing instant for every sub-env: tracks, forecasts and the next window, whose
        thresholds are built lazily (:class:`covert_env.window.WindowBuilder`); this builds
        the first block."""
        S = self.config.sensing.sensing_interval
        self.sensed_at = self.t
        self._ensure_trajectory(self.t + S)
        k = self.t - self._traj_t0
        forecast = _step_major(self._forecast(k))
        true_positions = _step_major(self._traj[:, k + 1 : k + 1 + S])
        if self._threshold_row is not None:  # the last step's row outlives the buffer it is in
            self._threshold_row = self._threshold_row.copy()
        outage = None if self._windows.fading_known else \
            (self._outage_threshold_dbm.transpose(1, 0, 2), self._outage_required_dbm)
        draws = None
        if self._radiometer:
            draws = self._draw_buffer()
            for b, rng in enumerate(self._detection_rngs):
                rng.random(out=draws[b])
        self.window = self._windows.open(self.t, true_positions, forecast, draws, outage)

    def _draw_buffer(self) -> np.ndarray:
        """The radiometer's detection draws (B, S), allocated once."""
        if self._draws is None:
            self._draws = np.empty((self.num_envs, self.config.sensing.sensing_interval))
        return self._draws

    # ------------------------------------------------- what the CU knows now
    @property
    def steps_since_sensing(self) -> int:
        return self.t - self.sensed_at

    @property
    def forecast_next(self) -> np.ndarray:
        """The CU's forecast of the UAV positions at t+1, (B, L, 3) m."""
        return self.window.forecast[:, self.t - self.sensed_at]

    @property
    def known_threshold_dbm_next(self) -> np.ndarray:
        """Link thresholds (B, P+1) dBm float32 the CU can use for step t+1 (pairs, then +inf)."""
        known = self.window.known_buffer  # the row of step t+1 is built
        return known[min(self.t - self.sensed_at, known.shape[0] - 1)]

    @property
    def required_power_dbm_next(self) -> np.ndarray:
        """tau_i(C) (B, N) dBm float32 for step t+1 from the known thresholds."""
        return self.window.required_buffer[:, self.t - self.sensed_at]

    @property
    def out_link_matrix(self) -> np.ndarray:
        """i reaches j at the last step, (B, N, N) bool (computed on demand)."""
        B, N = self.tx_power.shape
        if self._threshold_row is None:
            return np.zeros((B, N, N), dtype=bool)
        thr = np.take(self._threshold_row, self._dense_flat, axis=1).reshape(B, N, N)
        return kernels.floor_f32(power_to_dbm(self.tx_power))[:, :, None] >= thr

    @property
    def two_way(self) -> np.ndarray:
        """Two-way links at the last step, (B, N, N) bool (computed on demand)."""
        reach = self.out_link_matrix
        return reach & reach.transpose(0, 2, 1)

    @property
    def satisfied(self) -> np.ndarray:
        """Nodes with at least C out-links at the last step, (B, N) bool."""
        return self.out_links >= self.config.ground.required_links

    def num_components(self, b: int = 0) -> int:
        """Components of sub-env b's last two-way link graph (computed on demand)."""
        return channel.components(self.two_way[b])[0]

    @property
    def nbytes_per_env(self) -> float:
        """Memory held per sub-env by the window and the trajectory buffer, bytes."""
        return (self.window.nbytes + self._traj.nbytes + self._mean_threshold.nbytes
                + self.node_positions.nbytes) / self.num_envs

    # ----------------------------------------------------------------- info
    def info(self, b: int | None = None) -> dict[str, Any]:
        """The info contract: every value with a leading B axis (fresh arrays), or with
        ``b``, sub-env b's alone (fresh arrays, Python scalars for per-step scalars)."""
        N, j = self.config.ground.num_nodes, self.t - self.sensed_at
        if b is not None:  # one sub-env: built directly (a single env pays this every step)
            return {
                "uav_positions": self.uav_positions[b].copy(),
                "node_positions": self.node_positions[b].copy(),
                "tx_power": self.tx_power[b].copy(),  # float64 (N,)
                "received_power": self.received_power[b].copy(),
                "rx_ratio": self.rx_ratio.item(b),
                "detected": self.detected.item(b),
                "detection_probability": self.detection_probability.item(b),
                "uav_detection_probability": self.uav_detection_probability[b].copy(),
                "out_links": self.out_links[b].copy(),
                "connected": self.connected.item(b),
                "connected_pairs": self.connected_pairs.item(b),
                "largest_component": self.largest_component.item(b),
                "sink_reach": self.sink_reach.item(b),
                "link_satisfaction": self.num_satisfied.item(b) / N,
                "forecast_next": self.window.forecast[b, j].copy(),
                "steps_since_sensing": j,
            }
        values = {
            "uav_positions": self.uav_positions,
            "node_positions": self.node_positions,
            "tx_power": self.tx_power,
            "received_power": self.received_power,
            "rx_ratio": self.rx_ratio,
            "detected": self.detected,
            "detection_probability": self.detection_probability,
            "uav_detection_probability": self.uav_detection_probability,
            "out_links": self.out_links,
            "connected": self.connected,
            "connected_pairs": self.connected_pairs,
            "largest_component": self.largest_component,
            "sink_reach": self.sink_reach,
            "link_satisfaction": self.num_satisfied / N,
            "forecast_next": self.window.forecast[:, j],
            "steps_since_sensing": np.full(self.num_envs, j),
        }
        return {key: np.array(value, dtype=float) if key == "tx_power" else value.copy()
                for key, value in values.items()}


def _step_major(values: np.ndarray) -> np.ndarray:
    """(B, S, ...) values as a view of a step-major copy (S, B, ...), so a step reads one
    contiguous block of B rows instead of B rows a window apart (the same values)."""
    return np.ascontiguousarray(np.swapaxes(values, 0, 1), dtype=np.float64).swapaxes(0, 1)


def power_to_dbm(power_w: np.ndarray) -> np.ndarray:
    """W -> dBm (float64); 0 W gives about -2970 dBm, below any threshold."""
    dbm = np.log10(np.maximum(power_w, 1e-300))
    dbm *= 10.0
    dbm += 30.0
    return dbm


def _dbm_f32(power_w: np.ndarray) -> np.ndarray:
    """W (> 0) -> dBm in float32 (the windows' precision; float32 logarithms are fast)."""
    dbm = np.log10(np.clip(power_w, 1e-38, 3e38).astype(np.float32))  # finite: a silent node reaches no pair
    dbm *= np.float32(10.0)
    dbm += np.float32(30.0)
    return dbm


def reward(config: ScenarioConfig, num_satisfied: Any, detection_probability: Any, total_power_w: Any) -> Any:
    """satisfaction_reward * (fraction of nodes with >= C links) - detection_penalty *
    detection probability (0 or 1 under the threshold detectors) - power_penalty * mean(P) / Pmax;
    scalars or arrays (one value per environment)."""
    return kernels.weighted_reward(num_satisfied, detection_probability, total_power_w, _reward_weights(config))


def _reward_weights(config: ScenarioConfig) -> tuple[float, float, float, float, float]:
    r, g = config.reward, config.ground
    return (r.satisfaction_reward, r.detection_penalty, r.power_penalty, float(g.num_nodes),
            g.num_nodes * g.max_power_w)
