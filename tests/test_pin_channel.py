"""The channel, the links, detection and the reward pinned by hand, through the public API
(the Gymnasium env and the channel/radiometer functions), so they hold for any
implementation of the core's step. Each test names the mutations of tools/mutations.py
it kills (docs/testing.md)."""

from __future__ import annotations

import numpy as np
import pytest

import covert_env
from covert_env import channel, power_to_action, radiometer
from covert_env.actions import action_to_power
from covert_env.config import make_config
from covert_env.simulator import power_to_dbm

#: wide power range, so every node's threshold is an action the env can send
WIDE = dict(max_power_w=10.0, power_decades=20.0, predictor="oracle")


def hand_mean_threshold_dbm(config, nodes: np.ndarray) -> np.ndarray:
    """target * N0 * B * d^eta in dBm, (N, N), diagonal inf: docs/model.md section 3."""
    g = config.ground
    noise_w = 10.0 ** ((g.noise_density_dbm_hz - 30.0) / 10.0) * g.bandwidth_hz
    d = np.linalg.norm(nodes[:, None, :] - nodes[None, :, :], axis=-1)
    with np.errstate(divide="ignore"):
        dbm = 10.0 * np.log10(10.0 ** (g.target_snr_db / 10.0) * noise_w * d ** g.ground_path_loss_exponent) + 30.0
    np.fill_diagonal(dbm, np.inf)
    return dbm


def dbm_w(dbm):
    return 10.0 ** ((np.asarray(dbm, dtype=float) - 30.0) / 10.0)


# ---------------------------------------------------------------- air channel (M01 F01 F02 F12)

@pytest.mark.parametrize("eta", [2.0, 2.5, 3.7])
def test_received_power_for_any_air_exponent_by_hand(eta):
    env = covert_env.CovertCommEnv(**WIDE, fading="none", air_path_loss_exponent=eta)
    _, info = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(3):
        _, _, _, _, info = env.step(rng.uniform(-0.2, 0.6, 25))
        d = np.linalg.norm(info["uav_positions"][:, None, :] - info["node_positions"][None, :, :], axis=-1)  # 3-D
        by_hand = (info["tx_power"][None, :] * d ** -eta).sum(axis=1)
        np.testing.assert_allclose(info["received_power"], by_hand, rtol=1e-12)
        assert info["rx_ratio"] == pytest.approx(by_hand.max() / 0.5e-6, rel=1e-12)
    gain = channel.air_gain(env.config, info["uav_positions"], info["node_positions"])
    np.testing.assert_allclose(gain, d ** -eta, rtol=1e-13)
    np.testing.assert_allclose(channel.received_power(gain, info["tx_power"]), by_hand, rtol=1e-12)


# ---------------------------------------------------- links at their threshold (M02 F08 F09 F14)

def test_a_node_at_exactly_its_threshold_keeps_its_link_and_just_below_loses_it():
    env = covert_env.CovertCommEnv(**WIDE)
    C = env.config.ground.required_links
    for factor, links in ((1.0 + 1e-12, C), (1.0 - 1e-9, C - 1)):
        obs, _ = env.reset(seed=5)
        thr = obs["link_threshold_dbm"].astype(float)  # float32: exactly what the physics compares with
        tau = np.sort(thr, axis=1)[:, C - 1]
        np.testing.assert_array_equal(obs["required_power_dbm"], tau.astype(np.float32))  # the C-th smallest
        inside = (np.sort(thr, axis=1)[:, C] > tau) & (tau > -119.0)  # no tie at tau, not clipped
        assert inside.sum() >= 20
        power = dbm_w(tau) * factor
        _, _, _, _, info = env.step(power_to_action(power, env.config))
        np.testing.assert_array_equal(info["out_links"][inside], links)
        np.testing.assert_array_equal(env.unwrapped.sim.out_link_matrix[0].sum(axis=1), info["out_links"])
        if links == C:
            assert info["link_satisfaction"] == 1.0  # exactly C links counts as satisfied


def test_a_power_exactly_at_the_threshold_in_dbm_makes_the_link():
    """Each node's action walked float by float until its power is exactly its C-th threshold
    in dBm (``power_to_dbm``, float64, equal to the float32 threshold): exactly C links."""
    env = covert_env.CovertCommEnv(**WIDE)
    C = env.config.ground.required_links
    obs, _ = env.reset(seed=5)
    ranked = np.sort(obs["link_threshold_dbm"].astype(float), axis=1)
    tau = ranked[:, C - 1]
    action = power_to_action(dbm_w(tau), env.config)
    for _ in range(200):
        dbm = power_to_dbm(action_to_power(action, env.config)[None])[0]
        action = np.where(dbm == tau, action, np.nextafter(action, action + np.where(dbm < tau, 1.0, -1.0)))
    _, _, _, _, info = env.step(action)
    exact = (power_to_dbm(info["tx_power"][None])[0] == tau) & (ranked[:, C] > tau) & (tau > -119.0)
    assert exact.sum() >= 10
    np.testing.assert_array_equal(info["out_links"][exact], C)


