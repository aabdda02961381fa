"""Scenario configuration: every quantity of docs/model.md section 1, with units.

A scenario is a :class:`ScenarioConfig` made of one frozen dataclass per
component (UAV swarm, ground network, detection, sensing, reward). Every field
name is unique across components, so a scenario can be built from one flat
set of keyword arguments::

    cfg = make_config("paper", uav_altitude_m=150.0, target_snr_db=15.0)

Every field declares its type, default, physical range and unit on its own
line (``real(default, ge=..., le=..., unit=...)``, ``integer(...)``,
``choice(...)``, ``flag(...)``); constructing a component checks every field
against it and stores plain Python values (numpy scalars are accepted, -0.0
becomes 0.0). The ranges are wide enough for any physical scenario and narrow
enough that nothing downstream overflows: every gain is at most 1 (UAVs fly
at least 1 m above the nodes), every power, threshold and ratio is finite in
float64, and a sensing window's arrays are checked against
:data:`MAX_WINDOW_BYTES` before anything is allocated. A new field is one
line; a check between fields goes into the component's ``_check_relations``.

Unknown keys, wrong types and out-of-range values raise ``ValueError`` naming
the field and the value received. :func:`field_ranges` lists every range.

Where the paper is silent (bandwidth, UAV altitude, node placement, fading)
the defaults are docs/model.md's choices; ``turn_consensus`` states the reading
of the paper's heading update (see :mod:`covert_env.mobility`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

from .validation import MAX_HORIZON_STEPS, check_bool, check_choice, check_integer, check_real, unknown_name

MOBILITY_MODELS = ("paper", "flocking", "patrol")
TURN_CONSENSUS = ("turn_rate", "heading")
FADING_MODELS = ("rayleigh", "none")
DETECTORS = ("aggregate", "per_node", "radiometer")
#: the most samples per decision of the finite-sample radiometer
MAX_RADIOMETER_SAMPLES = 1_000_000

#: upper bounds on the sizes (a scenario beyond them is refused at once, before allocating)
MAX_UAVS = 256
MAX_NODES = 1000
MAX_TRACK_LENGTH = 1000
#: the most memory one sensing window's arrays may take (see :func:`window_memory_bytes`), bytes
MAX_WINDOW_BYTES = 2**30


# --- field declarations: type, default, range and unit on one line ----------------------

def _bounds_text(ge: Any, gt: Any, le: Any, lt: Any, unit: str) -> str:
    low = f"[{ge}" if ge is not None else (f"({gt}" if gt is not None else "(-inf")
    high = f"{le}]" if le is not None else (f"{lt})" if lt is not None else "inf)")
    return f"{low}, {high}" + (f" {unit}" if unit else "")


def real(default: float | None, *, ge: float | None = None, gt: float | None = None,
         le: float | None = None, lt: float | None = None, unit: str = "", optional: bool = False) -> Any:
    """A finite real field within the given bounds (ge/gt: >= / >, le/lt: <= / <);
    ``optional``: None is accepted too (it means "derive it", documented at the field)."""
    check = functools.partial(
        check_real, minimum=ge if gt is None else gt, min_inclusive=gt is None,
        maximum=le if lt is None else lt, max_inclusive=lt is None, unit=unit,
    )
    return _field(default, check, _bounds_text(ge, gt, le, lt, unit), optional)


def integer(default: int | None, minimum: int, maximum: int, optional: bool = False) -> Any:
    """An integer field in minimum .. maximum (``optional``: or None)."""
    check = functools.partial(check_integer, minimum=minimum, maximum=maximum)
    return _field(default, check, f"{minimum} .. {maximum}", optional)


def _field(default: Any, check: Any, text: str, optional: bool) -> Any:
    if optional:
        check = functools.partial(_none_or, check=check)
        text += " or None"
    return field(default=default, metadata={"check": check, "range": text, "optional": optional})


def _none_or(name: str, value: Any, check: Any) -> Any:
    return None if value is None else check(name, value)


def choice(default: str, choices: tuple[str, ...]) -> Any:
    """One of a fixed set of names."""
    check = functools.partial(_check_name, choices=choices)
    return field(default=default, metadata={"check": check, "range": " | ".join(choices)})


def flag(default: bool) -> Any:
    """True or False."""
    return field(default=default, metadata={"check": check_bool, "range": "True | False"})


def _check_name(name: str, value: Any, choices: tuple[str, ...]) -> str:
    return str(check_choice(name, value, choices))


def indices(maximum: int) -> Any:
    """A tuple of distinct indices in 0 .. maximum (lists and numpy arrays of integers
    accepted, stored as a tuple of int in the order given); the default is the empty tuple."""
    check = functools.partial(check_index_tuple, maximum=maximum)
    return field(default=(), metadata={"check": check, "range": f"distinct indices in 0 .. {maximum}"})


def check_index_tuple(name: str, value: Any, maximum: int) -> tuple[int, ...]:
    if not (isinstance(value, (tuple, list, range)) or (type(value).__name__ == "ndarray" and value.ndim == 1)):
        raise ValueError(f"{name} must be a tuple of distinct indices in 0 .. {maximum}, got {value!r}")
    out = tuple(check_integer(f"{name}[{k}]", v, minimum=0, maximum=maximum) for k, v in enumerate(value))
    if len(set(out)) != len(out):
        raise ValueError(f"{name} must hold distinct indices, got {out!r}")
    return out


class _Checked:
    """Checks and normalises every declared field at construction."""

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> Any:
        for f in fields(self):  # type: ignore[arg-type]
            check = f.metadata.get("check")
            if check is not None:
                object.__setattr__(self, f.name, check(f.name, getattr(self, f.name)))
        self._check_relations()
        return self

    def _check_relations(self) -> None:
        """Checks between fields (after every field is checked on its own)."""


TAU = 2.0 * math.pi


@dataclass(frozen=True)
class UAVConfig(_Checked):
    """The surveillance swarm (docs/model.md section 2)."""

    num_uavs: int = integer(4, 1, MAX_UAVS)  # L
    mobility: str = choice("paper", MOBILITY_MODELS)  # "paper" consensus, "flocking" (manoeuvring), "patrol" (waypoints)
    uav_speed_mps: float = real(20.0, gt=0.0, le=1000.0, unit="m/s")  # v_l, forward speed of every UAV
    initial_turn_rate_radps: float = real(0.25, ge=-10.0, le=10.0, unit="rad/s")  # Table I's "turning radius", read as a rate
    turn_rate_spread_radps: float = real(0.0, ge=0.0, le=10.0, unit="rad/s")  # initial rates uniform in initial +- spread
    turn_consensus: str = choice("turn_rate", TURN_CONSENSUS)  # what neighbours average: docs/model.md's reading or the paper's literal "heading"
    wind_direction_rad: float = real(1e-8, ge=-TAU, le=TAU, unit="rad")  # theta_w
    wind_speed_mps: float = real(1e-3, ge=0.0, le=100.0, unit="m/s")  # v_w
    neighbour_distance_m: float = real(1e4, ge=0.0, le=1e7, unit="m")  # D, neighbours are UAVs within D (excluding self)
    uav_altitude_m: float = real(300.0, ge=1.0, le=1e5, unit="m")  # h, constant; >= 1 m keeps every air gain <= 1
    surveillance_zone_m: float = real(1000.0, gt=0.0, le=1e6, unit="m")  # side of the square, centred on the cluster, where UAVs start
    alignment_gain_radps: float = real(0.1, ge=0.0, le=10.0, unit="rad/s")  # k_a, flocking only
    cohesion_gain_radps: float = real(0.1, ge=0.0, le=10.0, unit="rad/s")  # k_c, flocking only
    max_turn_rate_radps: float = real(0.3, gt=0.0, le=10.0, unit="rad/s")  # bound on |omega|, patrol only
    waypoint_radius_m: float = real(60.0, gt=0.0, le=1e6, unit="m")  # patrol: a waypoint is reached within this distance


@dataclass(frozen=True)
class GroundConfig(_Checked):
    """The ground ad-hoc network and its channel (docs/model.md section 3)."""

    num_nodes: int = integer(25, 2, MAX_NODES)  # N
    max_power_w: float = real(0.1, ge=1e-12, le=1e3, unit="W")  # Pmax
    required_links: int = integer(5, 1, MAX_NODES - 1)  # C, out-links each node needs (< N)
    target_snr_db: float = real(10.0, ge=-50.0, le=60.0, unit="dB")  # gamma~
    ground_path_loss_exponent: float = real(5.0, ge=1.0, le=8.0)  # eta (free space 2, dense clutter about 6)
    noise_density_dbm_hz: float = real(-174.0, ge=-200.0, le=-50.0, unit="dBm/Hz")  # N0 (thermal at 290 K: -174)
    bandwidth_hz: float = real(1e6, ge=1.0, le=1e11, unit="Hz")  # B, noise power N0*B
    cluster_side_m: float = real(250.0, ge=1.0, le=1e6, unit="m")  # nodes uniform in a square of this side centred in the area
    fading: str = choice("rayleigh", FADING_MODELS)  # "rayleigh": nu ~ Exp(1), reciprocal, redrawn every step; "none": nu = 1
    fading_known: bool = flag(True)  # the CU sees the next step's fading before it acts
    outage_probability: float = real(0.1, ge=1e-6, lt=1.0)  # per-link outage target used when fading is not known
    sink_nodes: tuple[int, ...] = indices(MAX_NODES - 1)  # nodes that every node should reach (a command post); () for none

    def _check_relations(self) -> None:
        if self.num_nodes < self.required_links + 1:
            raise ValueError(
                f"num_nodes={self.num_nodes} is too small for required_links={self.required_links}: "
                f"each node needs C other nodes, so num_nodes must be at least required_links + 1 "
                f"= {self.required_links + 1}"
            )
        if any(k >= self.num_nodes for k in self.sink_nodes):
            raise ValueError(
                f"sink_nodes={self.sink_nodes} names a node outside 0 .. num_nodes - 1 = {self.num_nodes - 1}"
            )

    @property
    def noise_power_w(self) -> float:
        """N0 * B in watts."""
        return 10.0 ** ((self.noise_density_dbm_hz - 30.0) / 10.0) * self.bandwidth_hz

    @property
    def target_snr_linear(self) -> float:
        return 10.0 ** (self.target_snr_db / 10.0)


@dataclass(frozen=True)
class DetectionConfig(_Checked):
    """What makes a UAV detect the network (docs/model.md section 4)."""

    detection_threshold_w: float = real(0.5e-6, ge=1e-30, le=1e6, unit="W")  # P_det; >= 1e-30 W keeps R / P_det finite
    air_path_loss_exponent: float = real(2.0, ge=1.0, le=6.0)  # eta', line of sight, no fading
    detector: str = choice("aggregate", DETECTORS)  # "aggregate": sum over nodes at a UAV; "per_node": any single node; "radiometer": see below
    covertness_epsilon: float = real(0.1, gt=0.0, le=0.5)  # the network is covert at a step when its detection probability <= epsilon
    # radiometer warden (covert_env.radiometer): noise log-uniform on [s0/rho, rho*s0]
    noise_uncertainty_db: float = real(2.0, gt=0.0, le=60.0, unit="dB")  # 10 log10 rho
    warden_noise_dbm: float | None = real(None, ge=-300.0, le=300.0, unit="dBm", optional=True)  # s0; None: the s0 for which p(P_det) = covertness_epsilon
    radiometer_samples: int | None = integer(None, 1, MAX_RADIOMETER_SAMPLES, optional=True)  # n samples per decision; None: infinitely many (closed form)


@dataclass(frozen=True)
class SensingConfig(_Checked):
    """When the central unit sees the UAVs (docs/model.md section 5)."""

    sensing_interval: int = integer(80, 1, MAX_HORIZON_STEPS)  # steps between sensing instants
    track_length: int = integer(10, 2, MAX_TRACK_LENGTH)  # positions per UAV received at a sensing instant
    prediction_horizon: int = integer(80, 1, MAX_HORIZON_STEPS)  # p, steps forecast at each sensing instant (>= sensing_interval)
    sensing_noise_m: float = real(0.0, ge=0.0, le=1e4, unit="m")  # Gaussian noise, standard deviation per coordinate, on every sensed position
    sensing_dropout: float = real(0.0, ge=0.0, lt=1.0)  # probability that a UAV is not sensed at an instant (never at the first)
    sensing_delay_steps: int = integer(0, 0, MAX_HORIZON_STEPS)  # the track reaches the CU this many steps after its last position (< sensing_interval)

    def _check_relations(self) -> None:
        if self.prediction_horizon < self.sensing_interval:
            raise ValueError(
                f"prediction_horizon={self.prediction_horizon} must be at least "
                f"sensing_interval={self.sensing_interval}: the forecast must last until the next sensing instant"
            )
        if self.sensing_delay_steps >= self.sensing_interval:
            raise ValueError(
                f"sensing_delay_steps={self.sensing_delay_steps} must be less than "
                f"sensing_interval={self.sensing_interval}: a track must arrive before the next sensing instant"
            )
        if self.prediction_horizon + self.sensing_delay_steps > MAX_HORIZON_STEPS:
            raise ValueError(
                f"prediction_horizon + sensing_delay_steps = {self.prediction_horizon + self.sensing_delay_steps} "
                f"exceeds the longest forecast, {MAX_HORIZON_STEPS} steps"
            )


@dataclass(frozen=True)
class RewardConfig(_Checked):
    """Shared reward: satisfaction_reward * (fraction of nodes with >= C links)
    - detection_penalty * detected - power_penalty * mean(P / Pmax)."""

    detection_penalty: float = real(1.0, ge=0.0, le=1e6)
    satisfaction_reward: float = real(1.0, ge=0.0, le=1e6)
    power_penalty: float = real(0.1, ge=0.0, le=1e6)


@dataclass(frozen=True)
class ScenarioConfig(_Checked):
    """A whole scenario. Build one with :func:`make_config`."""

    area_m: float = real(5000.0, ge=1.0, le=1e6, unit="m")  # side of the square area of operation, origin at a corner
    dt_s: float = real(0.1, gt=0.0, le=10.0, unit="s")  # time step
    power_decades: float = real(5.0, ge=0.1, le=20.0)  # action -1..1 spans Pmax*10^-decades .. Pmax (log scale); -1 is silence
    uav: UAVConfig = field(default_factory=UAVConfig)
    ground: GroundConfig = field(default_factory=GroundConfig)
    detection: DetectionConfig = field(default_factory=DetectionConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)

    def validate(self) -> "ScenarioConfig":
        for name, cls in _COMPONENTS.items():
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name} must be a {cls.__name__}, got {getattr(self, name)!r}")
        return super().validate()

    def _check_relations(self) -> None:
        turn = max_turn_rate_radps(self.uav)
        if turn * self.dt_s > math.pi:
            raise ValueError(
                f"the UAVs turn by up to {turn:g} rad/s ({_TURN_TERMS[self.uav.mobility]}), "
                f"{turn * self.dt_s:g} rad per step of dt_s={self.dt_s}: more than pi, so headings alias; "
                f"reduce dt_s or the turn rates"
            )
        if self.ground.cluster_side_m > self.area_m:
            raise ValueError(
                f"cluster_side_m={self.ground.cluster_side_m} exceeds area_m={self.area_m}"
            )
        need = window_memory_bytes(self)
        if need > MAX_WINDOW_BYTES:
            raise ValueError(
                f"num_nodes={self.ground.num_nodes}, num_uavs={self.uav.num_uavs} and "
                f"sensing_interval={self.sensing.sensing_interval} need about {need / 2**30:.1f} GiB per "
                f"sensing window (at most {MAX_WINDOW_BYTES / 2**30:.0f} GiB): reduce num_nodes or sensing_interval"
            )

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


_TURN_TERMS = {
    "paper": "|initial_turn_rate_radps| + turn_rate_spread_radps",
    "flocking": "|initial_turn_rate_radps| + turn_rate_spread_radps + alignment_gain_radps + cohesion_gain_radps",
    "patrol": "max_turn_rate_radps",
}


def max_turn_rate_radps(uav: UAVConfig) -> float:
    """The largest turn rate (rad/s) the swarm's model can reach (0 for the literal
    ``turn_consensus="heading"``, which does not use turn rates)."""
    if uav.turn_consensus == "heading":
        return 0.0
    if uav.mobility == "patrol":
        return uav.max_turn_rate_radps
    rate = abs(uav.initial_turn_rate_radps) + uav.turn_rate_spread_radps
    if uav.mobility == "flocking":
        rate += uav.alignment_gain_radps + uav.cohesion_gain_radps
    return rate


def window_memory_bytes(config: ScenarioConfig) -> int:
    """About how many bytes one sensing window of one sub-env takes (S = sensing_interval
    steps): the float32 link thresholds per node pair, the float32 gains and observation
    blocks (S, L, N), the float64 true and forecast positions, and the UAV trajectory
    buffer; plus the transient (S, N, N) float32 block of one sub-env while tau_i(C) is
    sorted out."""
    S, N, L = config.sensing.sensing_interval, config.ground.num_nodes, config.uav.num_uavs
    rows = 2 * S + 2 * config.sensing.track_length + config.sensing.sensing_delay_steps
    pairs = N * (N - 1) // 2 + 1
    return 4 * S * (pairs + 3 * N + 2 * L * N + 3 * L) + 16 * S * L * 3 + 8 * 3 * L * rows + 8 * S * N * N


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
    # Tables I and II of the paper with docs/model.md's choices for what they omit.
    "paper": {},
    # Detection binds: lower UAVs, higher SNR target (docs/model.md section 6).
    "hard": {"uav_altitude_m": 150.0, "target_snr_db": 15.0},
    # Manoeuvring swarm: neighbours steer each other (docs/model.md section 2).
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
# The same with imperfect sensing: 1 m of Gaussian noise on every sensed coordinate (docs/model.md section 5).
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
            raise unknown_name("preset", preset, sorted(PRESETS))
        base = {**ScenarioConfig().to_dict(), **PRESETS[preset]}
    else:
        raise ValueError(f"preset must be a name, a ScenarioConfig or None, got {preset!r}")
    return _build({**base, **overrides})


def field_ranges() -> dict[str, str]:
    """Every flat field's accepted range with its unit, e.g. ``{"uav_speed_mps": "(0.0, 1000.0] m/s", ...}``."""
    out = {f.name: f.metadata["range"] for f in fields(ScenarioConfig) if "range" in f.metadata}
    for cls in _COMPONENTS.values():
        out.update({f.name: f.metadata["range"] for f in fields(cls)})
    return out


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
    return ScenarioConfig(**top)
