"""The model: known answers computed by hand, invariants, and the configuration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.sparse.csgraph import connected_components

from covert_env import channel, make_config
from covert_env.config import PRESETS, ScenarioConfig
from covert_env.mobility import UAVSwarm, simulate_trajectory


# ----------------------------------------------------------- configuration

def test_paper_preset_values():
    c = make_config("paper")
    assert (c.area_m, c.dt_s) == (5000.0, 0.1)
    u = c.uav
    assert (u.num_uavs, u.uav_speed_mps, u.initial_turn_rate_radps) == (4, 20.0, 0.25)
    assert (u.wind_direction_rad, u.wind_speed_mps, u.neighbour_distance_m) == (1e-8, 1e-3, 1e4)
    assert (u.uav_altitude_m, u.mobility, u.turn_consensus) == (300.0, "paper", "turn_rate")
    g = c.ground
    assert (g.num_nodes, g.max_power_w, g.required_links, g.target_snr_db) == (25, 0.1, 5, 10.0)
    assert (g.ground_path_loss_exponent, g.noise_density_dbm_hz, g.bandwidth_hz) == (5.0, -174.0, 1e6)
    assert (g.cluster_side_m, g.fading, g.fading_known) == (250.0, "rayleigh", True)
    assert g.noise_power_w == pytest.approx(10 ** (-144 / 10))  # -114 dBm
    d = c.detection
    assert (d.detection_threshold_w, d.air_path_loss_exponent, d.detector) == (0.5e-6, 2.0, "aggregate")
    assert c.sensing.prediction_horizon == 80 and c.sensing.sensing_interval == 80
    hard = make_config("hard")
    assert (hard.uav.uav_altitude_m, hard.ground.target_snr_db) == (150.0, 15.0)
    both = make_config("hard_flocking")
    assert (both.uav.uav_altitude_m, both.ground.target_snr_db, both.uav.mobility) == (150.0, 15.0, "flocking")
    assert both.uav.neighbour_distance_m == make_config("flocking").uav.neighbour_distance_m


def test_config_roundtrip_and_replace():
    c = make_config("flocking", num_nodes=30)
    assert make_config(None, **c.to_dict()) == c
    d = c.replace(uav_altitude_m=200.0)
    assert d.uav.uav_altitude_m == 200.0 and d.ground.num_nodes == 30
    assert set(PRESETS) >= {"paper", "hard", "flocking", "patrol", "hard_flocking"}


@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"max_power_w": -0.1}, "max_power_w"),
        ({"detection_threshold_w": 0.0}, "detection_threshold_w"),
        ({"bandwidth_hz": 0.0}, "bandwidth_hz"),
        ({"num_nodes": 5, "required_links": 5}, "num_nodes=5"),
        ({"num_uavs": 0}, "num_uavs"),
        ({"num_uavs": 2.5}, "num_uavs"),
        ({"detector": "radar"}, "detector"),
        ({"track_length": 1}, "track_length"),
        ({"prediction_horizon": 10}, "prediction_horizon"),
        ({"dt_s": float("nan")}, "dt_s"),
        ({"fading_known": "yes"}, "fading_known"),
        ({"bandwith_hz": 1e6}, "bandwith_hz"),
    ],
)
def test_bad_configuration_names_field_and_value(overrides, field):
    with pytest.raises(ValueError, match=field) as err:
        make_config("paper", **overrides)
    value = next(iter(overrides.values())) if len(overrides) == 1 else None
    if value is not None and field != "bandwith_hz":
        assert repr(value) in str(err.value) or str(value) in str(err.value)


def test_unknown_preset():
    with pytest.raises(ValueError, match="unknown preset 'papr'"):
        make_config("papr")


def test_config_is_frozen():
    with pytest.raises(Exception):
        make_config().ground.num_nodes = 3  # type: ignore[misc]
    assert isinstance(make_config(), ScenarioConfig)


# ------------------------------------------------------------------ channel

def test_received_power_and_snr_known_answer():
    """Three nodes on a line, one UAV above the middle one, computed by hand."""
    c = make_config("paper", num_nodes=3, required_links=1, fading="none")
    nodes = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [30.0, 0.0, 0.0]])
    d = channel.pairwise_distance(nodes)
    assert d[0, 2] == 30.0
    thr = channel.mean_link_threshold(c, d)
    noise = 10 ** (-174 / 10) * 1e-3 * 1e6  # W
    # link 0 -> 1 at 10 m: P * 10^-5 / noise >= 10  <=>  P >= 10 * noise * 1e5
    assert thr[0, 1] == pytest.approx(10 * noise * 10**5)
    assert thr[1, 2] == pytest.approx(10 * noise * 20**5)
    assert np.isinf(np.diag(thr)).all()
    power = np.array([thr[0, 1] * 1.01, thr[1, 2] * 0.99, 1.0])
    with np.errstate(divide="ignore"):
        snr = power[:, None] * d ** -5.0 / noise
    reach = channel.out_link_matrix(power, thr)
    np.testing.assert_array_equal(reach, (snr >= 10) & ~np.eye(3, dtype=bool))
    np.testing.assert_array_equal(channel.out_links(power, thr), [1, 1, 2])
    # 0 <-> 1 both ways; 1 -> 2 fails (power just below), 0 -> 2 fails: two components
    tw = channel.two_way_links(power, thr)
    assert tw[0, 1] and not tw[1, 2] and not tw[0, 2]
    assert channel.components(tw)[0] == 2
    # tau_i(1) is the nearest neighbour's threshold
    np.testing.assert_allclose(channel.required_power(thr, 1), [thr[0, 1], thr[0, 1], thr[1, 2]])

    uav = np.array([[10.0, 0.0, 300.0]])
    gain = channel.air_gain(c, uav, nodes)
    np.testing.assert_allclose(gain[0], [1 / (100 + 90000), 1 / 90000, 1 / (400 + 90000)])
    expected = power[0] / 90100 + power[1] / 90000 + power[2] / 90400
    assert channel.received_power(gain, power)[0] == pytest.approx(expected)
    assert channel.detected(c, gain, power)  # 1 W at 300 m is far above 0.5 uW
    per_node = make_config("paper", num_nodes=3, required_links=1, detector="per_node")
    two = np.array([4e-2, 4e-2, 0.0])  # 0.44 uW each at the UAV, 0.89 uW in sum
    assert channel.detected(c, gain, two) and not channel.detected(per_node, gain, two)
    assert channel.detected(per_node, gain, np.array([0.0, 5e-2, 0.0]))  # 0.56 uW from one node


def test_per_node_and_aggregate_detectors_differ():
    nodes = np.zeros((2, 3))
    nodes[1, 0] = 1.0
    gain = np.array([[1 / 9e4, 1 / (9e4 + 1)]])
    power = np.array([0.03, 0.03])  # 0.33 uW each, 0.67 uW together
    agg = make_config("paper", num_nodes=2, required_links=1)
    per = make_config("paper", num_nodes=2, required_links=1, detector="per_node")
    assert channel.detected(agg, gain, power) and not channel.detected(per, gain, power)


def test_fading_reciprocal_exponential_and_redrawn():
    c = make_config()
    nu = channel.draw_fading(c, 25, 400, np.random.default_rng(0))
    np.testing.assert_array_equal(nu, nu.transpose(0, 2, 1))
    off = nu[:, ~np.eye(25, dtype=bool)]
    assert off.mean() == pytest.approx(1.0, abs=0.01)
    assert off.var() == pytest.approx(1.0, abs=0.03)  # Exp(1): mean 1, variance 1
    assert not np.array_equal(nu[0], nu[1])
    none = channel.draw_fading(make_config(fading="none"), 5, 3, np.random.default_rng(0))
    assert (none == 1.0).all()


def test_required_power_is_the_smallest_giving_c_links():
    c = make_config()
    rng = np.random.default_rng(1)
    nodes = channel.place_nodes(c, rng)
    thr = channel.mean_link_threshold(c, channel.pairwise_distance(nodes)) / channel.draw_fading(c, 25, 1, rng)[0]
    tau = channel.required_power(thr, 5)
    assert (channel.out_links(tau, thr) >= 5).all()
    assert (channel.out_links(tau * (1 - 1e-9), thr) == 4).all()


def test_components_match_scipy():
    c = make_config()
    rng = np.random.default_rng(2)
    for _ in range(100):
        nodes = channel.place_nodes(c, rng)
        thr = channel.mean_link_threshold(c, channel.pairwise_distance(nodes)) / channel.draw_fading(c, 25, 1, rng)[0]
        power = channel.required_power(thr, 5) * rng.uniform(0.2, 1.5, 25)
        tw = channel.two_way_links(power, thr)
        count, labels = channel.components(tw)
        ref_count, ref_labels = connected_components(tw, directed=False)
        assert count == ref_count
        assert channel.is_connected(tw) == (ref_count == 1)
        same = labels[:, None] == labels[None, :]
        np.testing.assert_array_equal(same, ref_labels[:, None] == ref_labels[None, :])


def test_nodes_in_the_central_cluster():
    c = make_config()
    nodes = channel.place_nodes(c, np.random.default_rng(0))
    assert nodes.shape == (25, 3) and (nodes[:, 2] == 0).all()
    assert (np.abs(nodes[:, :2] - 2500.0) <= 125.0).all()


# ----------------------------------------------------------------- mobility

def test_lone_uav_flies_a_circle_of_radius_v_over_omega():
    c = make_config("paper", num_uavs=1, wind_speed_mps=0.0)
    traj = simulate_trajectory(c, 2000, np.random.default_rng(0))[:, 0, :2]
    # the discrete orbit is a regular polygon of side v dt, circumradius v dt / (2 sin(omega dt / 2))
    radius = 20 * 0.1 / (2 * math.sin(0.25 * 0.1 / 2))
    assert radius == pytest.approx(20 / 0.25, rel=1e-4)
    centre = np.array([(traj[:, 0].max() + traj[:, 0].min()) / 2, (traj[:, 1].max() + traj[:, 1].min()) / 2])
    r = np.hypot(*(traj - centre).T)
    np.testing.assert_allclose(r, radius, atol=0.05)
    period_steps = 2 * math.pi / (0.25 * 0.1)  # 251.3 steps = 25 s
    assert np.linalg.norm(traj[251] - traj[0]) < 20 * 0.1 * 0.5 + 0.3
    assert period_steps == pytest.approx(251.3, abs=0.1)


def test_turn_rate_consensus_reaches_the_mean():
    c = make_config("paper", turn_rate_spread_radps=0.3, wind_speed_mps=0.0)
    swarm = UAVSwarm(c, np.array([2500.0, 2500.0]), np.random.default_rng(4))
    initial = swarm.omega.copy()
    assert initial.std() > 0.05
    swarm.step()
    # complete graph (D = 10 km): one step of averaging gives every UAV the mean
    np.testing.assert_allclose(swarm.omega, initial.mean(), rtol=1e-12)


def test_consensus_with_limited_range_is_local():
    c = make_config("paper", num_uavs=3, neighbour_distance_m=150.0, turn_rate_spread_radps=0.3)
    swarm = UAVSwarm(c, np.array([2500.0, 2500.0]), np.random.default_rng(0))
    swarm.x = np.array([0.0, 100.0, 1000.0])
    swarm.y = np.zeros(3)
    swarm.omega = np.array([0.1, 0.3, -0.2])
    swarm.step()
    np.testing.assert_allclose(swarm.omega, [0.2, 0.2, -0.2])  # 0 and 1 average; 2 is alone


def test_closed_form_consensus_flight_matches_step_by_step():
    for overrides in ({}, {"turn_rate_spread_radps": 0.3}, {"neighbour_distance_m": 120.0}):
        c = make_config("paper", **overrides)
        a = UAVSwarm(c, np.array([2500.0, 2500.0]), np.random.default_rng(3))
        b = UAVSwarm(c, np.array([2500.0, 2500.0]), np.random.default_rng(3))
        fast = a.rollout(600)
        slow = np.stack([(b.step(), b.positions)[1] for _ in range(600)])
        np.testing.assert_allclose(fast, slow, atol=1e-8)


def test_literal_heading_reading_diverges():
    """The paper's equation read literally: headings grow as 1.1^t (docs/model.md section 2)."""
    c = make_config("paper", turn_consensus="heading")
    swarm = UAVSwarm(c, np.array([2500.0, 2500.0]), np.random.default_rng(0))
    swarm.phi = np.full(4, 1.0)
    for _ in range(50):
        swarm.step()
    np.testing.assert_allclose(swarm.phi, 1.1**50, rtol=1e-9)


