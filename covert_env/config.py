"""Scenario configuration: every quantity of DESIGN.md section 1, with units.

A scenario is a :class:`ScenarioConfig` made of one frozen dataclass per
component (UAV swarm, ground network, detection, sensing, reward). Every field
name is unique across components, so a scenario can be built from one flat
set of keyword arguments::

    cfg = make_config("paper", uav_altitude_m=150.0, target_snr_db=15.0)

Unknown keys, wrong types and out-of-range values raise ``ValueError`` naming
the field and the value received.

Where the paper is silent (bandwidth, UAV altitude, node placement, fading)
the defaults are DESIGN.md's choices; ``turn_consensus`` states the reading
of the paper's heading update (see :mod:`covert_env.mobility`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

from . import validation
from .validation import check_integer, check_nonnegative, check_real

MOBILITY_MODELS = ("paper", "flocking", "patrol")
TURN_CONSENSUS = ("turn_rate", "heading")
FADING_MODELS = ("rayleigh", "none")
DETECTORS = ("aggregate", "per_node", "radiometer")
#: upper bound on radiometer_samples (for more samples use the closed form, radiometer_samples=None)
MAX_RADIOMETER_SAMPLES = 1_000_000


@dataclass(frozen=True)
class UAVConfig:
    """The surveillance swarm (DESIGN.md section 2)."""

    num_uavs: int = 4  # L
    mobility: str = "paper"  # "paper" consensus, "flocking" (manoeuvring), "patrol" (waypoints)
    uav_speed_mps: float = 20.0  # v_l, forward speed of every UAV
    initial_turn_rate_radps: float = 0.25  # Table I's "turning radius", read as a rate
    turn_rate_spread_radps: float = 0.0  # initial rates uniform in initial +- spread
    turn_consensus: str = "turn_rate"  # what neighbours average: DESIGN.md's reading or the paper's literal "heading"
    wind_direction_rad: float = 1e-8  # theta_w
    wind_speed_mps: float = 1e-3  # v_w
    neighbour_distance_m: float = 1e4  # D, neighbours are UAVs within D (excluding self)
    uav_altitude_m: float = 300.0  # h, constant flight altitude
    surveillance_zone_m: float = 1000.0  # side of the square, centred on the cluster, where UAVs start
    alignment_gain_radps: float = 0.1  # k_a, flocking only
    cohesion_gain_radps: float = 0.1  # k_c, flocking only
    max_turn_rate_radps: float = 0.3  # bound on |omega|, patrol only
    waypoint_radius_m: float = 60.0  # patrol: a waypoint is reached within this distance

    def validate(self) -> None:
        _check_int(self, "num_uavs", minimum=1)
        _check_choice(self, "mobility", MOBILITY_MODELS)
        _check_choice(self, "turn_consensus", TURN_CONSENSUS)
        _check_positive(self, "uav_speed_mps")
        _check_finite(self, "initial_turn_rate_radps")
        _check_nonnegative(self, "turn_rate_spread_radps")
        _check_finite(self, "wind_direction_rad")
        _check_nonnegative(self, "wind_speed_mps")
        _check_nonnegative(self, "neighbour_distance_m")
        _check_positive(self, "uav_altitude_m")
        _check_positive(self, "surveillance_zone_m")
        _check_nonnegative(self, "alignment_gain_radps")
        _check_nonnegative(self, "cohesion_gain_radps")
        _check_positive(self, "max_turn_rate_radps")
        _check_positive(self, "waypoint_radius_m")


@dataclass(frozen=True)
class GroundConfig:
    """The ground ad-hoc network and its channel (DESIGN.md section 3)."""

    num_nodes: int = 25  # N
    max_power_w: float = 0.1  # Pmax
    required_links: int = 5  # C, out-links each node needs
    target_snr_db: float = 10.0  # gamma~
    ground_path_loss_exponent: float = 5.0  # eta
    noise_density_dbm_hz: float = -174.0  # N0
    bandwidth_hz: float = 1e6  # B, noise power N0*B
    cluster_side_m: float = 250.0  # nodes uniform in a square of this side centred in the area
    fading: str = "rayleigh"  # "rayleigh": nu ~ Exp(1), reciprocal, redrawn every step; "none": nu = 1
    fading_known: bool = True  # the CU sees the next step's fading before it acts
    outage_probability: float = 0.1  # per-link outage target used when fading is not known

    def validate(self) -> None:
        _check_int(self, "num_nodes", minimum=2)
        _check_positive(self, "max_power_w")
        _check_int(self, "required_links", minimum=1)
        if self.num_nodes < self.required_links + 1:
            raise ValueError(
                f"num_nodes={self.num_nodes} is too small for required_links={self.required_links}: "
                f"each node needs C other nodes, so num_nodes must be at least required_links + 1 "
                f"= {self.required_links + 1}"
            )
        _check_finite(self, "target_snr_db")
        _check_positive(self, "ground_path_loss_exponent")
        _check_finite(self, "noise_density_dbm_hz")
        _check_positive(self, "bandwidth_hz")
        _check_positive(self, "cluster_side_m")
        _check_choice(self, "fading", FADING_MODELS)
        _check_bool(self, "fading_known")
        value = self.outage_probability
        if not (isinstance(value, (int, float)) and 0.0 < value < 1.0):
            raise ValueError(f"outage_probability must lie in (0, 1), got {value!r}")

    @property
    def noise_power_w(self) -> float:
        """N0 * B in watts."""
        return 10.0 ** ((self.noise_density_dbm_hz - 30.0) / 10.0) * self.bandwidth_hz

    @property
    def target_snr_linear(self) -> float:
        return 10.0 ** (self.target_snr_db / 10.0)


@dataclass(frozen=True)
class DetectionConfig:
    """What makes a UAV detect the network (DESIGN.md section 4)."""

    detection_threshold_w: float = 0.5e-6  # P_det
    air_path_loss_exponent: float = 2.0  # eta', line of sight, no fading
    detector: str = "aggregate"  # "aggregate": sum over nodes at a UAV; "per_node": any single node; "radiometer": see below
    covertness_epsilon: float = 0.1  # the network is covert at a step when its detection probability <= epsilon
    # radiometer warden (covert_env.radiometer): noise log-uniform on [s0/rho, rho*s0]
    noise_uncertainty_db: float = 2.0  # 10 log10 rho, > 0
    warden_noise_dbm: float | None = None  # s0; None: the s0 for which p(P_det) = covertness_epsilon
    radiometer_samples: int | None = None  # n samples per decision; None: infinitely many (closed form)

    def validate(self) -> None:
        _check_positive(self, "detection_threshold_w")
        value = self.covertness_epsilon
        if not (_is_real(value) and 0.0 < value <= 0.5):
            raise ValueError(f"covertness_epsilon must lie in (0, 0.5], got {value!r}")
        _check_positive(self, "air_path_loss_exponent")
        _check_choice(self, "detector", DETECTORS)
        validation.check_positive("noise_uncertainty_db", self.noise_uncertainty_db, maximum=60.0, unit="dB")
        if self.warden_noise_dbm is not None:
            validation.check_real("warden_noise_dbm", self.warden_noise_dbm, minimum=-300.0, maximum=300.0, unit="dBm")
        if self.radiometer_samples is not None:
            validation.check_integer("radiometer_samples", self.radiometer_samples, minimum=1, maximum=MAX_RADIOMETER_SAMPLES)


@dataclass(frozen=True)
class SensingConfig:
    """When the central unit sees the UAVs (DESIGN.md section 5)."""

    sensing_interval: int = 80  # steps between sensing instants
    track_length: int = 10  # positions per UAV received at a sensing instant (>= 2)
    prediction_horizon: int = 80  # p, steps forecast at each sensing instant
    sensing_noise_m: float = 0.0  # Gaussian noise, standard deviation per coordinate, on every sensed position
    sensing_dropout: float = 0.0  # probability that a UAV is not sensed at an instant (never at the first)
    sensing_delay_steps: int = 0  # the track reaches the CU this many steps after its last position

    def validate(self) -> None:
        _check_int(self, "sensing_interval", minimum=1)
        _check_int(self, "track_length", minimum=2)
        _check_int(self, "prediction_horizon", minimum=1)
        check_nonnegative("sensing_noise_m", self.sensing_noise_m, maximum=1e4, unit="m")
        check_real("sensing_dropout", self.sensing_dropout, minimum=0.0, maximum=1.0, max_inclusive=False)
        check_integer("sensing_delay_steps", self.sensing_delay_steps, minimum=0)
        if self.sensing_delay_steps >= self.sensing_interval:
            raise ValueError(
                f"sensing_delay_steps={self.sensing_delay_steps} must be less than "
                f"sensing_interval={self.sensing_interval}: a track must arrive before the next sensing instant"
            )
        if self.prediction_horizon < self.sensing_interval:
            raise ValueError(
                f"prediction_horizon={self.prediction_horizon} must be at least "
                f"sensing_interval={self.sensing_interval}: the forecast must last until the next sensing instant"
            )


@dataclass(frozen=True)
class RewardConfig:
    """Shared reward: satisfaction_reward * (fraction of nodes with >= C links)
    - detection_penalty * detected - power_penalty * mean(P / Pmax)."""

    detection_penalty: float = 1.0
    satisfaction_reward: float = 1.0
    power_penalty: float = 0.1

    def validate(self) -> None:
        _check_nonnegative(self, "detection_penalty")
        _check_nonnegative(self, "satisfaction_reward")
        _check_nonnegative(self, "power_penalty")


@dataclass(frozen=True)
class ScenarioConfig:
    """A whole scenario. Build one with :func:`make_config`."""

    area_m: float = 5000.0  # side of the square area of operation, origin at a corner
    dt_s: float = 0.1  # time step
    power_decades: float = 5.0  # action -1..1 spans Pmax*10^-decades .. Pmax (log scale); -1 is silence
    uav: UAVConfig = field(default_factory=UAVConfig)
    ground: GroundConfig = field(default_factory=GroundConfig)
    detection: DetectionConfig = field(default_factory=DetectionConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)

    def validate(self) -> "ScenarioConfig":
        _check_positive(self, "area_m")
        _check_positive(self, "dt_s")
        _check_positive(self, "power_decades")
        for part in (self.uav, self.ground, self.detection, self.sensing, self.reward):
            part.validate()
        if self.ground.cluster_side_m > self.area_m:
            raise ValueError(
                f"cluster_side_m={self.ground.cluster_side_m} exceeds area_m={self.area_m}"
            )
        return self

    def to_dict(self) -> dict[str, Any]:
        """Flat dict of every field: the keyword arguments that rebuild this config."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if dataclasses.is_dataclass(value):
                out.update(dataclasses.asdict(value))
            else:
                out[f.name] = value
        return out

    def replace(self, **overrides: Any) -> "ScenarioConfig":
        """A copy with some flat fields changed, validated."""
        return _build({**self.to_dict(), **overrides})


