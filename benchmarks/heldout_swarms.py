"""Swarm models that no shipped forecaster was trained on, for judging generalisation.

A behaviours file for ``covert-uav eval-family --behaviours`` (``MEMBERS`` and
``simulate_flight(member, L, steps, rng)``). Every model flies fixed-wing UAVs at
the paper preset's scale exactly as the training family does (constant speed
20 m/s, altitude 300 m, step 0.1 s, turn rate clipped to +-0.3 rad/s, by
:func:`predictors.training.families.fly_controlled`), but steers by a rule that
is not in the family (:mod:`predictors.training.families`):

============  =======  =====  =====================================================
model         coupled  exact  behaviour
============  =======  =====  =====================================================
tight_orbits  no       yes    constant turn rates near the bound (60-100%), one sign
weave         no       no     S-turns: sinusoidal turn rates, periods 15-60 s
waypoints     no       no     each UAV flies to random waypoints (proportional heading)
vicsek        yes      no     every few s: steer to the neighbours' mean heading + noise
chase         yes      no     UAVs pursue points around one drifting evader
ring          yes      no     a common moving orbit, UAVs spreading to equal spacing
abreast       yes      no     a line abreast behind a leader flying piecewise turns
============  =======  =====  =====================================================

Run (results: ``docs/results/heldout_sensed.json``, tables in ``docs/predictors.md``)::

    covert-uav eval-family --behaviours benchmarks/heldout_swarms.py --noise-levels 0,1,5 \\
        --predictors constant_turn,gkae+tracker,kae+tracker,gkae --out docs/results/heldout_sensed.json

(about 2 minutes on one idle core).

Flight parameters (gains, periods, distances) are drawn per flight from the one
``rng``, so each model is a family of swarms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covert_env.config import make_config
from covert_env.validation import check_choice
from predictors.training.families import SwarmState, fly_controlled, neighbours, start_state, wrap_angle

CONFIG = make_config("paper")
MAX_TURN_RATE_RADPS = CONFIG.uav.max_turn_rate_radps


@dataclass(frozen=True)
class Model:
    name: str
    coupled: bool
    constant_turn_exact: bool
    description: str
    drift: bool = False


MEMBERS = {m.name: m for m in (
    Model("tight_orbits", False, True, "constant turn rates near the bound, one sign per swarm"),
    Model("weave", False, False, "sinusoidal turn rates (S-turns)"),
    Model("waypoints", False, False, "random waypoints, proportional heading control"),
    Model("vicsek", True, False, "steer to the neighbours' mean heading plus noise, every few s"),
    Model("chase", True, False, "pursue points around one drifting evader"),
    Model("ring", True, False, "a shared moving orbit at equal spacing"),
    Model("abreast", True, False, "line abreast behind a piecewise-turning leader"),
)}


def _tight_orbits(L, rng, s):
    w = np.sign(rng.uniform(-1, 1)) * rng.uniform(0.6, 1.0, L) * MAX_TURN_RATE_RADPS
    return lambda state, t: w


def _weave(L, rng, s):
    amp = rng.uniform(0.3, 1.0, L) * MAX_TURN_RATE_RADPS
    period = rng.uniform(15.0, 60.0, L)  # s
    phase = rng.uniform(0.0, 2 * np.pi, L)
    bias = rng.uniform(-0.2, 0.2, L) * MAX_TURN_RATE_RADPS
    return lambda state, t: bias + amp * np.sin(2 * np.pi * t * CONFIG.dt_s / period + phase)


def _waypoints(L, rng, s):
    half, centre = CONFIG.uav.surveillance_zone_m, CONFIG.area_m / 2.0
    gain = rng.uniform(0.3, 1.5, L)  # 1/s

    def draw(n):
        return centre + rng.uniform(-half, half, (n, 2))

    goal = draw(L)

    def control(state, t):
        d = goal - np.stack([state.x, state.y], 1)
        reached = np.hypot(d[:, 0], d[:, 1]) < 80.0
        if reached.any():
            goal[reached] = draw(int(reached.sum()))
            d = goal - np.stack([state.x, state.y], 1)
        return gain * wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - state.phi)

    return control


def _vicsek(L, rng, s):
    """Every ``period`` s each UAV picks the neighbours' mean heading plus a random angle, then steers to it."""
    radius, gain = rng.uniform(300.0, 1200.0), rng.uniform(0.2, 1.0)
    eta = rng.uniform(0.3, 1.2)  # rad: half-width of the random angle
    period = int(round(rng.uniform(2.0, 8.0) / CONFIG.dt_s))
    offset = rng.integers(0, period, L)  # each UAV on its own clock
    goal = s.phi.copy()

    def control(state, t):
        due = (t + offset) % period == 0
        if due.any():
            adj = neighbours(state, radius) | np.eye(L, dtype=bool)
            mean = np.arctan2(adj @ np.sin(state.phi), adj @ np.cos(state.phi))
            goal[due] = mean[due] + rng.uniform(-eta, eta, int(due.sum()))
        return gain * wrap_angle(goal - state.phi)

    return control