def test_flocking_aligns_headings():
    c = make_config("flocking", alignment_gain_radps=0.5, cohesion_gain_radps=0.0, initial_turn_rate_radps=0.0,
                    turn_rate_spread_radps=0.0, neighbour_distance_m=1e4)
    swarm = UAVSwarm(c, np.array([2500.0, 2500.0]), np.random.default_rng(0))
    spread0 = np.abs(np.exp(1j * swarm.phi).mean())
    for _ in range(300):
        swarm.step()
    assert np.abs(np.exp(1j * swarm.phi).mean()) > max(0.99, spread0)


def test_patrol_stays_near_zone_and_bounded_turn():
    c = make_config("patrol")
    swarm = UAVSwarm(c, np.array([2500.0, 2500.0]), np.random.default_rng(0))
    traj = swarm.rollout(3000)
    assert (np.abs(traj[:, :, :2] - 2500.0) < 1000.0).all()
    assert (np.abs(swarm.omega) <= c.uav.max_turn_rate_radps + 1e-12).all()
    steps = np.diff(traj[:, :, :2], axis=0)
    heading = np.unwrap(np.arctan2(steps[..., 1], steps[..., 0]), axis=0)
    assert np.abs(np.diff(heading, axis=0)).max() <= 0.3 * 0.1 + 1e-4  # wind bends the ground track slightly


