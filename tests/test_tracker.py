"""The tracker: a hand-computed Kalman step, least squares on linear models, turn recovery, bad settings."""

from __future__ import annotations

import numpy as np
import pytest

from predictors.tracking.limits import PhysicalLimits
from predictors.tracking.tracker import Tracker, TrackerConfig, lag_sums, predict, transition, update


def test_one_kalman_step_by_hand():
    # prior p = 0, v = 1, covariance I; one straight step: p = 1, v = 1, P = [[2, 1], [1, 1]]
    C, R, Qpp, Qpv, Qvv = transition(np.array([0.0]), 1, 0.0)
    assert C[0] == 1 and R[0] == 1 and Qpp[0] == Qpv[0] == Qvv[0] == 0
    p, v, a, b, c = predict(np.array([0j]), np.array([1 + 0j]), np.array([1.0]), np.array([1.0]), np.array([0j]), C, R, Qpp, Qpv, Qvv)
    assert (p[0], v[0], a[0], b[0], c[0]) == (1, 1, 2, 1, 1)
    # measure the position z = 4 with variance 1: S = 3, gain (2/3, 1/3), innovation 3
    p, v, a, b, c, loglik = update(p, v, a, b, c, y_sum=4.0, ey_sum=0.0, yy_sum=16.0, m=1, S1=0.0, S2=0.0, s2=1.0)
    np.testing.assert_allclose([p[0], v[0]], [3.0, 2.0], atol=1e-12)
    np.testing.assert_allclose([a[0], b[0], c[0]], [2 / 3, 2 / 3, 1 / 3], atol=1e-12)
    # complex Gaussian innovation with variance 3: -log(3 pi) - |3|^2 / 3
    assert loglik[0] == pytest.approx(-np.log(3 * np.pi) - 3.0, abs=1e-9)


def test_a_turn_step_rotates_the_velocity():
    w = np.array([0.1])
    C, R, *_ = transition(w, 3, 0.0)
    np.testing.assert_allclose(C, 1 + np.exp(0.1j) + np.exp(0.2j))
    np.testing.assert_allclose(R, np.exp(0.3j))
    np.testing.assert_allclose(lag_sums(w, np.array([2, 0]))[0], [np.exp(-0.1j) + np.exp(-0.2j), 0.0])


