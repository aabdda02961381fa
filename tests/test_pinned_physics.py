"""Tests that pin what the physics means, through the public env API only.

Each one was checked by mutation (break the model, see it fail): fading drawn
but not applied to the links, the detection threshold scaled by 0.5%, the
aggregate detector replaced by the strongest node, and covert_first's float32
rounding slack removed.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import baselines
from baselines.covert_first import ROUNDING_SLACK
from covert_env import power_to_action


def make_env(**kwargs):
    return gym.make("covert_env:CovertComm-v0", **{"predictor": "oracle", **kwargs})


def mean_link_threshold_w(config, node_positions: np.ndarray) -> np.ndarray:
    """By hand: target * N0 * B * d^eta (W), no fading; inf on the diagonal."""
    g = config.ground
    noise_w = 10.0 ** ((g.noise_density_dbm_hz - 30.0) / 10.0) * g.bandwidth_hz
    d = np.linalg.norm(node_positions[:, None, :] - node_positions[None, :, :], axis=-1)
    with np.errstate(divide="ignore"):
        thr = 10.0 ** (g.target_snr_db / 10.0) * noise_w * d ** g.ground_path_loss_exponent
    np.fill_diagonal(thr, np.inf)
    return thr


def uniform_power_run(fading: str, steps: int, seed: int = 0):
    """Every node sends at a = 0 for ``steps`` steps: (hand-computed unfaded
    out-links (N,), observed out-links (steps, N), threshold matrix, power W)."""
    env = make_env(fading=fading)
    config = env.unwrapped.config
    _, info = env.reset(seed=seed)
    thr = mean_link_threshold_w(config, info["node_positions"])
    action = np.zeros(config.ground.num_nodes, dtype=np.float32)
    observed = []
    for _ in range(steps):
        _, _, _, _, info = env.step(action)
        observed.append(np.asarray(info["out_links"]))
    power = float(info["tx_power"][0])
    assert np.all(info["tx_power"] == power)
    return (power >= thr).sum(axis=1), np.array(observed), thr, power


# ----------------------------------------------------------------- fading

def test_without_fading_the_links_are_those_of_the_path_loss_alone():
    unfaded, observed, _, power = uniform_power_run("none", steps=5)
    assert power == pytest.approx(0.1 * 10 ** -2.5)  # a = 0 is Pmax * 10^(-decades / 2)
    assert unfaded.sum() > 0 and np.all(observed == unfaded)


def test_rayleigh_fading_changes_which_links_exist_with_exp1_statistics():
    steps = 200
    unfaded, observed, thr, power = uniform_power_run("rayleigh", steps=steps)
    # Links change from step to step and differ from the unfaded ones.
    assert np.mean([np.array_equal(row, unfaded) for row in observed]) < 0.05
    assert len({row.tobytes() for row in observed}) > steps // 2
    # nu ~ Exp(1): i reaches j with probability P(nu >= thr/P) = exp(-thr/P).
    p = np.exp(-thr / power)
    expected = p.sum()  # out-links summed over nodes, per step
    # reciprocal fading with equal powers: i->j and j->i are the same draw, hence the 2
    sigma = math.sqrt(2.0 * (p * (1.0 - p)).sum() / steps)
    assert abs(observed.sum(axis=1).mean() - expected) < 5.0 * sigma
    assert abs(expected - unfaded.sum()) > 10.0 * sigma  # the test can tell fading from none


# -------------------------------------------------------------- detection

def received_at_first_step(seed: int, **config):
    """UAV positions (L, 3) m at step 1 and node positions (N, 3) m: UAV motion
    does not depend on the powers, so a second episode with the same seed meets
    the UAVs at the same points."""
    env = make_env(**config)
    _, info = env.reset(seed=seed)
    nodes = info["node_positions"]
    _, _, _, _, info = env.step(np.full(env.unwrapped.config.ground.num_nodes, -1.0, dtype=np.float32))
    return info["uav_positions"], nodes


def step_with_powers(seed: int, power_w: np.ndarray, **config):
    env = make_env(**config)
    env.reset(seed=seed)
    action = power_to_action(power_w, env.unwrapped.config)  # float64: no rounding to speak of
    return env.step(action)[4]


@pytest.mark.parametrize("ratio, detected", [(0.995, False), (1.005, True)])
@pytest.mark.parametrize("detector", ["aggregate", "per_node"])
def test_detection_flips_between_0995_and_1005_of_p_det(ratio, detected, detector):
    """One UAV, three nodes sending so that each contributes exactly a third of
    ratio * P_det at the UAV (aggregate), or one node alone sends ratio * P_det
    (per_node: the strongest single node counts)."""
    config = dict(num_uavs=1, max_power_w=10.0, detector=detector, fading="none")
    seed = 4
    uav, nodes = received_at_first_step(seed, **config)
    p_det = 0.5e-6
    gain = 1.0 / ((nodes - uav[0]) ** 2).sum(axis=1)  # eta' = 2, line of sight
    senders = np.argsort(-gain)[:3] if detector == "aggregate" else np.argsort(-gain)[:1]
    power = np.zeros(len(nodes))
    power[senders] = ratio * p_det / len(senders) / gain[senders]
    info = step_with_powers(seed, power, **config)
    np.testing.assert_allclose(info["uav_positions"], uav)
    np.testing.assert_allclose(info["received_power"], [ratio * p_det], rtol=1e-6)  # float32 inside the core: 1e-7 relative
    assert info["rx_ratio"] == pytest.approx(ratio, rel=1e-6)
    assert info["detected"] is detected
    assert info["detection_probability"] == float(detected)


def test_per_node_detector_ignores_an_aggregate_above_p_det_when_every_node_is_below():
    config = dict(num_uavs=1, max_power_w=10.0, detector="per_node", fading="none")
    uav, nodes = received_at_first_step(4, **config)
    gain = 1.0 / ((nodes - uav[0]) ** 2).sum(axis=1)
    power = np.zeros(len(nodes))
    senders = np.argsort(-gain)[:3]
    power[senders] = 0.9 * 0.5e-6 / gain[senders]  # each 0.9 P_det, 2.7 P_det in total
    info = step_with_powers(4, power, **config)
    assert info["rx_ratio"] == pytest.approx(2.7, rel=1e-6)
    assert info["detected"] is False


# ------------------------------------------- covert_first and float32 rounding

def test_covert_first_plan_at_exactly_p_det_survives_float32_rounding():
    """Set P_det to exactly what covert_first computes for one node at the UAV,
    choosing a node whose true received power (after the float32 action's
    rounding and from float64 positions) comes out *above* that estimate: the
    plan must still not be detected. Without the rounding slack the node is
    planned at load 1.0 and the UAV detects it."""
    seed = 1
    base = dict(num_uavs=1, detector="per_node", fading="none", max_power_w=0.1)
    # Pass 1: every node on (P_det far away), record the true received power per node.
    env = make_env(**base, detection_threshold_w=1.0)
    obs, _ = env.reset(seed=seed)
    ctrl = baselines.get("covert_first", env.unwrapped.config, margin_m=0.0, margin_rate_mps=0.0)
    action, _ = ctrl.predict(obs)
    checked = ctrl.check_observation(obs)
    planned = ctrl.worst_case_gain(checked, 0.0)[0] * ctrl.required_power_w(checked)  # controller's W at the UAV
    _, _, _, _, info = env.step(action)
    true = info["tx_power"] / ((info["node_positions"] - info["uav_positions"][0]) ** 2).sum(axis=1)
    on = info["tx_power"] > 0
    above = np.flatnonzero(on & (true > planned))
    assert len(above) > 0, "no node whose float32 rounding goes upwards: pick another seed"
    n = above[np.argmax(true[above] / planned[above])]
    assert 1.0 < true[n] / planned[n] < 1.0 + 1e-5  # rounding is tiny, but upwards
    # Pass 2: P_det = exactly the controller's estimate for node n.
    env = make_env(**base, detection_threshold_w=float(planned[n]))
    obs, _ = env.reset(seed=seed)
    ctrl = baselines.get("covert_first", env.unwrapped.config, margin_m=0.0, margin_rate_mps=0.0)
    action, _ = ctrl.predict(obs)
    _, _, _, _, info = env.step(action)
    assert info["detected"] is False and info["rx_ratio"] < 1.0
    assert info["tx_power"][n] == 0.0  # the node at exactly P_det is silenced
    expected_on = on & (planned / planned[n] <= 1.0 - ROUNDING_SLACK)  # every other node that fits stays on
    np.testing.assert_array_equal(info["tx_power"] > 0, expected_on)