# ---------------------------------------- two-way links on a hand-built 3-node case (M03 F05 F20)

def test_one_way_and_two_way_links_on_three_nodes():
    env = covert_env.CovertCommEnv(**WIDE, num_nodes=3, required_links=1, fading="none")
    obs, _ = env.reset(seed=0)
    thr = dbm_w(obs["link_threshold_dbm"])
    loud = 2.0 * thr[~np.eye(3, dtype=bool)].max()  # reaches every node
    assert loud < 10.0
    # 0 and 1 reach everyone, 2 is silent: 0->2 and 1->2 are one-way, only 0<->1 is two-way
    _, _, _, _, info = env.step(power_to_action(np.array([loud, loud, 0.0]), env.config))
    np.testing.assert_array_equal(info["out_links"], [2, 2, 0])
    np.testing.assert_array_equal(env.unwrapped.sim.two_way[0], [[False, True, False], [True, False, False], [False] * 3])
    assert env.unwrapped.sim.num_components() == 2
    assert info["connected"] is False
    assert info["largest_component"] == pytest.approx(2 / 3)
    assert info["connected_pairs"] == pytest.approx(1 / 3)  # one pair of three
    _, _, _, _, info = env.step(power_to_action(np.full(3, loud), env.config))
    assert info["connected"] is True and info["connected_pairs"] == 1.0 and info["largest_component"] == 1.0
    reach = np.array([[False, True, True], [True, False, False], [False, False, False]])
    power = np.array([1.0, 1.0, 0.0])
    threshold = np.where(reach | np.eye(3, dtype=bool), 0.5, 2.0)
    np.fill_diagonal(threshold, np.inf)
    np.testing.assert_array_equal(channel.two_way_links(power, threshold), reach & reach.T)


# ------------------------------------------------------- thresholds by formula (F07 F08 M05)

def test_thresholds_without_fading_are_the_path_loss_formula():
    env = covert_env.CovertCommEnv(**WIDE, fading="none", target_snr_db=13.0, ground_path_loss_exponent=4.2)
    obs, info = env.reset(seed=2)
    by_hand = hand_mean_threshold_dbm(env.config, info["node_positions"])
    inside = np.abs(by_hand) < 119.0
    np.testing.assert_allclose(obs["link_threshold_dbm"][inside], by_hand[inside], atol=2e-5)
    assert inside.sum() > 0.9 * 25 * 24


@pytest.mark.parametrize("eps", [0.1, 0.3])
def test_outage_thresholds_when_fading_is_hidden(eps):
    """fading_known=False: the CU sees ``target N0 B d^eta / (-ln(1 - eps))``, the same every step."""
    env = covert_env.CovertCommEnv(**WIDE, fading_known=False, outage_probability=eps)
    obs, info = env.reset(seed=1)
    by_hand = hand_mean_threshold_dbm(env.config, info["node_positions"]) - 10.0 * np.log10(-np.log(1.0 - eps))
    inside = np.abs(by_hand) < 119.0
    C = env.config.ground.required_links
    for _ in range(3):
        np.testing.assert_allclose(obs["link_threshold_dbm"][inside], by_hand[inside], atol=2e-5)
        np.testing.assert_array_equal(obs["required_power_dbm"], np.sort(obs["link_threshold_dbm"], axis=1)[:, C - 1])
        obs, *_ = env.step(np.zeros(25))


# ------------------------------------------------------------ the fading's scale (M04 F15)

def test_the_fading_implied_by_the_thresholds_is_exp1():
    """nu = 10^((mean threshold - threshold) / 10) for every pair and step: a KS test against
    Exp(1) on about 12,000 draws, pairs chosen by distance only (no clipping at any nu)."""
    from scipy import stats

    env = covert_env.CovertCommEnv(predictor="oracle")
    obs, info = env.reset(seed=11)
    mean = hand_mean_threshold_dbm(env.config, info["node_positions"])
    i, j = np.triu_indices(25, 1)
    use = (mean[i, j] > -95.0) & (mean[i, j] < 5.0)  # 25 dB from the clip range: nu in [1e-5, 300] fits
    draws = []
    for _ in range(70):
        thr = obs["link_threshold_dbm"].astype(float)
        np.testing.assert_array_equal(thr, thr.T)  # reciprocal
        draws.append(10.0 ** ((mean[i, j] - thr[i, j])[use] / 10.0))
        obs, *_ = env.step(-np.ones(25))
    nu = np.concatenate(draws)
    assert len(nu) > 10_000
    assert stats.kstest(nu, "expon").pvalue > 1e-3
    assert stats.kstest(nu**1.1, "expon").pvalue < 1e-6  # the test tells a 10% stronger dB scale


# ---------------------------------------------------------------- detection (F03 F04 F06)