_COMPONENTS: dict[str, type] = {
    "uav": UAVConfig,
    "ground": GroundConfig,
    "detection": DetectionConfig,
    "sensing": SensingConfig,
    "reward": RewardConfig,
}
_TOP_FIELDS = ("area_m", "dt_s", "power_decades")
FIELD_OWNER: dict[str, str] = {
    f.name: comp for comp, cls in _COMPONENTS.items() for f in fields(cls)
}
FIELD_OWNER.update({name: "" for name in _TOP_FIELDS})
FIELD_NAMES = tuple(FIELD_OWNER)

PRESETS: dict[str, dict[str, Any]] = {
    # Tables I and II of the paper with DESIGN.md's choices for what they omit.
    "paper": {},
    # Detection binds: lower UAVs, higher SNR target (DESIGN.md section 6).
    "hard": {"uav_altitude_m": 150.0, "target_snr_db": 15.0},
    # Manoeuvring swarm: neighbours steer each other (DESIGN.md section 2).
    "flocking": {
        "mobility": "flocking",
        "initial_turn_rate_radps": 0.0,
        "turn_rate_spread_radps": 0.4,
        "neighbour_distance_m": 400.0,
    },
    # Waypoint patrol over the surveillance zone with a bounded turn rate.
    "patrol": {"mobility": "patrol", "neighbour_distance_m": 400.0},
}
# Detection binds and the swarm manoeuvres: where forecast quality decides the outcome.
PRESETS["hard_flocking"] = {**PRESETS["hard"], **PRESETS["flocking"]}
# The same with imperfect sensing: 1 m of Gaussian noise on every sensed coordinate (DESIGN.md section 5).
PRESETS["hard_flocking_noisy"] = {**PRESETS["hard_flocking"], "sensing_noise_m": 1.0}


