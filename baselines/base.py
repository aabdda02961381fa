"""The controller interface: every way of setting transmit powers.

A controller maps the central unit's observation (the Dict observation of
``CovertComm-v0``, see :class:`covert_env.CovertCommEnv`) to an action, with
Stable-Baselines3's signature, so a trained SB3 policy and an optimiser run in
the same loop::

    action, _ = controller.predict(obs, deterministic=True)

Controllers work in watts internally and convert with
:func:`covert_env.power_to_action`. The UAV positions a controller plans
against are the observation's ``uav_forecast``: which predictor produced
them is the environment's ``predictor=`` option, so any controller runs with
any predictor (or the oracle).

After every :meth:`Controller.predict` the optimisers leave

* ``last_status``: ``"ok"`` when the planned powers meet the problem's
  constraints at the forecast UAV positions, otherwise the reason
  (``"detected_at_forecast"``, ``"over_pmax"``, or a controller's own word);
  None for a controller that solves no stated problem (a learned policy);
* ``last_forecast_ratio``: ``max_l R_l / P_det`` at the forecast positions
  for the powers returned (no margin).

Covertness at the forecast (docs/model.md section 4): a controller that plans
keeps every UAV's aggregate received power R_l at or below
:attr:`Controller.uav_limit_w`, from :func:`detection_limits_w`. Under the
threshold detectors that is P_det. Under ``detector="radiometer"`` it is the
largest R with p_l(R) <= epsilon (``covertness_epsilon``), so "p_l <= epsilon"
is exactly "R_l <= uav_limit_w" (p is increasing in R); with the default
nominal noise this limit is P_det itself, so the plan is the same as under
``aggregate``. With an explicit ``warden_noise_dbm`` the limit moves and the
plan follows. ``covertness="network"`` holds the network's probability
``1 - prod_l (1 - p_l)`` at epsilon instead (several wardens compound: four
UAVs each at epsilon = 0.1 give 0.34): it adds one linear constraint
``sum_l R_l <= network_limit_w`` (see
:func:`covert_env.radiometer.network_received_power_bound`). The threshold
wardens do not compound (the network is detected exactly when one UAV
detects), so there the two options plan the same.

A new controller is one file with a subclass implementing :meth:`powers`.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from typing import Any, Mapping

import numpy as np

from covert_env import radiometer
from covert_env.actions import power_to_action
from covert_env.config import ScenarioConfig
from covert_env.observation import DBM_HIGH, central_space
from covert_env.validation import check_nonnegative, check_real_array

#: relative headroom added to every planned link power, so that float32
#: observations and actions never round a needed power just below its threshold
LINK_HEADROOM = 1e-3

#: statuses shared by the controllers
OK = "ok"
DETECTED_AT_FORECAST = "detected_at_forecast"
OVER_PMAX = "over_pmax"

#: what a controller holds at epsilon: each UAV's detection probability, or the network's
COVERTNESS = ("per_uav", "network")


def check_scenario_config(config: Any) -> None:
    """A controller's ``config`` must be a :class:`ScenarioConfig` (a clear error otherwise)."""
    if not isinstance(config, ScenarioConfig):
        raise ValueError(f"config must be a ScenarioConfig (covert_env.make_config), got {config!r}")


def detection_limits_w(config: ScenarioConfig, covertness: str = "per_uav") -> tuple[float, float]:
    """(per-UAV limit on R_l, network limit on sum_l R_l), W, that keep the forecast covert.

    Threshold detectors: (P_det, inf). Radiometer: (``received_power_bound(epsilon)``, inf) with
    ``"per_uav"``, and the network bound of :func:`covert_env.radiometer.network_received_power_bound`
    added with ``"network"``."""
    if covertness not in COVERTNESS:
        raise ValueError(f"covertness must be one of {list(COVERTNESS)}, got {covertness!r}")
    det = config.detection
    if det.detector != "radiometer":
        return det.detection_threshold_w, np.inf
    eps = det.covertness_epsilon
    uav = radiometer.received_power_bound(eps, det)
    if covertness == "per_uav":
        return uav, np.inf
    return uav, radiometer.network_received_power_bound(eps, det)


