"""Observations of the central unit (Gymnasium) and of each node (PettingZoo), batch-first.

Both describe the *next* step t+1 from what the CU knows at step t: the power
each node needs for C out-links (from the link thresholds the CU can use),
the forecast UAV positions and the air-ground gains to them, the age of the
forecast, and last step's outcome. Positions are relative to the cluster
centre, so a policy does not depend on where the network is. Every value is
float32 and every space has finite bounds.

The observers read the simulator's current window row for all B sub-envs and
return arrays with a leading B axis; the environments take row 0 for a single
env. What does not depend on the powers is converted once per sensing window. The flat central observation is the Dict's values concatenated in
the order of :func:`central_flat_layout`.

Warden feedback. Last step's ``last_rx_ratio_log10`` (the true power received at
the UAVs over P_det) and, per node, ``last_detected`` are the warden's side of the
channel: a real central unit does not measure them. They are left out by default
and kept only with ``warden_feedback=True`` (an explicit assumption that the
network learns, after each step, how close the warden came), in the central
observation (:data:`WARDEN_CENTRAL_KEYS`) and in each node's row
(:data:`WARDEN_NODE_COLUMNS`).
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from . import channel, kernels
from .actions import LOWEST_ACTION
from .config import ScenarioConfig
from .simulator import CovertSimulator

DBM_LOW, DBM_HIGH = -120.0, 60.0  # clip range for powers in dBm
GAIN_DB_LOW = -200.0
RATIO_LOG_LOW, RATIO_LOG_HIGH = -6.0, 6.0  # log10 of rx_ratio, clipped

#: relative headroom on the required power in ``required_action``: float32 rounding of
#: the action moves the power by at most ~4e-7, so the action always gives C links
REQUIRED_HEADROOM = 1e-5

_F32 = np.float32


_TINY_0D = np.array(1e-30, _F32)  # below every clip range, so log10 never sees 0
_DBM_LOW_F32, _DBM_HIGH_F32 = _F32(DBM_LOW), _F32(DBM_HIGH)


def _clip(x: np.ndarray, low: float, high: float) -> np.ndarray:
    """A float32 array clipped to [low, high] (two ufuncs with 0-d bounds: cheaper than
    np.clip or ``out=`` on the small arrays of a step)."""
    return np.minimum(np.maximum(x, np.array(low, _F32)), np.array(high, _F32))


def log_ratio(rx_ratio: np.ndarray) -> np.ndarray:
    """log10 of rx_ratio, clipped to [RATIO_LOG_LOW, RATIO_LOG_HIGH] (0 -> the low end), float32."""
    return _clip(np.log10(np.maximum(rx_ratio.astype(_F32), _TINY_0D)), RATIO_LOG_LOW, RATIO_LOG_HIGH)


def relative(sim: CovertSimulator, positions: np.ndarray) -> np.ndarray:
    """Positions relative to the cluster centre (x, y only), clipped to +- 2 area_m, float32."""
    rel = positions.astype(_F32)
    rel[..., :2] -= sim.centre_xy.astype(_F32)
    span = 2.0 * sim.config.area_m
    return _clip(rel, -span, span)


def required_action(required_power_dbm: np.ndarray, config: ScenarioConfig) -> np.ndarray:
    """The action that gives each node C out-links (capped at Pmax), float32: the action of
    ``(1 + REQUIRED_HEADROOM)`` times the required power, from its dBm (float32) directly,
    ``1 + (2 / decades) log10(P / Pmax)`` (see :mod:`covert_env.actions`)."""
    a = np.asarray(required_power_dbm, dtype=float) - 30.0
    a /= 10.0
    a += math.log10((1.0 + REQUIRED_HEADROOM) / config.ground.max_power_w)
    a *= 2.0 / config.power_decades
    a += 1.0
    np.maximum(a, LOWEST_ACTION, out=a)
    return np.minimum(a, 1.0, out=a).astype(_F32)


def gain_db(config: ScenarioConfig, squared_distance_m2: np.ndarray) -> np.ndarray:
    """Air-ground gains in dB, clipped to [GAIN_DB_LOW, 0], float32, from squared distances
    (float64, overwritten)."""
    with np.errstate(divide="ignore"):
        gain = channel.gain_of_squared_distance(config, squared_distance_m2, out=squared_distance_m2)
        inverse = np.divide(1.0, gain, out=gain)
        db = np.minimum(inverse, 1e20, out=inverse).astype(_F32)
        np.log(db, out=db)
    db *= kernels.DB_PER_NEPER
    return _clip(db, GAIN_DB_LOW, 0.0)


def forecast_age(sim: CovertSimulator) -> float:
    return (sim.t - sim.sensed_at) / sim.config.sensing.sensing_interval


# ----------------------------------------------------------------- central unit

def central_space(config: ScenarioConfig, warden_feedback: bool = False) -> spaces.Dict:
    """Observation space of the central unit. See :class:`covert_env.gym_env.CovertCommEnv`."""
    N, L = config.ground.num_nodes, config.uav.num_uavs
    span = 2.0 * config.area_m
    boxes = (
        {
            "required_power_dbm": spaces.Box(DBM_LOW, DBM_HIGH, (N,), _F32),
            "required_action": spaces.Box(-1.0, 1.0, (N,), _F32),
            "link_threshold_dbm": spaces.Box(DBM_LOW, DBM_HIGH, (N, N), _F32),
            "node_xy": spaces.Box(-span, span, (N, 2), _F32),
            "uav_forecast": spaces.Box(-span, span, (L, 3), _F32),
            "uav_gain_db": spaces.Box(GAIN_DB_LOW, 0.0, (L, N), _F32),
            "forecast_age": spaces.Box(0.0, 1.0, (1,), _F32),
            "last_rx_ratio_log10": spaces.Box(RATIO_LOG_LOW, RATIO_LOG_HIGH, (1,), _F32),
        }
    )
    return spaces.Dict({key: boxes[key] for key in central_keys(warden_feedback)})


#: the order of the central observation's keys in the flat observation (the table's order);
#: the warden-feedback keys are present only with ``warden_feedback=True``
CENTRAL_KEYS = ("required_power_dbm", "required_action", "link_threshold_dbm", "node_xy", "uav_forecast",
                "uav_gain_db", "forecast_age", "last_rx_ratio_log10")
#: keys of the central observation that only the warden can measure
WARDEN_CENTRAL_KEYS = ("last_rx_ratio_log10",)
#: columns of a node's row that only the warden can measure
WARDEN_NODE_COLUMNS = ("last_rx_ratio_log10", "last_detected")


def central_keys(warden_feedback: bool = False) -> tuple[str, ...]:
    """The central observation's keys, in :data:`CENTRAL_KEYS` order."""
    return tuple(k for k in CENTRAL_KEYS if warden_feedback or k not in WARDEN_CENTRAL_KEYS)


