"""A second set of swarm models that no shipped forecaster was trained on (written in round 8,
after every shipped model and gate was fitted, and not used to choose anything).

A behaviours file for ``covert-uav eval-family --behaviours``, like
``benchmarks/heldout_swarms.py`` (``MEMBERS`` and ``simulate_flight(member, L, steps, rng)``),
at the same physical scale (20 m/s, 300 m, step 0.1 s, turn rate clipped to +-0.3 rad/s, by
:func:`predictors.training.families.fly_controlled`) and steered by rules that are neither in
the training family nor in the first held-out set:

=======  =======  =====  ===============================================================
model    coupled  exact  behaviour
=======  =======  =====  ===============================================================
zigzag   no       no     bang-bang turns: each UAV's turn rate flips sign every 4-15 s
boids    yes      no     separation, alignment and cohesion with continuous steering
                         (a swarm that settles into nearly straight common flight)
trail    yes      no     a column: each UAV steers to a point behind the one ahead, the
                         head flies piecewise-constant turns
escort   yes      no     stations on a circle around a lead UAV whose turn rate drifts
=======  =======  =====  ===============================================================

Run (results: ``docs/results/heldout2_sensed.json``, tables in ``docs/predictors.md``)::

    covert-uav eval-family --behaviours benchmarks/heldout_swarms_2.py --noise-levels 0,1,5 \\
        --predictors constant_turn,gkae+tracker,kae+tracker,gkae,constant_velocity+tracker \\
        --out docs/results/heldout2_sensed.json

(about 30 s on one idle core). Flight parameters are drawn per flight from the one ``rng``.
"""

from __future__ import annotations

import numpy as np

from covert_env.config import make_config
from covert_env.validation import check_choice
from predictors.training.families import Member, fly_controlled, start_state, wrap_angle

CONFIG = make_config("paper")
MAX_TURN_RATE_RADPS = CONFIG.uav.max_turn_rate_radps

#: the family's member record (name, coupled, constant_turn_exact, description): none drifts
MEMBERS = {m.name: m for m in (
    Member("zigzag", False, False, "bang-bang turns, the sign flipping every 4-15 s"),
    Member("boids", True, False, "separation, alignment and cohesion, continuous steering"),
    Member("trail", True, False, "a column following a piecewise-turning head"),
    Member("escort", True, False, "stations on a circle around a lead UAV whose turn rate drifts"),
)}


def _zigzag(L, rng, s):
    amp = rng.uniform(0.4, 1.0, L) * MAX_TURN_RATE_RADPS
    period = rng.uniform(8.0, 30.0, L) / CONFIG.dt_s  # steps per full cycle (two flips)
    phase = rng.uniform(0.0, 1.0, L)
    return lambda state, t: amp * np.where((t / period + phase) % 1.0 < 0.5, 1.0, -1.0)


def _boids(L, rng, s):
    r_sep, r_near = rng.uniform(60.0, 150.0), rng.uniform(400.0, 1200.0)  # m
    k_sep, k_align, k_cohere = rng.uniform(0.5, 2.0), rng.uniform(0.3, 1.2), rng.uniform(0.2, 1.0)

    def control(state, t):
        pos = np.stack([state.x, state.y], 1)
        d = pos[None] - pos[:, None]  # d[i, j]: from i to j
        dist = np.hypot(d[..., 0], d[..., 1])
        np.fill_diagonal(dist, np.inf)
        near, close = dist < r_near, dist < r_sep
        heading = np.stack([np.cos(state.phi), np.sin(state.phi)], 1)
        align = (near[..., None] * heading[None]).sum(1)
        cohere = (near[..., None] * d).sum(1) / np.maximum(near.sum(1), 1)[:, None] / r_near
        separate = -(close[..., None] * d / np.maximum(dist, 1.0)[..., None]).sum(1)
        want = heading + k_align * align + k_cohere * cohere + k_sep * separate
        return 0.8 * wrap_angle(np.arctan2(want[:, 1], want[:, 0]) - state.phi)

    return control


def _trail(L, rng, s):
    hold = rng.uniform(5.0, 25.0)  # s between the head's turn switches
    w_head = np.array(rng.uniform(-1, 1) * MAX_TURN_RATE_RADPS)
    gap, gain = rng.uniform(60.0, 200.0), rng.uniform(0.4, 1.2)

    def control(state, t):
        if rng.random() < CONFIG.dt_s / hold:
            w_head[...] = rng.uniform(-1, 1) * MAX_TURN_RATE_RADPS
        ahead_phi = np.roll(state.phi, 1)
        tx = np.roll(state.x, 1) - gap * np.cos(ahead_phi)
        ty = np.roll(state.y, 1) - gap * np.sin(ahead_phi)
        out = gain * wrap_angle(np.arctan2(ty - state.y, tx - state.x) - state.phi)
        out[0] = w_head
        return out

    return control


def _escort(L, rng, s):
    tau, sigma = rng.uniform(10.0, 40.0), rng.uniform(0.2, 0.6) * MAX_TURN_RATE_RADPS
    a = np.exp(-CONFIG.dt_s / tau)
    w = np.array(rng.normal(0.0, sigma))  # the lead's turn rate, an Ornstein-Uhlenbeck process
    radius, gain = rng.uniform(150.0, 400.0), rng.uniform(0.3, 1.0)
    station = 2 * np.pi * np.arange(L) / max(L - 1, 1)

    def control(state, t):
        w[...] = a * w + sigma * np.sqrt(1 - a * a) * rng.standard_normal()
        course = state.phi[0]
        tx = state.x[0] + radius * np.cos(course + station) + 80.0 * np.cos(course)
        ty = state.y[0] + radius * np.sin(course + station) + 80.0 * np.sin(course)
        out = gain * wrap_angle(np.arctan2(ty - state.y, tx - state.x) - state.phi)
        out[0] = w
        return out

    return control


_CONTROLLERS = {"zigzag": _zigzag, "boids": _boids, "trail": _trail, "escort": _escort}
_SPREAD = {"boids": 0.6, "trail": 0.3, "escort": 0.4}


def simulate_flight(member: str, num_uavs: int, steps: int, rng: np.random.Generator,
                    warmup_steps: int = 50) -> np.ndarray:
    """Positions (steps, L, 3) m of one flight of ``member``, after ``warmup_steps`` flown and dropped."""
    if member not in MEMBERS:
        check_choice("member", member, sorted(MEMBERS))
    state = start_state(CONFIG, num_uavs, rng, _SPREAD.get(member, 1.0))
    if member != "zigzag":
        state.phi = rng.normal(rng.uniform(0, 2 * np.pi), 0.4, num_uavs)  # set off roughly together
    return fly_controlled(CONFIG, state, warmup_steps + steps, _CONTROLLERS[member](num_uavs, rng, state))[warmup_steps:]