def test_connectivity_metrics_count_pairs_and_the_largest_component_by_hand():
    # 5 nodes: a chain 0-1-2 and a pair 3-4 -> pairs 3 + 1 of 10, largest 3 of 5
    a = np.zeros((2, 5, 5), dtype=bool)
    for i, j in [(0, 1), (1, 2), (3, 4)]:
        a[0, i, j] = a[0, j, i] = True
    a[1] = True  # complete graph
    pairs, largest, sizes = channel.connectivity_metrics(a)
    assert pairs.tolist() == [0.4, 1.0]
    assert largest.tolist() == [0.6, 1.0]
    assert sizes[0].tolist() == [3, 3, 3, 2, 2]


def test_connectivity_metrics_agree_with_the_single_graph_components_on_random_graphs():
    rng = np.random.default_rng(3)
    a = rng.random((50, 12, 12)) < 0.12
    a |= a.transpose(0, 2, 1)
    labels, sizes = channel.batch_component_sizes(a)
    for b in range(50):
        count, single = channel.components(a[b])
        assert labels[b].tolist() == single.tolist()
        assert sizes[b].tolist() == [int((single == single[i]).sum()) for i in range(12)]
    assert np.array_equal(channel.connectivity_metrics(a)[1] == 1.0, channel.batch_is_connected(a))