def central_flat_layout(config: ScenarioConfig, warden_feedback: bool = False) -> dict[str, slice]:
    """Where each Dict key lies in the flat observation (row-major values, :data:`CENTRAL_KEYS` order)."""
    out, k = {}, 0
    boxes = central_space(config, warden_feedback).spaces
    for key in central_keys(warden_feedback):
        width = int(np.prod(boxes[key].shape))
        out[key] = slice(k, k + width)
        k += width
    return out


def central_flat_space(config: ScenarioConfig, warden_feedback: bool = False) -> spaces.Box:
    """The flat observation: one finite Box, the Dict's bounds concatenated."""
    boxes = [central_space(config, warden_feedback).spaces[key] for key in central_keys(warden_feedback)]
    low = np.concatenate([np.broadcast_to(b.low, b.shape).ravel() for b in boxes])
    high = np.concatenate([np.broadcast_to(b.high, b.shape).ravel() for b in boxes])
    return spaces.Box(low, high, dtype=_F32)


def dense_thresholds(sim: CovertSimulator, out: np.ndarray, divisor: float = 1.0, b: int | None = None) -> np.ndarray:
    """The known link thresholds for step t+1 as (B, N, N) dBm float32 (with ``b``, sub-env
    b's, (1, N, N)), clipped to [DBM_LOW, DBM_HIGH] (the diagonal's +inf is DBM_HIGH) and
    divided by ``divisor``, into ``out``."""
    known = sim.window.known_buffer  # the row of step t+1 is built
    row = min(sim.t - sim.sensed_at, known.shape[0] - 1)
    kernels.get(sim.backend).dense_pairs(known, row, 0 if b is None else b, _DBM_LOW_F32, _DBM_HIGH_F32,
                                         _F32(divisor), out)
    return out


