"""A third set of swarm models that no shipped forecaster was trained on (written in round 9,
while the tracked models were being retrained on a family with two more members, and before
any of them was evaluated: the first two sets had shown which kind of flight the family
lacked, so this one is the set that saw no choice at all).

A behaviours file for ``covert-uav eval-family --behaviours``, like
``benchmarks/heldout_swarms.py`` (``MEMBERS`` and ``simulate_flight(member, L, steps, rng)``),
at the same physical scale (20 m/s, 300 m, step 0.1 s, turn rate clipped to +-0.3 rad/s, by
:func:`predictors.training.families.fly_controlled`) and steered by rules that are in neither
the training family nor the first two sets:

=======  =======  =====  ===============================================================
model    coupled  exact  behaviour
=======  =======  =====  ===============================================================
square   no       no     expanding-square search: straight legs growing every two legs,
                         90-degree turns to one side
relay    yes      no     a chain between a fixed point and a wandering end: each UAV
                         loiters about the midpoint of its two chain neighbours
scatter  yes      no     UAVs push each other apart (1/distance) over a few hundred
                         metres, each with a slow drift of its own
=======  =======  =====  ===============================================================

Run (results: ``docs/results/heldout3_sensed.json``, tables in ``docs/predictors.md``)::

    covert-uav eval-family --behaviours benchmarks/heldout_swarms_3.py --noise-levels 0,1,5 \\
        --predictors constant_turn,gkae+tracker,kae+tracker,gkae,constant_velocity+tracker \\
        --out docs/results/heldout3_sensed.json

Flight parameters are drawn per flight from the one ``rng``.
"""

from __future__ import annotations

import numpy as np

from covert_env.config import make_config
from covert_env.validation import check_choice
from predictors.training.families import Member, fly_controlled, start_state, wrap_angle

CONFIG = make_config("paper")
MAX_TURN_RATE_RADPS = CONFIG.uav.max_turn_rate_radps
SPEED_MPS = CONFIG.uav.uav_speed_mps

#: the family's member record (name, coupled, constant_turn_exact, description)
MEMBERS = {m.name: m for m in (
    Member("square", False, False, "expanding-square search, 90-degree turns to one side"),
    Member("relay", True, False, "a chain loitering between a fixed point and a wandering end"),
    Member("scatter", True, False, "mutual 1/distance repulsion with slow own drift"),
)}


def _square(L, rng, s):
    step_m = rng.uniform(100.0, 300.0, L)  # each two legs grow by this
    leg = rng.uniform(1.0, 4.0, L) * step_m  # metres of the current leg
    rate = rng.uniform(0.6, 1.0, L) * MAX_TURN_RATE_RADPS * rng.choice([-1.0, 1.0], L)
    todo = rng.uniform(0.0, 1.0, L) * leg  # metres left of the current leg (random phase)
    turned = np.full(L, np.nan)  # radians turned in the current corner; nan: on a leg
    legs = np.zeros(L, int)

    def control(state, t):
        w = np.zeros(L)
        on_leg = np.isnan(turned)
        todo[on_leg] -= SPEED_MPS * CONFIG.dt_s
        turned[on_leg & (todo <= 0)] = 0.0
        corner = ~np.isnan(turned)
        w[corner] = rate[corner]
        turned[corner] += np.abs(rate[corner]) * CONFIG.dt_s
        done = corner & (turned >= np.pi / 2)
        turned[done] = np.nan
        legs[done] += 1
        grow = done & (legs % 2 == 0)
        leg[grow] += step_m[grow]
        todo[done] = leg[done]
        return w

    return control


def _relay(L, rng, s):
    anchor = np.array([s.x.mean(), s.y.mean()])
    end = anchor + rng.uniform(-600.0, 600.0, 2)
    end_velocity = rng.normal(0.0, 4.0, 2)  # m/s, the far end's wander
    radius = rng.uniform(120.0, 350.0)
    sense = rng.choice([-1.0, 1.0], L)
    gain = rng.uniform(0.3, 1.0)

    def control(state, t):
        end[:] += end_velocity * CONFIG.dt_s
        end_velocity[:] += rng.normal(0.0, 0.05, 2)
        chain_x = np.concatenate([[anchor[0]], state.x, [end[0]]])
        chain_y = np.concatenate([[anchor[1]], state.y, [end[1]]])
        cx, cy = (chain_x[:-2] + chain_x[2:]) / 2, (chain_y[:-2] + chain_y[2:]) / 2  # midpoints of neighbours
        dx, dy = state.x - cx, state.y - cy
        dist = np.hypot(dx, dy)
        course = np.arctan2(dy, dx) + sense * (np.pi / 2 + np.arctan(1.5 * (dist - radius) / radius))
        return sense * SPEED_MPS / radius + gain * wrap_angle(course - state.phi)

    return control


def _scatter(L, rng, s):
    reach, strength = rng.uniform(300.0, 900.0), rng.uniform(0.5, 2.0)
    tau, sigma = rng.uniform(20.0, 60.0), rng.uniform(0.05, 0.2) * MAX_TURN_RATE_RADPS
    a = np.exp(-CONFIG.dt_s / tau)
    w = rng.normal(0.0, sigma, L)  # own drift: an Ornstein-Uhlenbeck turn rate

    def control(state, t):
        w[:] = a * w + sigma * np.sqrt(1 - a * a) * rng.standard_normal(L)
        dx, dy = state.x[:, None] - state.x[None], state.y[:, None] - state.y[None]  # from j to i
        dist = np.hypot(dx, dy)
        np.fill_diagonal(dist, np.inf)
        push = np.where(dist < reach, 1.0 / np.maximum(dist, 1.0), 0.0) * reach  # 1 at the reach's edge
        px, py = (push * dx / dist).sum(1), (push * dy / dist).sum(1)
        away = np.sin(np.arctan2(py, px) - state.phi) * np.minimum(np.hypot(px, py), 5.0) / 5.0
        return w + strength * 0.3 * away

    return control


_CONTROLLERS = {"square": _square, "relay": _relay, "scatter": _scatter}
_SPREAD = {"relay": 0.5, "scatter": 0.3}


def simulate_flight(member: str, num_uavs: int, steps: int, rng: np.random.Generator,
                    warmup_steps: int = 50) -> np.ndarray:
    """Positions (steps, L, 3) m of one flight of ``member``, after ``warmup_steps`` flown and dropped."""
    if member not in MEMBERS:
        check_choice("member", member, sorted(MEMBERS))
    state = start_state(CONFIG, num_uavs, rng, _SPREAD.get(member, 1.0))
    return fly_controlled(CONFIG, state, warmup_steps + steps, _CONTROLLERS[member](num_uavs, rng, state))[warmup_steps:]
