"""UAV motion pinned by hand (docs/model.md section 2): one step of each model from a state
set by hand, the neighbour rule at exactly D, and three behaviours (cohesion gathers a
swarm, patrol reaches its waypoints, wind displaces by its vector). Through the public
swarm API (:class:`covert_env.mobility.UAVSwarm`, :func:`simulate_trajectory`)."""

from __future__ import annotations

import numpy as np
import pytest

from covert_env.config import make_config
from covert_env.mobility import UAVSwarm, simulate_trajectory

DT, V = 0.1, 20.0


def swarm_at(config, x, y, phi, omega, waypoints=None) -> UAVSwarm:
    s = UAVSwarm(config, np.full(2, config.area_m / 2.0), np.random.default_rng(0))
    s.x, s.y, s.phi, s.omega = np.array(x, float), np.array(y, float), np.array(phi, float), np.array(omega, float)
    if waypoints is not None:
        s.waypoints = np.array(waypoints, float)
    return s


def wrap(a):
    return np.angle(np.exp(1j * a))


# --------------------------------------------------------------- one step by hand (M06 F22-F25)

def test_one_flocking_step_by_hand():
    ka, kc, wind, wdir = 0.2, 0.3, 2.0, 0.7
    cfg = make_config("flocking", num_uavs=4, alignment_gain_radps=ka, cohesion_gain_radps=kc, neighbour_distance_m=500.0,
                      wind_speed_mps=wind, wind_direction_rad=wdir)
    x, y = np.array([1000.0, 1300.0, 1100.0, 3000.0]), np.array([1000.0, 1050.0, 1400.0, 3000.0])  # UAV 3 is alone
    phi, omega = np.array([0.3, 2.0, -1.0, 1.1]), np.array([0.1, -0.2, 0.4, 0.25])
    s = swarm_at(cfg, x, y, phi, omega)
    s.step()
    adj = (np.hypot(x[:, None] - x[None], y[:, None] - y[None]) <= 500.0) & ~np.eye(4, dtype=bool)
    assert adj[:3, :3].sum() == 6 and not adj[3].any()
    new_phi, new_omega = np.empty(4), np.empty(4)
    for l in range(4):
        k = np.flatnonzero(adj[l])
        group = np.r_[l, k]
        new_omega[l] = omega[group].mean()  # consensus over l and its neighbours
        if len(k):
            bearing = np.arctan2(y[k].mean() - y[l], x[k].mean() - x[l])
            u = ka * np.sin(phi[k] - phi[l]).mean() + kc * np.sin(bearing - phi[l])
        else:
            u = 0.0  # no neighbours, no steering
        new_phi[l] = phi[l] + DT * (new_omega[l] + u)
    np.testing.assert_allclose(s.omega, new_omega, rtol=1e-13)
    np.testing.assert_allclose(s.phi, new_phi, rtol=1e-13)
    np.testing.assert_allclose(s.x, x + DT * (V * np.cos(phi) + wind * np.cos(wdir)), rtol=1e-13)  # the previous heading
    np.testing.assert_allclose(s.y, y + DT * (V * np.sin(phi) + wind * np.sin(wdir)), rtol=1e-13)


def test_one_patrol_step_by_hand():
    ka, wmax = 0.4, 0.3
    cfg = make_config("patrol", num_uavs=3, alignment_gain_radps=ka, max_turn_rate_radps=wmax, neighbour_distance_m=400.0)
    x, y = np.array([2500.0, 2600.0, 2400.0]), np.array([2500.0, 2450.0, 2700.0])
    phi = np.array([0.0, 0.2, -2.0])
    waypoints = np.array([[2800.0, 2520.0], [2300.0, 2000.0], [2200.0, 2500.0]])
    s = swarm_at(cfg, x, y, phi, np.zeros(3), waypoints)
    s.step()
    adj = (np.hypot(x[:, None] - x[None], y[:, None] - y[None]) <= 400.0) & ~np.eye(3, dtype=bool)
    error = wrap(np.arctan2(waypoints[:, 1] - y, waypoints[:, 0] - x) - phi)
    align = np.array([np.sin(phi[adj[l]] - phi[l]).mean() if adj[l].any() else 0.0 for l in range(3)])
    omega = np.clip(error + ka * align, -wmax, wmax)
    assert abs(error[0] + ka * align[0]) < wmax < abs(error[1] + ka * align[1])  # one free, one at the bound
    np.testing.assert_allclose(s.omega, omega, rtol=1e-13)
    np.testing.assert_allclose(s.phi, phi + DT * omega, rtol=1e-13)


