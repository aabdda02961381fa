"""What a forecast may imply physically: a speed and a turn-rate bound per scenario.

A fixed-wing UAV of the simulator (docs/model.md section 2) flies at
``uav_speed_mps`` and turns at a bounded rate, so a forecast that implies more
is wrong whatever the track said (noise, spikes, an unstable learned model).
:class:`PhysicalLimits` states the bounds; :func:`violations` finds forecasts
that break them (compiled with the numba backend, :mod:`predictors.tracking._limit_kernels`;
numpy's is the reference) and :func:`project` moves them onto the closest flight that
does not, step by step. Every predictor applies them in
:meth:`predictors.base.Predictor.predict_batch` and counts what it corrected.

Speed bound: ``SPEED_FACTOR`` (1.5) times the configured UAV speed, 3-D.
Turn-rate bound, by mobility model (what the simulator can reach):

* ``paper`` (turn-rate consensus): ``|initial| + spread`` (averaging never leaves that range);
* ``flocking``: the same plus ``alignment_gain + cohesion_gain`` (the steering term's bound);
* ``patrol``: ``max_turn_rate_radps``;
* the literal ``heading`` consensus has no bound (pi per step);

plus ``TURN_MARGIN_RADPS`` for the two consensus models, whose bound is not a
configured limit but what they reach: an estimate of a UAV turning at exactly
that rate must not sit on the bound. :func:`turn_range` is the range of rates a
scenario's UAVs fly, with the same margin (what a tracker's model set covers).

The implied turn rate is the horizontal heading change between consecutive
forecast steps divided by dt, counted only where both steps are longer than
``MIN_TURN_STEP_FRACTION`` of the speed bound (a near-stationary forecast has no heading).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covert_env.config import PRESETS, ScenarioConfig, make_config
from covert_env.validation import check_positive

#: allowed speed as a multiple of the configured UAV speed
SPEED_FACTOR = 1.5
#: steps shorter than this share of the speed bound carry no heading for the turn check
MIN_TURN_STEP_FRACTION = 0.01
#: relative tolerance on both bounds (float rounding)
TOLERANCE = 1e-9
#: margin on the turn rates a consensus swarm reaches (rad/s)
TURN_MARGIN_RADPS = 0.1


@dataclass(frozen=True)
class PhysicalLimits:
    """Bounds a forecast must respect.

    Attributes:
        max_speed_mps: largest 3-D speed a forecast may imply (m/s).
        max_turn_rate_radps: largest horizontal turn rate (rad/s).
        dt_s: the step (s).
    """

    max_speed_mps: float
    max_turn_rate_radps: float
    dt_s: float = 0.1

    def __post_init__(self) -> None:
        check_positive("max_speed_mps", self.max_speed_mps, unit="m/s")
        check_positive("max_turn_rate_radps", self.max_turn_rate_radps, unit="rad/s")
        check_positive("dt_s", self.dt_s, unit="s")

    @property
    def max_step_m(self) -> float:
        """Largest displacement per step (m)."""
        return self.max_speed_mps * self.dt_s

    @property
    def max_turn_rad(self) -> float:
        """Largest heading change per step (rad), at most pi."""
        return min(self.max_turn_rate_radps * self.dt_s, np.pi)

    @classmethod
    def from_config(cls, config: ScenarioConfig | str) -> "PhysicalLimits":
        """The bounds of one scenario (a config or a preset name)."""
        cfg = make_config(config) if isinstance(config, str) else config
        u = cfg.uav
        if u.turn_consensus == "heading":
            turn = np.pi / cfg.dt_s
        elif u.mobility == "patrol":
            turn = u.max_turn_rate_radps
        else:
            lo, hi = turn_range(cfg)
            turn = max(abs(lo), abs(hi))
        return cls(SPEED_FACTOR * u.uav_speed_mps, float(turn), cfg.dt_s)

    @classmethod
    def default(cls) -> "PhysicalLimits":
        """The loosest bounds over every preset (what a predictor uses when no scenario is given)."""
        every = [cls.from_config(name) for name in PRESETS]
        return cls(
            max(x.max_speed_mps for x in every),
            max(x.max_turn_rate_radps for x in every),
            every[0].dt_s,
        )


def turn_range(config: ScenarioConfig | str) -> tuple[float, float]:
    """(low, high) turn rates (rad/s) the scenario's UAVs fly, with ``TURN_MARGIN_RADPS`` for the
    consensus models; the literal ``heading`` consensus: (-pi/dt, pi/dt)."""
    cfg = make_config(config) if isinstance(config, str) else config
    u = cfg.uav
    if u.turn_consensus == "heading":
        return (-np.pi / cfg.dt_s, np.pi / cfg.dt_s)
    if u.mobility == "patrol":
        return (-u.max_turn_rate_radps, u.max_turn_rate_radps)
    reach = u.turn_rate_spread_radps + TURN_MARGIN_RADPS
    if u.mobility == "flocking":
        reach += u.alignment_gain_radps + u.cohesion_gain_radps
    return (u.initial_turn_rate_radps - reach, u.initial_turn_rate_radps + reach)


def _turns(steps: np.ndarray) -> np.ndarray:
    """Horizontal heading change between consecutive steps (..., T-1) rad, for steps (..., T, 3)."""
    planar = steps[..., 0] + 1j * steps[..., 1]
    return np.angle(planar[..., 1:] * np.conj(planar[..., :-1]))


#: swarms checked at a time by :func:`violations` (its temporaries stay in cache)
VIOLATIONS_CHUNK = 128


def violations(start: np.ndarray, forecast: np.ndarray, limits: PhysicalLimits, backend: str | None = None) -> np.ndarray:
    """Which UAV forecasts break the bounds: bool (B, L).

    ``start`` (B, L, 3) m is the position the forecast starts from (the track's
    last one); ``forecast`` (B, T, L, 3) m. A heading change beyond the bound is a
    cosine below the bound's (no angle computed). With the numba backend
    (``covert_env.kernels.BACKEND``, or ``backend``) and float64 arrays, one compiled
    pass per UAV (:mod:`predictors.tracking._limit_kernels`, the same flags); else numpy,
    along the horizon, ``VIOLATIONS_CHUNK`` swarms at a time."""
    compiled = _compiled(backend)  # (checks the name either way)
    if compiled is not None and forecast.dtype == np.float64 and start.dtype == np.float64:
        out = np.empty(forecast.shape[0:1] + forecast.shape[2:3], dtype=bool)
        compiled.violations(start, forecast, (limits.max_step_m * (1.0 + TOLERANCE)) ** 2,
                            (MIN_TURN_STEP_FRACTION * limits.max_step_m) ** 2, _cos_bound(limits), out)
        return out
    n = VIOLATIONS_CHUNK
    if len(forecast) <= n:
        return _violations(start, forecast, limits)
    return np.concatenate([_violations(start[i : i + n], forecast[i : i + n], limits) for i in range(0, len(forecast), n)])


def _compiled(backend: str | None):
    """The compiled bound check's module for ``backend`` "numba" (None: the env's backend), or None."""
    from covert_env import kernels

    if kernels.check_backend(backend) != "numba":
        return None
    try:
        from predictors.tracking import _limit_kernels
    except ImportError:  # numba missing: the numpy check (the env's kernels warn about it)
        return None
    return _limit_kernels


def _cos_bound(limits: PhysicalLimits) -> float:
    """The cosine below which a heading change between two steps breaks the turn bound."""
    return float(np.cos(min(limits.max_turn_rad * (1.0 + TOLERANCE), np.pi)))


def _violations(start: np.ndarray, forecast: np.ndarray, limits: PhysicalLimits) -> np.ndarray:
    B, T, L, _ = forecast.shape
    f = forecast.transpose(0, 2, 3, 1)  # (B, L, 3, T) view: time last
    steps = np.empty((B, L, 3, T))
    np.subtract(f[..., 0], start, out=steps[..., 0])
    np.subtract(f[..., 1:], f[..., :-1], out=steps[..., 1:])
    planar = steps[:, :, 0] ** 2
    planar += steps[:, :, 1] ** 2
    full = planar + steps[:, :, 2] ** 2
    too_fast = (full > (limits.max_step_m * (1.0 + TOLERANCE)) ** 2).any(axis=-1)
    if T < 2:
        return too_fast
    long_enough = full > (MIN_TURN_STEP_FRACTION * limits.max_step_m) ** 2
    both = long_enough[..., 1:] & long_enough[..., :-1]
    dot = steps[:, :, 0, 1:] * steps[:, :, 0, :-1]
    dot += steps[:, :, 1, 1:] * steps[:, :, 1, :-1]
    bound = _cos_bound(limits)
    too_sharp = (both & (dot < bound * np.sqrt(planar[..., 1:] * planar[..., :-1]))).any(axis=-1)
    return too_fast | too_sharp


def project(start: np.ndarray, forecast: np.ndarray, limits: PhysicalLimits) -> np.ndarray:
    """The forecast with every step shortened to the speed bound and every heading change
    between steps with a heading clipped to the turn bound (B, T, L, 3) m: the headings are
    rebuilt from the first step's by the clipped changes, so a lawful forecast is unchanged."""
    path = np.concatenate([start[:, None], forecast], axis=1)
    steps = np.diff(path, axis=1)  # (B, T, L, 3)
    length = np.sqrt((steps**2).sum(axis=-1))
    steps = steps * np.minimum(1.0, limits.max_step_m / np.maximum(length, 1e-300))[..., None]
    planar = steps[..., 0] + 1j * steps[..., 1]
    if steps.shape[1] > 1:
        long_enough = length > MIN_TURN_STEP_FRACTION * limits.max_step_m
        ok = long_enough[:, 1:] & long_enough[:, :-1]
        turn = np.angle(planar[:, 1:] * np.conj(planar[:, :-1]))
        turn = np.where(ok, np.clip(turn, -limits.max_turn_rad, limits.max_turn_rad), turn)
        heading = np.angle(planar[:, :1]) + np.concatenate([np.zeros_like(turn[:, :1]), np.cumsum(turn, axis=1)], axis=1)
        planar = np.abs(planar) * np.exp(1j * heading)
    out = np.stack([planar.real, planar.imag, steps[..., 2]], axis=-1)
    return start[:, None] + np.cumsum(out, axis=1)