class ForecastMargin:
    """The horizontal radius r (m) around each forecast UAV position within which the
    covertness-first controllers hold covertness (docs/model.md section 6), growing with
    the forecast's age since errors grow with the horizon::

        r = margin_scale * (margin_m + margin_rate_mps * age_steps * dt_s)

    with age_steps = forecast_age * sensing_interval; or, with ``calibrated="NAME"``,
    ``margin_scale`` times the predictor NAME's calibrated error radius at ``coverage`` for
    the forecast step in use (age_steps + sensing delay + 1; :mod:`predictors.tracking.radii`),
    looked up once for this config's swarm motion and sensing noise and extended linearly
    beyond the table; ``radii`` (p,) m gives that table directly."""

    def __init__(self, config: ScenarioConfig, margin_m: float, margin_rate_mps: float,
                 calibrated: str | None = None, coverage: float = 0.95, radii: np.ndarray | None = None,
                 margin_scale: float = 1.0):
        self.config = config
        self.margin_m = check_nonnegative("margin_m", margin_m, maximum=1e6, unit="m")
        self.margin_rate_mps = check_nonnegative("margin_rate_mps", margin_rate_mps, maximum=1e4, unit="m/s")
        self.margin_scale = check_nonnegative("margin_scale", margin_scale, maximum=1e3)
        self.calibrated = calibrated
        self.coverage = coverage
        self.radius_table_m: np.ndarray | None = None
        if radii is not None:
            table = np.asarray(radii, dtype=float)
            if table.ndim != 1 or len(table) < 2 or not np.isfinite(table).all() or (table < 0).any():
                raise ValueError(f"radii must be a 1-D array of at least 2 finite radii >= 0 m, got shape {table.shape}")
            self.radius_table_m = table
        elif calibrated is not None:
            from predictors.tracking.radii import error_radius

            self.radius_table_m = error_radius(calibrated, config, coverage=coverage)

    def radius_m(self, obs: Mapping[str, np.ndarray]) -> float:
        """r (m) for this observation's forecast age."""
        age_steps = float(obs["forecast_age"][0]) * self.config.sensing.sensing_interval
        if self.radius_table_m is None:
            return self.margin_scale * (self.margin_m + self.margin_rate_mps * age_steps * self.config.dt_s)
        table = self.radius_table_m
        k = int(round(age_steps)) + int(getattr(self.config.sensing, "sensing_delay_steps", 0))  # index of step k + 1
        if k < len(table):
            return self.margin_scale * float(table[k])
        return self.margin_scale * float(table[-1] + (k - len(table) + 1) * max(table[-1] - table[-2], 0.0))


