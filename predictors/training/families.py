"""A family of swarm behaviours for training and judging forecasters (pure numpy).

Every member flies fixed-wing UAVs at the scenario's physical scale: constant
speed (``uav_speed_mps``), constant altitude, step ``dt_s``, and a turn rate
bounded by ``max_turn_rate_radps``. Each step a UAV moves along its heading,
then turns by ``dt * omega`` with omega = clip(command, +-max rate), as in
:mod:`covert_env.mobility`. Members differ only in how omega is commanded:

============  =======  =====  =====================================================
member        coupled  exact  behaviour
============  =======  =====  =====================================================
circles       no       yes    each UAV its own constant turn rate (circles, lines)
drift         no       no     turn rates drift slowly (Ornstein-Uhlenbeck)
piecewise     no       no     turn rates piecewise constant, switched at random
lawnmower     no       no     survey: straight legs and alternating U-turns
racetrack     no       no     patrol: straight legs and same-side U-turns
orbit         no       no     loiter on a circle about a slowly moving point
flock         yes      no     boids: alignment, cohesion, separation + own drift
leader        yes      no     one leader (drift), followers hold slots behind it
column        yes      no     each UAV follows the one ahead of it
consensus     yes      no     random-walk turn rates pulled to the neighbours' mean
mixed         partly   no     a flocking subgroup among independent drifters
avoid         yes      no     independent drifters that turn away when close
flocking      yes      no     covert_env's ``flocking`` preset (its own rate bound)
patrol        yes      no     covert_env's ``patrol`` preset (waypoints, alignment)
transit       no       no     straight legs held with short-lived jitter, rare course changes
convoy        yes      no     stations about the swarm's centroid on a shared transit course
============  =======  =====  =====================================================

"coupled": some UAV's command depends on another UAV's state; "exact":
constant turn forecasts the member exactly. :func:`simulate_flight` takes one
``np.random.Generator`` for everything it draws. Parameters of each flight
(gains, distances, rates) are drawn per flight, so a member is a family of
swarms rather than one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from covert_env.config import ScenarioConfig, make_config
from covert_env.mobility import simulate_trajectory
from covert_env.validation import check_choice, check_integer


@dataclass(frozen=True)
class Member:
    name: str
    coupled: bool  # some UAV steers by another
    constant_turn_exact: bool  # constant turn is the true model
    description: str


MEMBERS: dict[str, Member] = {m.name: m for m in (
    Member("circles", False, True, "independent constant turn rates"),
    Member("drift", False, False, "independent slowly drifting turn rates"),
    Member("piecewise", False, False, "independent piecewise-constant turn rates"),
    Member("lawnmower", False, False, "independent survey legs with alternating U-turns"),
    Member("racetrack", False, False, "independent racetrack patrols"),
    Member("orbit", False, False, "independent loiter about slowly moving points"),
    Member("flock", True, False, "boids with own drift"),
    Member("leader", True, False, "followers hold formation slots behind a drifting leader"),
    Member("column", True, False, "each UAV pursues the one ahead"),
    Member("consensus", True, False, "turn rates converge slowly to the neighbours' mean"),
    Member("mixed", True, False, "a flocking subgroup among independent drifters"),
    Member("avoid", True, False, "independent drifters that turn away from close UAVs"),
    Member("flocking", True, False, "covert_env flocking preset"),
    Member("patrol", True, False, "covert_env patrol preset"),
    Member("transit", False, False, "independent straight legs with short-lived jitter and rare course changes"),
    Member("convoy", True, False, "stations about the swarm's centroid on a shared transit course"),
)}
PRESET_MEMBERS = ("flocking", "patrol")  # flown by covert_env.mobility with the preset's own settings


@dataclass
class SwarmState:
    x: np.ndarray
    y: np.ndarray
    phi: np.ndarray
    omega: np.ndarray


Controller = Callable[[SwarmState, int], np.ndarray]  # state, step -> commanded turn rate (rad/s)


def fly_controlled(cfg: ScenarioConfig, state: SwarmState, steps: int, control: Controller) -> np.ndarray:
    """Positions (steps, L, 3) after each step; rates clipped to the configured bound."""
    v, dt, wmax = cfg.uav.uav_speed_mps, cfg.dt_s, cfg.uav.max_turn_rate_radps
    out = np.empty((steps, len(state.x), 3))
    out[..., 2] = cfg.uav.uav_altitude_m
    for t in range(steps):
        out[t, :, 0], out[t, :, 1] = state.x, state.y
        command = control(state, t)
        state.x = state.x + dt * v * np.cos(state.phi)
        state.y = state.y + dt * v * np.sin(state.phi)
        state.omega = np.clip(command, -wmax, wmax)
        state.phi = state.phi + dt * state.omega
    return out


def start_state(cfg: ScenarioConfig, L: int, rng: np.random.Generator, spread: float = 1.0) -> SwarmState:
    half = spread * cfg.uav.surveillance_zone_m / 2.0
    c = cfg.area_m / 2.0
    return SwarmState(c + rng.uniform(-half, half, L), c + rng.uniform(-half, half, L),
                  rng.uniform(0.0, 2.0 * np.pi, L), np.zeros(L))


def wrap_angle(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def _ornstein_uhlenbeck(rng: np.random.Generator, L: int, dt: float, tau, sigma) -> Callable[[], np.ndarray]:
    """L turn rates, each an Ornstein-Uhlenbeck process (time constant ``tau`` s, stationary std
    ``sigma`` rad/s) started from its stationary law: each call is one step of ``dt`` s."""
    w = rng.normal(0.0, sigma, L)
    a, b = np.exp(-dt / tau), sigma * np.sqrt(1.0 - np.exp(-2.0 * dt / tau))

    def draw() -> np.ndarray:
        nonlocal w
        w = a * w + b * rng.standard_normal(L)
        return w

    return draw


def _drift(cfg: ScenarioConfig, L: int, rng: np.random.Generator) -> Controller:
    """Ornstein-Uhlenbeck turn rate: time constant 10-60 s, stationary std 0.3-0.6 of the bound."""
    tau = rng.uniform(10.0, 60.0, L)
    sigma = rng.uniform(0.3, 0.6, L) * cfg.uav.max_turn_rate_radps
    draw = _ornstein_uhlenbeck(rng, L, cfg.dt_s, tau, sigma)
    return lambda s, t: draw()


def _circles(cfg, L, rng, s):
    w = rng.uniform(-1.0, 1.0, L) * cfg.uav.max_turn_rate_radps
    w[rng.random(L) < 0.15] = 0.0  # some fly straight
    return lambda state, t: w


def _piecewise(cfg, L, rng, s):
    wmax, dt = cfg.uav.max_turn_rate_radps, cfg.dt_s
    mean_hold = rng.uniform(5.0, 30.0)  # s between switches
    w = rng.uniform(-wmax, wmax, L)

    def control(state, t):
        switch = rng.random(L) < dt / mean_hold
        w[switch] = rng.uniform(-wmax, wmax, int(switch.sum()))
        return w

    return control


def _legs(cfg, L, rng, s, alternate: bool):
    """Straight legs of 300-1200 m, then a 180-degree turn at 60-100% of the bound."""
    v, dt, wmax = cfg.uav.uav_speed_mps, cfg.dt_s, cfg.uav.max_turn_rate_radps
    leg = rng.uniform(300.0, 1200.0, L)
    rate = rng.uniform(0.6, 1.0, L) * wmax
    side = rng.choice([-1.0, 1.0], L)
    todo = rng.uniform(0.0, 1.0, L) * leg  # metres of straight flight left (random phase)
    turned = np.full(L, np.nan)  # radians turned so far in the current U-turn; nan: flying straight

    def control(state, t):
        nonlocal side
        w = np.zeros(L)
        straight = np.isnan(turned)
        todo[straight] -= v * dt
        start = straight & (todo <= 0)
        turned[start] = 0.0
        turning = ~np.isnan(turned)
        w[turning] = side[turning] * rate[turning]
        turned[turning] += rate[turning] * dt
        done = turning & (turned >= np.pi)
        turned[done] = np.nan
        todo[done] = leg[done]
        if alternate:
            side = np.where(done, -side, side)
        return w

    return control


def _orbit(cfg, L, rng, s):
    v = cfg.uav.uav_speed_mps
    radius = rng.uniform(150.0, 500.0, L)
    sense = rng.choice([-1.0, 1.0], L)
    centre = np.stack([s.x, s.y], 1) + rng.uniform(-300, 300, (L, 2))
    vel = rng.normal(0.0, 3.0, (L, 2))  # m/s drift of the loiter point
    gain = rng.uniform(0.3, 1.0, L)  # 1/s heading gain

    def control(state, t):
        centre[:] += vel * cfg.dt_s
        d = np.stack([state.x, state.y], 1) - centre
        dist = np.hypot(d[:, 0], d[:, 1])
        bearing = np.arctan2(d[:, 1], d[:, 0])
        course = bearing + sense * (np.pi / 2 + np.arctan(1.5 * (dist - radius) / radius))
        return sense * v / radius + gain * wrap_angle(course - state.phi)

    return control


def neighbours(s: SwarmState, distance_m: float) -> np.ndarray:
    dx, dy = s.x[:, None] - s.x[None], s.y[:, None] - s.y[None]
    adj = dx * dx + dy * dy <= distance_m**2
    np.fill_diagonal(adj, False)
    return adj


def _boids(cfg, rng, members: np.ndarray) -> Callable[[SwarmState], np.ndarray]:
    """Alignment, cohesion and separation among ``members`` (bool mask), gains drawn per flight."""
    D = rng.uniform(250.0, 800.0)
    ka, kc, ks = rng.uniform(0.05, 0.3), rng.uniform(0.02, 0.2), rng.uniform(0.0, 0.3)
    sep = rng.uniform(40.0, 120.0)

    def steer(s: SwarmState) -> np.ndarray:
        adj = neighbours(s, D) & members[None] & members[:, None]
        n = np.maximum(adj.sum(1), 1)
        c, si = np.cos(s.phi), np.sin(s.phi)
        align = ((adj @ si) * c - (adj @ c) * si) / n
        cohesion = np.sin(np.arctan2((adj @ s.y) / n - s.y, (adj @ s.x) / n - s.x) - s.phi)
        close = neighbours(s, sep) & adj
        away = np.sin(np.arctan2(s.y - (close @ s.y) / np.maximum(close.sum(1), 1),
                                 s.x - (close @ s.x) / np.maximum(close.sum(1), 1)) - s.phi)
        u = ka * align + kc * cohesion + ks * np.where(close.any(1), away, 0.0)
        return np.where(adj.any(1), u, 0.0)

    return steer


def _flock(cfg, L, rng, s):
    own, steer = _drift(cfg, L, rng), _boids(cfg, rng, np.ones(L, bool))
    quiet = rng.uniform(0.1, 0.5)  # own drift scaled down: neighbours dominate
    return lambda state, t: quiet * own(state, t) + steer(state)


def _mixed(cfg, L, rng, s):
    members = rng.random(L) < 0.5
    members[rng.choice(L, 2, replace=False)] = True  # at least two flock
    own, steer = _drift(cfg, L, rng), _boids(cfg, rng, members)
    return lambda state, t: np.where(members, 0.3 * own(state, t), own(state, t)) + steer(state)


def _pursuit(cfg, L, rng, s, column: bool):
    """Followers steer to a point (slot) in their target's heading frame; the first UAV drifts."""
    lead = _drift(cfg, L, rng)
    gain = rng.uniform(0.3, 1.2)
    spacing = rng.uniform(60.0, 200.0)
    order = rng.permutation(L)  # who follows whom: index order is arbitrary
    target = np.empty(L, int)
    target[order[0]] = order[0]
    target[order[1:]] = order[:-1] if column else order[0]
    rank = np.empty(L)
    rank[order] = np.arange(L)
    side = np.where(rank % 2 == 1, 1.0, -1.0) * np.ceil(rank / 2)
    back = spacing * (np.ones(L) if column else np.ceil(rank / 2))  # metres behind the target
    lateral = np.zeros(L) if column else spacing * side  # metres to its left

    def control(state, t):
        w = lead(state, t)
        c, si = np.cos(state.phi[target]), np.sin(state.phi[target])
        sx = state.x[target] - back * c - lateral * si + 3 * spacing * c  # slot, plus a look-ahead
        sy = state.y[target] - back * si + lateral * c + 3 * spacing * si
        follow = gain * wrap_angle(np.arctan2(sy - state.y, sx - state.x) - state.phi)
        return np.where(target == np.arange(L), w, follow)

    return control


