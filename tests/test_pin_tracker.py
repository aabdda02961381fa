"""The tracker pinned by statistics and by formula: the noise estimate is unbiased on tracks of
known noise, the covariance is consistent (NEES within its chi-square interval), each
measurement is fused once, turn-mode mixing is the random walk's kernel, and the process
noise enters as stated. Through the public Tracker API (its state and its bank's arrays)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from predictors.tracking.tracker import Tracker, TrackerConfig

DT = 0.1


def circles(B: int, L: int, T: int, turn: float, sigma: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """True and noisy positions (B, T, L, 3) m: circles of ``turn`` rad/step at 2 m/step, random
    start and heading, constant altitude; noise ``sigma`` per coordinate."""
    rng = np.random.default_rng(seed)
    heading = rng.uniform(0, 2 * np.pi, (B, L, 1))
    steps = 2.0 * np.exp(1j * (heading + turn * np.arange(T - 1)))
    start = rng.uniform(0, 1000, (B, L, 1)) + 1j * rng.uniform(0, 1000, (B, L, 1))
    xy = start + np.concatenate([np.zeros((B, L, 1)), np.cumsum(steps, axis=-1)], axis=-1)
    true = np.moveaxis(np.stack([xy.real, xy.imag, np.full(xy.shape, 300.0)], axis=-1), 2, 1)
    return true, true + rng.normal(0.0, sigma, true.shape)


# --------------------------------------------------------------- noise estimate (M10 F34)

@pytest.mark.parametrize("m", [5, 10])
def test_the_noise_estimate_is_unbiased_for_tracks_of_known_noise(m):
    """Residuals of a cubic fit to m positions have m - 4 degrees of freedom per coordinate:
    the pooled variance over 300 swarms is within 4 standard errors of sigma^2."""
    B, L, sigma = 300, 4, 0.7
    _, noisy = circles(B, L, m, 0.025, sigma, seed=m)
    tracker = Tracker()
    tracker.reset(B)
    tracker.update(noisy, None, 0)
    variance = np.mean(tracker.measurement_std_m**2)
    dof = B * L * 3 * (m - 4)
    assert abs(variance / sigma**2 - 1.0) < 4.0 * np.sqrt(2.0 / dof)


# ------------------------------------------------------------- fusion window (M11)

@pytest.mark.parametrize("elapsed", [3, 7])
def test_each_measurement_is_fused_once(elapsed):
    """Tracks overlap when fewer steps than H pass between instants: fusing a 10-position track
    after ``elapsed`` steps must equal fusing only its ``elapsed`` new positions."""
    _, noisy = circles(4, 2, 40, 0.02, 0.5, seed=1)
    full, new_only = Tracker(), Tracker()
    for tracker in (full, new_only):
        tracker.reset(4)
        tracker.update(noisy[:, 0:10], None, 0)
    end = 10 + elapsed
    a = full.update(noisy[:, end - 10 : end], None, elapsed)
    b = new_only.update(noisy[:, end - elapsed : end], None, elapsed)
    for x, y in ((a.position, b.position), (a.velocity, b.velocity), (a.turn, b.turn), (a.position_std, b.position_std)):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(full.measurement_std_m, new_only.measurement_std_m, rtol=1e-12)


# ---------------------------------------------------------- consistency (F41 F54 M11)

@pytest.mark.parametrize("elapsed", [80, 5])
def test_the_covariance_is_consistent(elapsed):
    """With the filter's model exact (no process noise, the true turn on the grid, the noise
    known), the normalised estimation error squared of the reported position, and of the true
    turn's Kalman filter, averaged over 2,000 UAVs, lies in its chi-square interval (99.9%)
    at every instant after the first."""
    B, L, sigma, H = 500, 4, 0.7, 10
    tracker = Tracker(TrackerConfig(measurement_std_m=sigma, accel_std_mps2=0.0, turn_accel_std_radps2=0.0))
    k = len(tracker.turns) // 2 + 3
    true, noisy = circles(B, L, H + 3 * elapsed, tracker.turns[k], sigma, seed=7)
    n = B * L
    low, high = stats.chi2.ppf([0.0005, 0.9995], 2 * n) / n
    tracker.reset(B)
    for i in range(4):
        end = H + i * elapsed
        state = tracker.update(noisy[:, end - H : end], None, 0 if i == 0 else elapsed)
        truth = true[:, end - 1, :, :2]
        reported = ((state.position[..., :2] - truth) ** 2).sum(-1) / state.position_std**2
        filter_k = 2.0 * np.abs(tracker.p[..., k] - (truth[..., 0] + 1j * truth[..., 1])) ** 2 / tracker.a[..., k]
        assert low < filter_k.mean() < high
        if i > 0:
            assert low < reported.mean() < high, (i, reported.mean())


# -------------------------------------------------------- mode mixing and process noise (M12 F35 F37)

def test_turn_mode_mixing_is_the_random_walk_kernel_and_velocity_variance_grows_by_q_n():
    """A UAV not sensed at an instant is only predicted: its turn weights spread by the random
    walk of the turn rate (Gaussian, std turn_accel dt^2 sqrt(n) rad/step, over the grid) and
    each filter's velocity variance grows by 2 (accel dt^2)^2 n (complex, per step)."""
    accel, turn_accel, n = 2.0, 0.4, 80
    tracker = Tracker(TrackerConfig(accel_std_mps2=accel, turn_accel_std_radps2=turn_accel))
    _, noisy = circles(1, 2, 200, 0.02, 0.3, seed=2)
    tracker.reset(1)
    tracker.update(noisy[:, 0:10], None, 0)
    w0, b0 = np.exp(tracker.logw[0, 1]), tracker.b[0, 1].copy()
    tracks = noisy[:, n : n + 10].copy()
    tracks[:, :, 1] = np.nan
    tracker.update(tracks, np.array([[True, False]]), n)
    tau = turn_accel * DT * DT * np.sqrt(n)
    kernel = np.exp(-0.5 * ((tracker.turns[:, None] - tracker.turns[None, :]) / tau) ** 2)  # [to, from]
    expected = (kernel / kernel.sum(axis=0)) @ w0
    assert np.abs(kernel / kernel.sum(axis=0) - np.eye(len(w0))).max() > 0.1  # the kernel mixes neighbours
    np.testing.assert_allclose(np.exp(tracker.logw[0, 1]), expected / expected.sum(), atol=1e-7)
    np.testing.assert_allclose(tracker.b[0, 1] - b0, 2.0 * (accel * DT * DT) ** 2 * n, rtol=1e-9)


# ------------------------------------------------------- the forecast turns the right way (F39 F40)

def test_forecast_of_a_noise_free_circle_off_the_grid():
    """Turn rate between two grid points: the refined mode gives it, the forecast follows the circle."""
    tracker = Tracker()
    spacing = tracker.turns[1] - tracker.turns[0]
    turn = tracker.turns[len(tracker.turns) // 2 + 2] + 0.3 * spacing
    true, _ = circles(2, 3, 300, turn, 0.0, seed=4)
    tracker.reset(2)
    for i in range(3):
        state = tracker.update(true[:, i * 80 : i * 80 + 10], None, 0 if i == 0 else 80)
    np.testing.assert_allclose(state.turn, turn, atol=0.02 * spacing)
    np.testing.assert_allclose(tracker.forecast(40), true[:, 170:210], atol=0.05)