class Controller(ABC):
    """Sets all N transmit powers from the central unit's observation."""

    name: str = ""

    def __init__(self, config: ScenarioConfig, covertness: str = "per_uav"):
        check_scenario_config(config)
        self.config = config
        self.covertness = covertness
        self.uav_limit_w, self.network_limit_w = detection_limits_w(config, covertness)
        self._space = central_space(config)
        self.last_status: str | None = None  # None: this controller does not report one
        self.last_forecast_ratio: float = 0.0
        self._call_started: float | None = None

    def predict(
        self,
        observation: Mapping[str, np.ndarray],
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """SB3-style: (action (N,) float32 in [-1, 1], None)."""
        self._call_started = time.perf_counter()
        try:
            obs = self.check_observation(observation)
            power = np.asarray(self.powers(obs), dtype=float)
            self.last_forecast_ratio = self.forecast_ratio(obs, power)
            return power_to_action(power, self.config).astype(np.float32), None
        finally:
            self._call_started = None

    def deadline(self, time_limit_s: float | None) -> float | None:
        """The :func:`time.perf_counter` instant by which a wall-clock budget for this
        :meth:`predict` call runs out (from the call's start), or None without one."""
        if time_limit_s is None:
            return None
        start = self._call_started if self._call_started is not None else time.perf_counter()
        return start + time_limit_s

    @abstractmethod
    def powers(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Transmit powers (N,) W for the next step from a checked observation."""

    def check_observation(self, observation: Any) -> dict[str, np.ndarray]:
        """Reject anything that is not this scenario's Dict observation, naming the problem."""
        if not isinstance(observation, Mapping):
            raise ValueError(
                f"{type(self).__name__} expects the Dict observation of CovertComm-v0, got {type(observation).__name__}"
            )
        missing = [k for k in self._space.spaces if k not in observation]
        if missing:
            raise ValueError(f"observation is missing key(s) {missing}; expected keys {list(self._space.spaces)}")
        out = {}
        for key, space in self._space.spaces.items():
            value = check_real_array(f"observation[{key!r}]", observation[key], space.shape)
            if (value < space.low).any() or (value > space.high).any():
                raise ValueError(
                    f"observation[{key!r}] must lie in [{space.low.min()}, {space.high.max()}] "
                    f"(the observation space), got values in [{value.min()}, {value.max()}]"
                )
            out[key] = value
        return out

    # --- scenario constants ----------------------------------------------------------------

    @property
    def max_power_w(self) -> float:
        return self.config.ground.max_power_w

    @property
    def detection_threshold_w(self) -> float:
        return self.config.detection.detection_threshold_w

    @property
    def required_links(self) -> int:
        return self.config.ground.required_links

    # --- helpers shared by the optimisers ------------------------------------------------

    def link_thresholds_w(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """(N, N) W with headroom; unreachable or self entries are inf."""
        thr = 10.0 ** ((obs["link_threshold_dbm"] - 30.0) / 10.0) * (1.0 + LINK_HEADROOM)
        thr[obs["link_threshold_dbm"] >= DBM_HIGH] = np.inf
        np.fill_diagonal(thr, np.inf)
        return thr

    def required_power_w(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """tau_i(C) (N,) W with headroom."""
        return 10.0 ** ((obs["required_power_dbm"] - 30.0) / 10.0) * (1.0 + LINK_HEADROOM)

    def air_gain(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """(L, N) linear gains from each node to each forecast UAV position."""
        return 10.0 ** (obs["uav_gain_db"] / 10.0)

    def worst_case_gain(self, obs: Mapping[str, np.ndarray], margin_m: float) -> np.ndarray:
        """(L, N) gains with each UAV anywhere within ``margin_m`` (horizontal) of its
        forecast, at its forecast altitude: the gain at the closest such point.
        With margin_m = 0 this is the forecast gain."""
        if not (np.isfinite(margin_m) and margin_m >= 0.0):
            raise ValueError(f"margin_m must be a finite number >= 0 m, got {margin_m!r}")
        uav = obs["uav_forecast"]  # (L, 3), z = altitude above the ground nodes
        offset = uav[:, None, :2] - obs["node_xy"][None, :, :]
        horizontal = np.sqrt((offset * offset).sum(axis=-1))
        closest = np.maximum(horizontal - margin_m, 0.0)
        d2 = closest * closest + uav[:, 2:3] ** 2
        d2 = np.maximum(d2, 1e-6)  # a UAV at ground level on top of a node: finite, huge gain
        return d2 ** (-self.config.detection.air_path_loss_exponent / 2.0)

    def rx_ratios(self, gain: np.ndarray, power: np.ndarray) -> np.ndarray:
        """What each UAV would measure against P_det, (L,): the aggregate ``R_l / P_det``
        or, with ``detector="per_node"``, the strongest single node's."""
        if self.config.detection.detector == "per_node":
            received = (gain * power[None, :]).max(axis=1)
        else:
            received = gain @ power
        return received / self.detection_threshold_w

    def forecast_ratio(self, obs: Mapping[str, np.ndarray], power: np.ndarray) -> float:
        """max over UAVs of :meth:`rx_ratios` at the forecast positions."""
        return float(self.rx_ratios(self.air_gain(obs), power).max())

    def forecast_detected(self, obs: Mapping[str, np.ndarray], power: np.ndarray) -> bool:
        """Whether these powers break covertness at the forecast positions: some R_l over
        :attr:`uav_limit_w` (some p_l > epsilon under the radiometer) or, with
        ``covertness="network"`` under the radiometer, ``1 - prod_l (1 - p_l) > epsilon``."""
        received = self.rx_ratios(self.air_gain(obs), power) * self.detection_threshold_w
        if self.config.detection.detector == "radiometer" and self.covertness == "network":
            p = radiometer.uav_detection_probability(received, self.config.detection)
            return bool(radiometer.network_detection_probability(p) > self.config.detection.covertness_epsilon)
        return bool(received.max() > self.uav_limit_w)

    def report(self, obs: Mapping[str, np.ndarray], power: np.ndarray, over_pmax: bool) -> None:
        """Set :attr:`last_status` for a connectivity-first solution: ``over_pmax`` when
        some node needed more than Pmax, else whether the forecast says it is detected."""
        if over_pmax:
            self.last_status = OVER_PMAX
        elif self.forecast_detected(obs, power):
            self.last_status = DETECTED_AT_FORECAST
        else:
            self.last_status = OK

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