def _fused_gains(backend: str, config: ScenarioConfig):
    """The compiled one-pass gain block (:mod:`covert_env._numba_gain`) where it gives numpy's
    numbers (the numba backend, air path-loss exponent 2, numpy's log matched), else None."""
    if backend != "numba" or config.detection.air_path_loss_exponent != 2.0:
        return None
    from . import _numba_gain

    return _numba_gain.gain_db_block if _numba_gain.USABLE else None


class CentralObserver:
    """Builds the central unit's Dict observation for every sub-env, (B, ...) float32 per key.

    What does not depend on the powers is converted once per sensing window, so a step
    slices, gathers the link-threshold matrix and adds last step's outcome."""

    def __init__(self, config: ScenarioConfig, warden_feedback: bool = False):
        self.config = config
        self.warden_feedback = bool(warden_feedback)
        self._window = None
        self._converted = 0  # rows of the window converted (the simulator builds windows in blocks of steps)

    def _convert(self, sim: CovertSimulator, stop: int | None = None) -> None:
        """The window's power-independent blocks for the rows built but not yet converted (up
        to ``stop``; None: the built rows), written into arrays allocated once."""
        w = sim.window
        if w is not self._window:
            self._window, self._converted = w, 0
        lo, hi = self._converted, w.built if stop is None else stop
        if hi <= lo:
            return
        self._converted = hi
        B, S, N = w.required_buffer.shape
        L = w.forecast.shape[2]
        if getattr(self, "_gain_db", None) is None or self._gain_db.shape != (B, S, L, N):
            # Stored step-major, (S, B, ...), and read through (B, S, ...) views: a step copies
            # one contiguous block per key instead of B short rows a window apart.
            self._required_dbm = np.empty((S, B, N), _F32).transpose(1, 0, 2)
            self._required_action = np.empty((S, B, N), _F32).transpose(1, 0, 2)
            self._forecast = np.empty((S, B, L, 3), _F32).transpose(1, 0, 2, 3)
            self._gain_db = np.empty((S, B, L, N), _F32).transpose(1, 0, 2, 3)
        k = kernels.get(sim.backend)
        cfg = self.config
        centre, span = sim.centre_xy.astype(_F32), _F32(2.0 * cfg.area_m)
        offset = math.log10((1.0 + REQUIRED_HEADROOM) / cfg.ground.max_power_w)  # as required_action
        rows = slice(lo, hi)
        required = w.required_buffer[:, rows]  # a broadcast (outage) target is copied: the kernel takes arrays
        k.window_observation(required if required.flags.writeable else required.copy(), w.forecast[:, rows], centre,
                             span, _DBM_LOW_F32, _DBM_HIGH_F32, offset, 2.0 / cfg.power_decades, LOWEST_ACTION,
                             self._required_dbm[:, rows], self._required_action[:, rows], self._forecast[:, rows])
        fused = _fused_gains(k.NAME, cfg)  # one compiled pass, or the three calls around numpy's log
        forecast_steps = np.ascontiguousarray(w.forecast.swapaxes(0, 1))  # the window's own storage, no copy
        if fused is None or not fused(forecast_steps, sim.node_positions, lo, hi, _F32(GAIN_DB_LOW), _F32(0.0),
                                      self._gain_db.swapaxes(0, 1)):  # the step-major storage itself
            self._gains(sim, k, lo, hi)
        if lo == 0:
            self._node_xy = (sim.node_positions[:, :, :2] - sim.centre_xy).astype(_F32)

    def _gains(self, sim: CovertSimulator, k, lo: int, hi: int) -> None:
        """:func:`gain_db` of the forecast's rows lo .. hi-1 into their block, in chunks of
        sub-envs whose temporaries fit in cache, as three kernels around numpy's log."""
        w, cfg = sim.window, self.config
        B, S, L, N = self._gain_db.shape
        m, rows = hi - lo, slice(lo, hi)
        chunk = max(1, 2**15 // (m * L * N))
        d2 = np.empty((min(chunk, B), m, L, N))
        db_all = np.empty((min(chunk, B), m, L, N), _F32)  # then into the (step-major) block
        unit_gain = cfg.detection.air_path_loss_exponent == 2.0  # 1 / d^2 in the kernel, else numpy's power first
        for b0 in range(0, B, chunk):
            part = slice(b0, min(b0 + chunk, B))
            n = part.stop - b0
            k.squared_distance(w.forecast[part, rows], sim.node_positions[part], d2[:n])
            if not unit_gain:
                channel.gain_of_squared_distance(cfg, d2[:n], out=d2[:n])
            db = db_all[:n]
            k.gain_db_argument(d2[:n], unit_gain, db)
            with np.errstate(divide="ignore"):  # a UAV on a node: ln 0 = -inf, clipped to 0 dB
                np.log(db, out=db)
            k.scale_clip(db, kernels.DB_PER_NEPER, _F32(GAIN_DB_LOW), _F32(0.0))
            self._gain_db[part, rows] = db

    @property
    def nbytes_per_env(self) -> float:
        blocks = (self._required_dbm, self._required_action, self._forecast, self._gain_db, self._node_xy)
        return sum(b.nbytes for b in blocks) / len(self._node_xy) if self._window is not None else 0.0

    def observe_flat(self, sim: CovertSimulator, b: int = 0) -> np.ndarray:
        """Sub-env b's flat observation, (D,) float32: :func:`flatten_central` of :meth:`observe`
        with ``b`` (the same values), written into one fresh array without the Dict."""
        if sim.window is not self._window:
            self._convert(sim)
        if getattr(self, "_slices", None) is None:
            layout = central_flat_layout(self.config, self.warden_feedback)
            self._slices = [layout[key] for key in layout]
            self._size = self._slices[-1].stop
        j = sim.t - sim.sensed_at
        N = self.config.ground.num_nodes
        s_req, s_act, s_links, s_xy, s_fc, s_gain, s_age = self._slices[:7]
        out = np.empty(self._size, _F32)
        out[s_req] = self._required_dbm[b, j]
        out[s_act] = self._required_action[b, j]
        dense_thresholds(sim, out[s_links].reshape(1, N, N), b=b)
        out[s_xy] = self._node_xy[b].reshape(-1)
        out[s_fc] = self._forecast[b, j].reshape(-1)
        out[s_gain] = self._gain_db[b, j].reshape(-1)
        out[s_age] = forecast_age(sim)
        if self.warden_feedback:
            out[self._slices[7]] = log_ratio(sim.rx_ratio[b : b + 1])
        return out

    def observe(self, sim: CovertSimulator, b: int | None = None) -> dict[str, np.ndarray]:
        """Every sub-env's observation, (B, ...) per key, or with ``b``, sub-env b's alone."""
        j = sim.t - sim.sensed_at
        if sim.window is not self._window or j >= self._converted:
            self._convert(sim)
        N = self.config.ground.num_nodes
        every = b is None
        env = slice(None) if every else b
        age = np.empty((sim.num_envs, 1) if every else (1,), dtype=_F32)
        age.fill(forecast_age(sim))
        links = np.empty((sim.num_envs, N, N) if every else (N, N), dtype=_F32)
        dense_thresholds(sim, links if every else links[None], b=b)
        obs = {
            "required_power_dbm": self._required_dbm[env, j].copy(),
            "required_action": self._required_action[env, j].copy(),
            "link_threshold_dbm": links,
            "node_xy": self._node_xy[env].copy(),
            "uav_forecast": self._forecast[env, j].copy(),
            "uav_gain_db": self._gain_db[env, j].copy(),
            "forecast_age": age,
        }
        if self.warden_feedback:
            ratio = log_ratio(sim.rx_ratio if every else sim.rx_ratio[b : b + 1])
            obs["last_rx_ratio_log10"] = ratio[:, None] if every else ratio
        return obs


def flatten_central(obs: dict[str, np.ndarray], batched: bool = True) -> np.ndarray:
    """(B, D) float32: the Dict observation's values in :data:`CENTRAL_KEYS` order (the
    warden-feedback key where the observation has it); (D,) for one env's observation
    (``batched=False``)."""
    if not batched:
        return np.concatenate([obs[key].ravel() for key in CENTRAL_KEYS if key in obs])
    B = obs[CENTRAL_KEYS[0]].shape[0]
    return np.concatenate([obs[key].reshape(B, -1) for key in CENTRAL_KEYS if key in obs], axis=1)


# ------------------------------------------------------------------- one node

def node_layout(config: ScenarioConfig, warden_feedback: bool = False) -> dict[str, slice]:
    """Column layout of a node's observation (L UAVs, N nodes); see pettingzoo_env. The
    warden-feedback columns (:data:`WARDEN_NODE_COLUMNS`) only with ``warden_feedback=True``."""
    L, N = config.uav.num_uavs, config.ground.num_nodes
    names = [
        ("required_action", 1), ("required_power_dbm_over_10", 1), ("own_xy_over_cluster_side", 2),
        ("forecast_age", 1), ("last_rx_ratio_log10", 1), ("last_out_links_over_C", 1), ("last_detected", 1),
        ("uav_offset_km", 2 * L), ("uav_margin_db_over_10", L), ("link_threshold_dbm_over_10", N),
    ]
    out, k = {}, 0
    for name, width in names:
        if warden_feedback or name not in WARDEN_NODE_COLUMNS:
            out[name] = slice(k, k + width)
            k += width
    return out


def node_observation_size(config: ScenarioConfig, warden_feedback: bool = False) -> int:
    return (8 if warden_feedback else 6) + 3 * config.uav.num_uavs + config.ground.num_nodes


def _node_bounds(config: ScenarioConfig, warden_feedback: bool = False) -> tuple[np.ndarray, np.ndarray]:
    layout = node_layout(config, warden_feedback)
    size = node_observation_size(config, warden_feedback)
    low, high = np.zeros(size, _F32), np.zeros(size, _F32)
    offset_km = 3.0 * config.area_m / 1000.0
    bounds = {
        "required_action": (-1.0, 1.0),
        "required_power_dbm_over_10": (DBM_LOW / 10, DBM_HIGH / 10),
        "own_xy_over_cluster_side": (-0.5, 0.5),
        "forecast_age": (0.0, 1.0),
        "last_rx_ratio_log10": (RATIO_LOG_LOW, RATIO_LOG_HIGH),
        "last_out_links_over_C": (0.0, (config.ground.num_nodes - 1) / config.ground.required_links),
        "last_detected": (0.0, 1.0),
        "uav_offset_km": (-offset_km, offset_km),
        "uav_margin_db_over_10": (GAIN_DB_LOW / 10, -GAIN_DB_LOW / 10),
        "link_threshold_dbm_over_10": (DBM_LOW / 10, DBM_HIGH / 10),
    }
    for name, cols in layout.items():
        low[cols], high[cols] = bounds[name]
    return low, high


def node_space(config: ScenarioConfig, warden_feedback: bool = False) -> spaces.Box:
    """Observation space of one node. See :mod:`covert_env.pettingzoo_env` for the layout."""
    low, high = _node_bounds(config, warden_feedback)
    return spaces.Box(low, high, dtype=_F32)


class NodeObserver:
    """Builds every node's observation row for every sub-env, (B, N, 6 + 3L + N) float32
    (8 + 3L + N with ``warden_feedback``); the power-independent columns are converted once
    per sensing window."""

    def __init__(self, config: ScenarioConfig, warden_feedback: bool = False):
        self.config = config
        self.warden_feedback = bool(warden_feedback)
        self._window = None
        self._central = CentralObserver(config)
        self._layout = node_layout(config, self.warden_feedback)

    def _convert(self, sim: CovertSimulator) -> None:
        cfg, lay = self.config, self._layout
        w = sim.window.complete()  # every row's columns at once
        self._window = w
        c = self._central
        c._convert(sim)
        B, S, N = w.required_buffer.shape
        L = cfg.uav.num_uavs
        shape = (B, S, N, node_observation_size(cfg, self.warden_feedback))
        if getattr(self, "_block", None) is None or self._block.shape != shape:  # rewritten every window
            self._block = np.empty(shape, dtype=_F32)
        block = self._block
        if sim.backend == "numba":  # the same numbers in one compiled pass (covert_env._node_kernels)
            from ._node_kernels import node_block

            cols = np.array([lay[key].start for key in ("required_action", "required_power_dbm_over_10",
                             "own_xy_over_cluster_side", "forecast_age", "uav_offset_km", "uav_margin_db_over_10")])
            node_block(c._required_action, c._required_dbm, (sim.node_positions[:, :, :2] - sim.centre_xy)
                       / cfg.ground.cluster_side_m, w.forecast, sim.node_positions, c._gain_db,
                       3.0 * cfg.area_m / 1000.0, _F32(10.0 * math.log10(cfg.ground.max_power_w
                                                                         / cfg.detection.detection_threshold_w)),
                       _F32(GAIN_DB_LOW), _F32(-GAIN_DB_LOW), cols, block)
            return
        block[..., lay["required_action"]] = c._required_action[..., None]
        block[..., lay["required_power_dbm_over_10"]] = (c._required_dbm / _F32(10.0))[..., None]
        block[..., lay["own_xy_over_cluster_side"]] = (
            (sim.node_positions[:, :, :2] - sim.centre_xy) / cfg.ground.cluster_side_m)[:, None]
        block[..., lay["forecast_age"]] = (np.arange(S, dtype=_F32) / S)[None, :, None, None]
        rel = w.forecast[:, :, None, :, :2] - sim.node_positions[:, None, :, None, :2]  # (B, S, N, L, 2) m
        limit = 3.0 * cfg.area_m / 1000.0
        block[..., lay["uav_offset_km"]] = np.clip(rel / 1000.0, -limit, limit).reshape(B, S, N, 2 * L)
        # power at each forecast UAV if this node alone sent Pmax, dB over P_det
        margin_db = c._gain_db.transpose(0, 1, 3, 2) + _F32(
            10.0 * math.log10(cfg.ground.max_power_w / cfg.detection.detection_threshold_w))
        block[..., lay["uav_margin_db_over_10"]] = _clip(margin_db, GAIN_DB_LOW, -GAIN_DB_LOW) / _F32(10.0)

    def observe(self, sim: CovertSimulator, b: int | None = None) -> np.ndarray:
        """Every sub-env's rows (B, N, D), or with ``b``, sub-env b's (N, D)."""
        if sim.window is not self._window:
            self._convert(sim)
        cfg, lay = self.config, self._layout
        env = slice(None) if b is None else slice(b, b + 1)
        rows = self._block[env, sim.t - sim.sensed_at].copy()
        rows[..., lay["last_out_links_over_C"]] = (sim.out_links[env] / cfg.ground.required_links)[..., None]
        if self.warden_feedback:
            rows[..., lay["last_rx_ratio_log10"]] = log_ratio(sim.rx_ratio[env])[:, None, None]
            rows[..., lay["last_detected"]] = sim.detected[env, None, None]
        dense_thresholds(sim, rows[..., lay["link_threshold_dbm_over_10"]], divisor=10.0, b=b)
        return rows if b is None else rows[0]


def state_space(config: ScenarioConfig, warden_feedback: bool = False) -> spaces.Box:
    """The PettingZoo ``state()``: every node's row, then the true UAV positions relative to
    the cluster centre in km (clipped to +- 3 area_m)."""
    low, high = _node_bounds(config, warden_feedback)
    N, L = config.ground.num_nodes, config.uav.num_uavs
    limit = 3.0 * config.area_m / 1000.0
    return spaces.Box(np.concatenate([np.tile(low, N), np.full(3 * L, -limit, _F32)]),
                      np.concatenate([np.tile(high, N), np.full(3 * L, limit, _F32)]), dtype=_F32)


def global_state(sim: CovertSimulator, rows: np.ndarray) -> np.ndarray:
    """(B, state size) float32 from the node rows (B, N, D) and the true UAV positions."""
    uav = sim.uav_positions.copy()
    uav[..., :2] -= sim.centre_xy
    limit = 3.0 * sim.config.area_m / 1000.0
    B = sim.num_envs
    return np.concatenate([rows.reshape(B, -1), np.clip(uav / 1000.0, -limit, limit).reshape(B, -1)], axis=1).astype(_F32)