@pytest.mark.parametrize("detector", ["aggregate", "per_node"])
def test_a_uav_receiving_exactly_p_det_does_not_detect(detector):
    """One node sends; P_det is set to exactly the power the UAV receives (1 / d^2 times the
    node's power, d^2 summed coordinate by coordinate as the core does): not detected; the next
    float below it: detected. UAV motion and the layout do not depend on P_det or the powers."""
    config = dict(predictor="oracle", num_uavs=1, fading="none", detector=detector)
    action = -np.ones(25)
    action[7] = 0.3
    env = covert_env.CovertCommEnv(**config)
    env.reset(seed=2)
    info = env.step(action)[4]
    diff = info["uav_positions"][0] - info["node_positions"][7]
    received = info["tx_power"][7] * (1.0 / ((0.0 + diff[0] * diff[0] + diff[1] * diff[1]) + diff[2] * diff[2]))
    assert info["received_power"][0] == received
    for p_det, detected in ((received, False), (np.nextafter(received, 0.0), True)):
        env = covert_env.CovertCommEnv(**config, detection_threshold_w=float(p_det))
        env.reset(seed=2)
        info = env.step(action)[4]
        assert info["received_power"][0] == received
        assert info["detected"] is detected and info["detection_probability"] == float(detected)

def test_detection_is_strictly_above_p_det_and_the_network_compounds():
    cfg = make_config("paper", num_nodes=2, num_uavs=2, required_links=1)
    gain = np.array([[1.0, 1.0], [1.0, 1.0]])
    p_det = cfg.detection.detection_threshold_w
    at = np.array([p_det, np.nextafter(p_det, 1.0)])
    np.testing.assert_array_equal(channel.uav_detection_probability(cfg, gain, np.zeros(2), at), [0.0, 1.0])
    per_node = make_config("paper", num_nodes=2, num_uavs=2, required_links=1, detector="per_node")
    power = np.array([0.6, 0.6]) * p_det  # each below, the sum above
    got = channel.uav_detection_probability(per_node, gain, power, gain @ power)
    np.testing.assert_array_equal(got, [0.0, 0.0])
    np.testing.assert_allclose(channel.network_detection_probability(np.array([0.3, 0.5])), 0.65)
    np.testing.assert_allclose(radiometer.network_detection_probability(np.array([[0.3, 0.5], [0.0, 0.2]])), [0.65, 0.2])


# -------------------------------------------------------------------------- reward (F10 F11)

def test_reward_by_hand_over_an_episode():
    env = covert_env.CovertCommEnv(preset="hard", predictor="oracle", detection_penalty=1.7, power_penalty=0.3,
                                   satisfaction_reward=0.9)
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    detected = []
    for _ in range(30):
        _, reward, _, _, info = env.step(rng.uniform(-1.0, 0.7, 25))
        by_hand = (0.9 * info["link_satisfaction"] - 1.7 * info["detection_probability"]
                   - 0.3 * info["tx_power"].sum() / (25 * 0.1))
        assert reward == pytest.approx(by_hand, rel=1e-12, abs=1e-15)
        detected.append(info["detected"])
    assert 0 < sum(detected) < 30  # both terms exercised


# ---------------------------------------- the finite-sample radiometer is monotone (M09)

def test_finite_sample_detection_probability_never_decreases_with_received_power():
    """p(R) = 1 - min_t (P_FA + P_MD) is nondecreasing in R; the numerically optimised table
    at 10 dB of noise uncertainty and n = 2 samples dips by about 1e-3 near g = ln(1 + R/a) = 4.2
    unless it is made monotone. Checked on the table's own grid and between its points."""
    cfg = make_config("paper", detector="radiometer", noise_uncertainty_db=10.0, radiometer_samples=2)
    a = radiometer.noise_lower_w(cfg)
    g = np.linspace(0.0, 20.0, 4001)
    p = radiometer.uav_detection_probability(a * np.expm1(g), cfg)
    assert np.all(np.diff(p) >= 0.0)
    assert p[0] == 0.0 and p[-1] == pytest.approx(1.0)


# ------------------------------------------------------------ a delayed forecast's rows (F19)

class Ramp:
    """A predictor whose forecast row k is the last sensed position moved k + 1 metres east."""

    def reset(self, batch_size):
        self.last = None

    def sense(self, tracks, horizon, *, visible=None, elapsed_steps=0):
        self.last = tracks[:, -1].copy()
        return self.last[:, None] + np.arange(1, horizon + 1)[None, :, None, None] * np.array([1.0, 0.0, 0.0])


@pytest.mark.parametrize("delay", [0, 20])
def test_a_delayed_forecast_starts_at_the_next_step(delay):
    """The track ends ``delay`` steps before the instant, so the forecast of step t + 1 is the
    predictor's row ``delay + t`` (t steps after the instant)."""
    ramp = Ramp()
    env = covert_env.CovertCommEnv(predictor=ramp, sensing_delay_steps=delay)
    _, info = env.reset(seed=0)
    for t in range(5):
        np.testing.assert_array_equal(info["forecast_next"], ramp.last[0] + [delay + t + 1, 0.0, 0.0])
        _, _, _, _, info = env.step(np.zeros(25))