def _consensus(cfg, L, rng, s):
    wmax, D, eps = cfg.uav.max_turn_rate_radps, rng.uniform(300.0, 1500.0), rng.uniform(0.01, 0.1)
    noise = rng.uniform(0.002, 0.01) * wmax  # rad/s per step: each UAV's own random walk
    w = rng.uniform(-wmax, wmax, L)

    def control(state, t):
        adj = neighbours(state, D)
        n = adj.sum(1)
        w[:] += eps * np.where(n > 0, (adj @ w) / np.maximum(n, 1) - w, 0.0) + noise * rng.standard_normal(L)
        np.clip(w, -wmax, wmax, out=w)
        return w

    return control


def _turn_away(state: SwarmState, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Per UAV, the sine of the bearing away from the centroid of the UAVs within ``radius_m``
    off its heading (a turn command toward it), and whether any UAV is that close."""
    close = neighbours(state, radius_m)
    n = np.maximum(close.sum(1), 1)
    away = np.sin(np.arctan2(state.y - (close @ state.y) / n, state.x - (close @ state.x) / n) - state.phi)
    return away, close.any(1)


def _avoid(cfg, L, rng, s):
    own, radius, gain = _drift(cfg, L, rng), rng.uniform(80.0, 250.0), rng.uniform(0.1, 0.3)

    def control(state, t):
        away, near = _turn_away(state, radius)
        return own(state, t) + gain * np.where(near, away, 0.0)

    return control


class _Course:
    """Courses (one per UAV, or one shared) each held for 30-120 s on average (drawn per
    flight), then changed by 20-120 degrees either way."""

    def __init__(self, cfg, rng, start: np.ndarray):
        self.rng, self.dt, self.c = rng, cfg.dt_s, np.array(start, float)
        self.mean_hold = rng.uniform(30.0, 120.0)

    def step(self) -> np.ndarray:
        change = self.rng.random(self.c.shape) < self.dt / self.mean_hold
        turn = self.rng.choice([-1.0, 1.0], self.c.shape) * np.radians(self.rng.uniform(20.0, 120.0, self.c.shape))
        self.c = np.where(change, wrap_angle(self.c + turn), self.c)
        return self.c


def _jitter(cfg, L, rng) -> Callable[[], np.ndarray]:
    """Short-lived turn-rate noise (Ornstein-Uhlenbeck, time constant 1-4 s, std 5-25% of the
    bound): steering corrections that do not persist."""
    tau, sigma = rng.uniform(1.0, 4.0), rng.uniform(0.05, 0.25) * cfg.uav.max_turn_rate_radps
    return _ornstein_uhlenbeck(rng, L, cfg.dt_s, tau, sigma)


def _transit(cfg, L, rng, s):
    """Each UAV holds its own course (heading gain 0.2-0.6 1/s) with short-lived jitter."""
    course, jitter, gain = _Course(cfg, rng, s.phi), _jitter(cfg, L, rng), rng.uniform(0.2, 0.6)
    return lambda state, t: gain * wrap_angle(course.step() - state.phi) + jitter()


def _convoy(cfg, L, rng, s):
    """A shared course; each UAV steers to its station (its start offset from the centroid, in
    the course's frame) plus a look-ahead along the course, or away from UAVs within 80 m,
    with short-lived jitter."""
    course = _Course(cfg, rng, np.array(np.arctan2(np.sin(s.phi).mean(), np.cos(s.phi).mean())))
    jitter, gain, ahead = _jitter(cfg, L, rng), rng.uniform(0.3, 1.0), rng.uniform(200.0, 600.0)
    c0, s0 = np.cos(course.c), np.sin(course.c)
    dx, dy = s.x - s.x.mean(), s.y - s.y.mean()
    if L > 1:  # stations at least 50 m apart
        gap = np.hypot(dx[:, None] - dx[None], dy[:, None] - dy[None])[np.triu_indices(L, 1)].min()
        spread = max(1.0, 50.0 / max(gap, 1e-9))
        dx, dy = dx * spread, dy * spread
    along, across = c0 * dx + s0 * dy, -s0 * dx + c0 * dy  # stations in the course frame

    def control(state, t):
        c = course.step()
        cc, sc = np.cos(c), np.sin(c)
        tx = state.x.mean() + cc * (along + ahead) - sc * across
        ty = state.y.mean() + sc * (along + ahead) + cc * across
        away, near = _turn_away(state, 80.0)  # and turn away from UAVs within 80 m
        station = gain * wrap_angle(np.arctan2(ty - state.y, tx - state.x) - state.phi)
        return np.where(near, 0.3 * away, station) + jitter()

    return control


_CONTROLLERS = {
    "circles": _circles,
    "drift": lambda cfg, L, rng, s: _drift(cfg, L, rng),
    "piecewise": _piecewise,
    "lawnmower": lambda cfg, L, rng, s: _legs(cfg, L, rng, s, alternate=True),
    "racetrack": lambda cfg, L, rng, s: _legs(cfg, L, rng, s, alternate=False),
    "orbit": _orbit,
    "flock": _flock,
    "leader": lambda cfg, L, rng, s: _pursuit(cfg, L, rng, s, column=False),
    "column": lambda cfg, L, rng, s: _pursuit(cfg, L, rng, s, column=True),
    "consensus": _consensus,
    "mixed": _mixed,
    "avoid": _avoid,
    "transit": _transit,
    "convoy": _convoy,
}
_START_SPREAD = {"flock": 0.5, "leader": 0.3, "column": 0.3, "mixed": 0.5, "avoid": 0.4, "convoy": 0.4}


def simulate_flight(member: str, num_uavs: int, steps: int, rng: np.random.Generator,
                    config: ScenarioConfig | None = None, warmup_steps: int = 50) -> np.ndarray:
    """Positions (steps, L, 3) m of one flight of ``member`` at ``config``'s physical scale
    (default: the paper preset), after ``warmup_steps`` steps that are flown and dropped."""
    if member not in MEMBERS:
        check_choice("member", member, sorted(MEMBERS))
    L = check_integer("num_uavs", num_uavs, minimum=1, maximum=64)
    steps = check_integer("steps", steps, minimum=1, maximum=1_000_000)
    warmup_steps = check_integer("warmup_steps", warmup_steps, minimum=0, maximum=1_000_000)
    cfg = make_config("paper") if config is None else config
    if member in PRESET_MEMBERS:
        preset = make_config(member, num_uavs=L, uav_speed_mps=cfg.uav.uav_speed_mps, uav_altitude_m=cfg.uav.uav_altitude_m,
                             dt_s=cfg.dt_s, area_m=cfg.area_m)
        return simulate_trajectory(preset, warmup_steps + steps, rng)[warmup_steps:]
    state = start_state(cfg, L, rng, _START_SPREAD.get(member, 1.0))
    if member in ("flock", "mixed", "leader", "column", "convoy"):
        state.phi = rng.normal(rng.uniform(0, 2 * np.pi), 0.5, L)  # a swarm sets off roughly together
    control = _CONTROLLERS[member](cfg, L, rng, state)
    return fly_controlled(cfg, state, warmup_steps + steps, control)[warmup_steps:]


def turn_rate_bound(member: str, config: ScenarioConfig | None = None) -> float:
    """The largest |turn rate| (rad/s) a member's flights may reach."""
    cfg = make_config("paper") if config is None else config
    if member in PRESET_MEMBERS:
        u = make_config(member).uav
        if u.mobility == "patrol":
            return u.max_turn_rate_radps
        return abs(u.initial_turn_rate_radps) + u.turn_rate_spread_radps + u.alignment_gain_radps + u.cohesion_gain_radps
    return cfg.uav.max_turn_rate_radps