def two_instant_flight(turn: float, noise: float, seed: int = 0):
    """Positions (130, 1) complex on a circle of `turn` rad/step, 2 m/step, plus an altitude line, with noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(130)
    steps = 2.0 * np.exp(1j * (0.3 + turn * t[:-1]))
    xy = 100 + 50j + np.concatenate([[0], np.cumsum(steps)])
    z = 300.0 + 0.05 * t
    noisy = np.stack([xy.real, xy.imag, z], -1) + rng.normal(0, noise, (130, 3))
    return noisy[:, None]  # (130, 1, 3)


@pytest.mark.parametrize("offset", [0, 5])  # w = 0 (the constant-velocity filter) and a turning one
def test_each_filter_of_the_bank_is_least_squares_over_every_instant(offset):
    """Without process noise and with a vague prior, the fixed-turn filter's estimate is the
    least-squares fit of its (linear) motion model to every position sensed so far."""
    tracker = Tracker(TrackerConfig(measurement_std_m=1.0, accel_std_mps2=0.0, turn_accel_std_radps2=0.0))
    grid_index = len(tracker.turns) // 2 + offset
    w = tracker.turns[grid_index]
    assert (w == 0) == (offset == 0)
    flight = two_instant_flight(turn=0.02, noise=1.0)
    tracker.reset(1)
    tracker.update(flight[None, 0:10], None, 0)
    tracker.update(flight[None, 80:90], None, 80)
    used = np.r_[0:10, 80:90]
    lags = 89 - used
    xy = flight[used, 0, 0] + 1j * flight[used, 0, 1]
    design = np.stack([np.ones(len(lags)), -lag_sums(np.array(w), lags)], axis=-1)  # p_{-j} = p - E_j v
    p, v = np.linalg.lstsq(design, xy, rcond=None)[0]
    np.testing.assert_allclose(tracker.p[0, 0, grid_index], p, atol=1e-5)
    np.testing.assert_allclose(tracker.v[0, 0, grid_index], v, atol=1e-6)
    zdesign = np.stack([np.ones(len(lags)), -lags], axis=-1)  # altitude: z_{-j} = z - j vz
    np.testing.assert_allclose(tracker.z[0, 0], np.linalg.lstsq(zdesign, flight[used, 0, 2], rcond=None)[0], atol=1e-6)


def test_noise_free_circles_give_the_turn_and_speed():
    turn = 0.025
    flight = two_instant_flight(turn, 0.0)
    tracker = Tracker()
    tracker.reset(1)
    tracker.update(flight[None, 0:10], None, 0)
    state = tracker.update(flight[None, 80:90], None, 80)
    assert state.turn[0, 0] == pytest.approx(turn, abs=1e-5)
    assert state.speed_mps[0, 0] == pytest.approx(np.hypot(20.0, 0.5), rel=1e-4)
    # the smoothed track is the sensed one; the forecast continues the circle
    np.testing.assert_allclose(state.track(10)[0], flight[80:90], atol=1e-3)
    truth = two_instant_flight(turn, 0.0)[90:120]
    np.testing.assert_allclose(tracker.forecast(30)[0], truth, atol=0.05)


def test_noise_estimate_and_fusion_under_noise():
    flight = two_instant_flight(0.025, 1.0, seed=3)
    tracker = Tracker()
    tracker.reset(1)
    for i in range(0, 130 - 10, 40):
        state = tracker.update(flight[None, i : i + 10], None, 0 if i == 0 else 40)
    assert tracker.measurement_std_m[0] == pytest.approx(1.0, rel=0.35)  # 3 x 6 x 3 degrees of freedom
    assert state.turn[0, 0] == pytest.approx(0.025, abs=0.003)


def test_batched_equals_one_swarm_at_a_time():
    rng = np.random.default_rng(5)
    tracks = [rng.normal(0, 1, (3, 10, 2, 3)) + np.arange(10)[None, :, None, None] * 1.5 for _ in range(2)]
    batched = Tracker()
    batched.reset(3)
    for i, t in enumerate(tracks):
        out = batched.update(t, None, 0 if i == 0 else 80)
    for b in range(3):
        single = Tracker()
        single.reset(1)
        for i, t in enumerate(tracks):
            one = single.update(t[b : b + 1], None, 0 if i == 0 else 80)
        np.testing.assert_allclose(one.position[0], out.position[b], rtol=0, atol=1e-9)
        np.testing.assert_allclose(one.turn[0], out.turn[b], rtol=0, atol=1e-12)


def test_a_missed_uav_is_predicted_forward_and_bounds_hold():
    flight = two_instant_flight(0.0, 0.0)
    tracker = Tracker()
    tracker.reset(1)
    both = np.concatenate([flight, flight + 100.0], axis=1)  # (130, 2, 3)
    tracker.update(both[None, 0:10], None, 0)
    tracks = both[None, 40:50].copy()
    tracks[:, :, 1] = np.nan
    state = tracker.update(tracks, np.array([[True, False]]), 40)
    np.testing.assert_allclose(state.position[0, 1], both[49, 1], atol=1e-3)  # straight line: exact
    limits = PhysicalLimits.default()
    assert (np.abs(state.turn) <= limits.max_turn_rad + 1e-12).all()
    assert (state.speed_mps <= limits.max_speed_mps * (1 + 1e-9)).all()


def test_bad_settings_name_the_parameter():
    with pytest.raises(ValueError, match="measurement_std_m must be >= 0.0 m, got -1"):
        TrackerConfig(measurement_std_m=-1.0)
    with pytest.raises(ValueError, match="accel_std_mps2"):
        TrackerConfig(accel_std_mps2=float("nan"))
    with pytest.raises(ValueError, match="turn_grid must be odd"):
        TrackerConfig(turn_grid=10)
    with pytest.raises(ValueError, match="max_speed_mps"):
        PhysicalLimits(-1.0, 0.3)
    tracker = Tracker()
    with pytest.raises(RuntimeError, match="reset"):
        tracker.update(np.zeros((1, 10, 2, 3)))
    tracker.reset(2)
    with pytest.raises(ValueError, match="batch_size=2"):
        tracker.update(np.zeros((1, 10, 2, 3)))
    with pytest.raises(ValueError, match="elapsed_steps must be at least 0"):
        tracker.update(np.zeros((2, 10, 2, 3)), None, -5)


def test_scenario_bounds_and_turn_range_by_hand():
    from predictors.classical.constant_turn import ConstantTurn
    from predictors.tracking.limits import turn_range

    assert turn_range("paper") == pytest.approx((0.15, 0.35))  # 0.25 rad/s, no spread, 0.1 margin
    assert turn_range("flocking") == pytest.approx((-0.7, 0.7))  # 0.4 spread + 0.2 steering + 0.1
    assert PhysicalLimits.from_config("patrol").max_turn_rate_radps == 0.3  # the configured limit itself
    assert PhysicalLimits.from_config("paper").max_speed_mps == pytest.approx(30.0)  # 1.5 x 20 m/s
    p = ConstantTurn().for_scenario("paper")
    p.reset(1)
    np.testing.assert_allclose(p._tracker.turns[[0, -1]], [0.015, 0.035])
    with pytest.raises(ValueError, match="turn_range_radps must be \\(low, high\\) with low < high"):
        TrackerConfig(turn_range_radps=(0.3, 0.1))