def make_config(preset: str | ScenarioConfig | None = "paper", **overrides: Any) -> ScenarioConfig:
    """Build a validated :class:`ScenarioConfig` from a preset and flat overrides.

    ``preset`` is a name in :data:`PRESETS`, an existing config, or None for
    the defaults. Every override is a field name of one component.
    """
    if isinstance(preset, ScenarioConfig):
        base = preset.to_dict()
    elif preset is None:
        base = ScenarioConfig().to_dict()
    elif isinstance(preset, str):
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}; expected one of {sorted(PRESETS)}")
        base = {**ScenarioConfig().to_dict(), **PRESETS[preset]}
    else:
        raise ValueError(f"preset must be a name, a ScenarioConfig or None, got {preset!r}")
    return _build({**base, **overrides})


def _build(flat: Mapping[str, Any]) -> ScenarioConfig:
    unknown = sorted(k for k in flat if k not in FIELD_OWNER)
    if unknown:
        raise ValueError(
            f"unknown configuration key(s) {unknown}; valid keys are {sorted(FIELD_NAMES)}"
        )
    parts: dict[str, dict[str, Any]] = {comp: {} for comp in _COMPONENTS}
    top: dict[str, Any] = {}
    for key, value in flat.items():
        owner = FIELD_OWNER[key]
        (parts[owner] if owner else top)[key] = value
    for comp, cls in _COMPONENTS.items():
        top[comp] = cls(**parts[comp])
    return ScenarioConfig(**top).validate()


# --- validation helpers: every message names the field and the value -------------------

def _check_int(obj: Any, name: str, minimum: int) -> None:
    value = getattr(obj, name)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {value!r}")


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_finite(obj: Any, name: str) -> None:
    value = getattr(obj, name)
    if not _is_real(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")


def _check_positive(obj: Any, name: str) -> None:
    value = getattr(obj, name)
    if not _is_real(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def _check_nonnegative(obj: Any, name: str) -> None:
    value = getattr(obj, name)
    if not _is_real(value) or value < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")


def _check_choice(obj: Any, name: str, choices: tuple[str, ...]) -> None:
    value = getattr(obj, name)
    if value not in choices:
        raise ValueError(f"{name} must be one of {list(choices)}, got {value!r}")


def _check_bool(obj: Any, name: str) -> None:
    value = getattr(obj, name)
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be True or False, got {value!r}")