def _chase(L, rng, s):
    evader = int(rng.integers(L))
    tau, sigma = rng.uniform(10.0, 40.0), rng.uniform(0.3, 0.8) * MAX_TURN_RATE_RADPS
    a = np.exp(-CONFIG.dt_s / tau)
    w = np.array(rng.normal(0.0, sigma))
    gain, lead = rng.uniform(0.3, 1.0), rng.uniform(0.0, 10.0)  # 1/s, s of lead
    standoff = rng.uniform(50.0, 300.0, L)  # m: each chaser aims at its own point around the evader
    angle = rng.uniform(0.0, 2 * np.pi, L)
    v = CONFIG.uav.uav_speed_mps

    def control(state, t):
        w[...] = a * w + sigma * np.sqrt(1 - a * a) * rng.standard_normal()
        tx = state.x[evader] + lead * v * np.cos(state.phi[evader]) + standoff * np.cos(angle)
        ty = state.y[evader] + lead * v * np.sin(state.phi[evader]) + standoff * np.sin(angle)
        out = gain * wrap_angle(np.arctan2(ty - state.y, tx - state.x) - state.phi)
        out[evader] = w
        return out

    return control


def _ring(L, rng, s):
    radius = rng.uniform(250.0, 600.0)
    sense = np.sign(rng.uniform(-1, 1))
    centre = np.array([s.x.mean(), s.y.mean()])
    vel = rng.normal(0.0, 2.0, 2)  # m/s drift of the orbit's centre
    k_radial, k_spacing = rng.uniform(0.5, 1.5), rng.uniform(0.05, 0.3)
    v = CONFIG.uav.uav_speed_mps

    def control(state, t):
        centre[:] += vel * CONFIG.dt_s
        dx, dy = state.x - centre[0], state.y - centre[1]
        dist, bearing = np.hypot(dx, dy), np.arctan2(dy, dx)
        course = bearing + sense * (np.pi / 2 + np.arctan(k_radial * (dist - radius) / radius))
        # spread to equal spacing: speed up (cut inside) when the gap ahead is larger than the one behind
        gaps = (sense * (bearing[None] - bearing[:, None])) % (2 * np.pi)
        np.fill_diagonal(gaps, np.inf)
        ahead = gaps.min(1)
        behind = ((-sense * (bearing[None] - bearing[:, None])) % (2 * np.pi))
        np.fill_diagonal(behind, np.inf)
        spacing = np.where(np.isfinite(ahead), ahead - behind.min(1), 0.0) if L > 1 else np.zeros(L)
        return sense * v / radius + wrap_angle(course - state.phi) + sense * k_spacing * spacing

    return control


def _abreast(L, rng, s):
    leader = int(rng.integers(L))
    hold = rng.uniform(5.0, 25.0)  # s between the leader's turn switches
    w_lead = np.array(rng.uniform(-1, 1) * MAX_TURN_RATE_RADPS)
    spacing, gain = rng.uniform(80.0, 250.0), rng.uniform(0.4, 1.2)
    slot = np.arange(L) - leader  # lateral slot index, the leader at 0
    v = CONFIG.uav.uav_speed_mps

    def control(state, t):
        if rng.random() < CONFIG.dt_s / hold:
            w_lead[...] = rng.uniform(-1, 1) * MAX_TURN_RATE_RADPS
        c, si = np.cos(state.phi[leader]), np.sin(state.phi[leader])
        ahead = 4.0 * v  # aim 4 s ahead of the slot
        sx = state.x[leader] - slot * spacing * si + ahead * c
        sy = state.y[leader] + slot * spacing * c + ahead * si
        out = gain * wrap_angle(np.arctan2(sy - state.y, sx - state.x) - state.phi)
        out[leader] = w_lead
        return out

    return control


_CONTROLLERS = {"tight_orbits": _tight_orbits, "weave": _weave, "waypoints": _waypoints, "vicsek": _vicsek,
                "chase": _chase, "ring": _ring, "abreast": _abreast}
_SPREAD = {"vicsek": 0.6, "chase": 0.5, "ring": 0.5, "abreast": 0.3}


def simulate_flight(member: str, num_uavs: int, steps: int, rng: np.random.Generator,
                    warmup_steps: int = 50) -> np.ndarray:
    """Positions (steps, L, 3) m of one flight of ``member``, after ``warmup_steps`` flown and dropped."""
    if member not in MEMBERS:
        check_choice("member", member, sorted(MEMBERS))
    state: SwarmState = start_state(CONFIG, num_uavs, rng, _SPREAD.get(member, 1.0))
    if member in ("vicsek", "abreast"):
        state.phi = rng.normal(rng.uniform(0, 2 * np.pi), 0.4, num_uavs)  # set off roughly together
    control = _CONTROLLERS[member](num_uavs, rng, state)
    return fly_controlled(CONFIG, state, warmup_steps + steps, control)[warmup_steps:]