def test_a_uav_exactly_d_away_is_a_neighbour():
    cfg = make_config("flocking", num_uavs=2, neighbour_distance_m=400.0)
    s = swarm_at(cfg, [1000.0, 1400.0], [2000.0, 2000.0], [0.0, 0.0], [0.0, 0.0])
    assert s.neighbours()[0, 1] and s.neighbours()[1, 0]
    s.x = np.array([1000.0, np.nextafter(1400.0, 2000.0)])
    assert not s.neighbours()[0, 1]


# ------------------------------------------------------------------------ behaviours (M06 M08 F26)

def spread(track: np.ndarray) -> np.ndarray:
    """Mean distance to the swarm's centroid, per step."""
    xy = track[..., :2]
    return np.linalg.norm(xy - xy.mean(axis=1, keepdims=True), axis=-1).mean(axis=1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_flocking_cohesion_gathers_the_swarm(seed):
    common = dict(alignment_gain_radps=0.0, turn_rate_spread_radps=0.0, neighbour_distance_m=1e4)
    gathered = simulate_trajectory(make_config("flocking", cohesion_gain_radps=0.3, **common), 1000, np.random.default_rng(seed))
    free = simulate_trajectory(make_config("flocking", cohesion_gain_radps=0.0, **common), 1000, np.random.default_rng(seed))
    start = spread(gathered[:1])[0]
    assert start == spread(free[:1])[0]
    assert spread(gathered[-300:]).mean() < 0.6 * start
    assert spread(free[-300:]).mean() > 2.0 * start


def test_patrol_reaches_its_waypoints():
    cfg = make_config("patrol", num_uavs=4)
    s = UAVSwarm(cfg, np.full(2, cfg.area_m / 2.0), np.random.default_rng(3))
    reached, closing = 0, []
    for _ in range(1500):
        before = s.waypoints.copy()
        d0 = np.hypot(*(before - np.stack([s.x, s.y], -1)).T)
        s.step()
        changed = (s.waypoints != before).any(axis=1)
        reached += int(changed.sum())
        d1 = np.hypot(*(s.waypoints - np.stack([s.x, s.y], -1)).T)
        closing.append((d1 < d0)[~changed])
        assert np.all(d0[changed] <= cfg.uav.waypoint_radius_m)  # a new waypoint only on arrival
    assert reached >= 20
    assert np.concatenate(closing).mean() > 0.8  # most steps bring a UAV closer to its waypoint


@pytest.mark.parametrize("mobility", ["paper", "flocking"])
def test_wind_displaces_every_uav_by_its_vector(mobility):
    """Headings never depend on absolute positions, so wind adds exactly t dt v_w (cos, sin)."""
    steps, w, direction = 400, 3.0, 1.0
    calm = simulate_trajectory(make_config(mobility, wind_speed_mps=0.0), steps, np.random.default_rng(5))
    windy = simulate_trajectory(make_config(mobility, wind_speed_mps=w, wind_direction_rad=direction), steps,
                                np.random.default_rng(5))
    t = np.arange(steps)[:, None] * DT
    np.testing.assert_allclose(windy[..., 0] - calm[..., 0], t * w * np.cos(direction) * np.ones(4), atol=1e-8)
    np.testing.assert_allclose(windy[..., 1] - calm[..., 1], t * w * np.sin(direction) * np.ones(4), atol=1e-8)
