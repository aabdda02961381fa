"""A fourth set of swarm models that no shipped forecaster was trained on (written in round 16,
after every forecaster and blend had been chosen, and evaluated once, as it stands here).

A behaviours file for ``covert-uav eval-family --behaviours`` (``MEMBERS`` and
``simulate_flight(member, L, steps, rng)``; see :mod:`predictors.evaluation.behaviours`), at the
package's physical scale (20 m/s, 300 m, step 0.1 s, turn rate clipped to +-0.3 rad/s, by
:func:`predictors.training.families.fly_controlled`), steered by rules that are in neither the
training family nor the first three sets:

=============  =======  =====  =====  ==========================================================
model          coupled  exact  drift  behaviour
=============  =======  =====  =====  ==========================================================
figure8        no       no     no     figure eights: a full circle one way, then one the other
spiral         no       no     yes    each turn rate ramps slowly between two values and back
poisson_turns  no       no     no     constant turns, each switched to a new one at random times
mill           yes      no     no     milling: circling the swarm's own centroid at one radius
avoid_patrol   yes      no     no     own four-waypoint circuits, turning hard away from a UAV
                                      within reach
=============  =======  =====  =====  ==========================================================

Run (results: ``docs/results/heldout4_sensed.json``, tables in ``docs/predictors.md``)::

    covert-uav eval-family --behaviours benchmarks/heldout_swarms_4.py --noise-levels 0,1,5 \\
        --predictors constant_turn,gkae+tracker,kae+tracker,gkae,constant_velocity+tracker \\
        --out docs/results/heldout4_sensed.json

Flight parameters are drawn per flight from the one ``rng``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covert_env.config import make_config
from covert_env.validation import check_choice
from predictors.training.families import fly_controlled, start_state, wrap_angle

CONFIG = make_config("paper")
MAX_TURN_RATE_RADPS = CONFIG.uav.max_turn_rate_radps
SPEED_MPS = CONFIG.uav.uav_speed_mps


@dataclass(frozen=True)
class Model:
    name: str
    coupled: bool
    constant_turn_exact: bool
    description: str
    drift: bool = False


MEMBERS = {m.name: m for m in (
    Model("figure8", False, False, "alternating full circles left and right"),
    Model("spiral", False, False, "turn rates ramping slowly between two values", drift=True),
    Model("poisson_turns", False, False, "constant turns switching at random times"),
    Model("mill", True, False, "circling the swarm's own centroid at one radius"),
    Model("avoid_patrol", True, False, "own waypoint circuits, turning away from UAVs within reach"),
)}


def _figure8(L, rng, s):
    w = rng.uniform(0.5, 1.0, L) * MAX_TURN_RATE_RADPS * rng.choice([-1.0, 1.0], L)
    left = rng.uniform(0, 2 * np.pi, L)  # radians left of the current circle

    def control(state, t):
        left[:] -= np.abs(w) * CONFIG.dt_s
        flip = left <= 0
        w[flip] *= -1
        left[flip] += 2 * np.pi
        return w.copy()

    return control


def _spiral(L, rng, s):
    w0 = rng.uniform(-1, 1, L) * MAX_TURN_RATE_RADPS
    w1 = rng.uniform(-1, 1, L) * MAX_TURN_RATE_RADPS
    ramp = rng.uniform(600, 1500)  # steps from one rate to the other

    def control(state, t):
        f = (t % (2 * ramp)) / ramp
        f = np.where(f > 1, 2 - f, f)
        return w0 + (w1 - w0) * f

    return control


def _poisson_turns(L, rng, s):
    w = rng.uniform(-1, 1, L) * MAX_TURN_RATE_RADPS
    mean_steps = rng.uniform(200, 600)  # steps between a UAV's switches, on average

    def control(state, t):
        switch = rng.random(L) < 1.0 / mean_steps
        w[switch] = rng.uniform(-1, 1, switch.sum()) * MAX_TURN_RATE_RADPS
        return w.copy()

    return control


def _mill(L, rng, s):
    radius = rng.uniform(200, 500)
    sense = rng.choice([-1.0, 1.0])
    gain = rng.uniform(0.3, 1.0)

    def control(state, t):
        dx, dy = state.x - state.x.mean(), state.y - state.y.mean()
        dist = np.hypot(dx, dy)
        course = np.arctan2(dy, dx) + sense * (np.pi / 2 + np.arctan(1.5 * (dist - radius) / radius))
        return sense * SPEED_MPS / radius + gain * wrap_angle(course - state.phi)

    return control


def _avoid_patrol(L, rng, s):
    n = 4
    waypoints = CONFIG.area_m / 2 + rng.uniform(-800, 800, (L, n, 2))
    idx = np.zeros(L, int)
    reach = rng.uniform(150, 350)
    gain = rng.uniform(0.5, 1.5)
    rows = np.arange(L)

    def control(state, t):
        target = waypoints[rows, idx]
        dx, dy = target[:, 0] - state.x, target[:, 1] - state.y
        reached = np.hypot(dx, dy) < 60
        idx[reached] = (idx[reached] + 1) % n
        command = gain * wrap_angle(np.arctan2(dy, dx) - state.phi)
        ddx, ddy = state.x[:, None] - state.x[None], state.y[:, None] - state.y[None]  # from j to i
        d = np.hypot(ddx, ddy)
        np.fill_diagonal(d, np.inf)
        j = d.argmin(1)
        away = np.arctan2(ddy[rows, j], ddx[rows, j])
        return np.where(d[rows, j] < reach, 2.0 * wrap_angle(away - state.phi), command)

    return control


_CONTROLLERS = {"figure8": _figure8, "spiral": _spiral, "poisson_turns": _poisson_turns, "mill": _mill,
                "avoid_patrol": _avoid_patrol}
_SPREAD = {"mill": 0.5, "avoid_patrol": 0.6}


def simulate_flight(member: str, num_uavs: int, steps: int, rng: np.random.Generator,
                    warmup_steps: int = 50) -> np.ndarray:
    """Positions (steps, L, 3) m of one flight of ``member``, after ``warmup_steps`` flown and dropped."""
    if member not in MEMBERS:
        check_choice("member", member, sorted(MEMBERS))
    state = start_state(CONFIG, num_uavs, rng, _SPREAD.get(member, 1.0))
    return fly_controlled(CONFIG, state, warmup_steps + steps, _CONTROLLERS[member](num_uavs, rng, state))[warmup_steps:]
