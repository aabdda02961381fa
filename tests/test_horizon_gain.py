"""The horizon gain of a clean-track learned model: per-step multipliers on its correction
(``LearnedPredictor.horizon_gain``), their fit on the family (``predictors.training.horizon_gain``)
and the shipped GKAE's gains."""

from __future__ import annotations

import numpy as np
import pytest

import predictors
from predictors.learned.base import checked_horizon_gain, horizon_gains
from predictors.learned.features import corrected_forecast
from predictors.learned.gkae import GKAEConfig, GKAEPredictor
from predictors.tracking.limits import PhysicalLimits
from predictors.training.horizon_gain import GAIN_RANGE, HorizonGainFit, fit_gain, smoothed, solve


def untrained() -> GKAEPredictor:
    p = GKAEPredictor.untrained(GKAEConfig(koopman_dim=4, hidden=8, encoder_hidden=8), seed=3)
    p.limits = PhysicalLimits(1e9, 1e9)  # an untrained net breaks the bounds; these tests are about the gain
    return p


@pytest.fixture(scope="module")
def flights() -> np.ndarray:
    from predictors.training.families import simulate_flight

    rng = np.random.default_rng(5)
    return np.stack([simulate_flight("flock", 4, 12, rng) for _ in range(3)])  # (3, 12, 4, 3)


def test_the_gains_scale_the_correction_step_by_step_and_hold_the_last_past_their_end(flights):
    p = untrained()
    plain = p.predict_batch(flights, 30)
    base = corrected_forecast(flights, np.zeros((3, 30, 4, 2), np.float32), p.config.residual_scale_m)
    assert np.abs(plain - base).max() > 0.1  # the untrained net does correct
    p.horizon_gain = np.ones(7)
    np.testing.assert_array_equal(p.predict_batch(flights, 30), plain)  # h = 1: bit for bit the model
    p.horizon_gain = np.zeros(1)
    np.testing.assert_array_equal(p.predict_batch(flights, 30), base)  # h = 0: its constant-turn base exactly
    gain = np.linspace(0.5, 1.5, 10)
    p.horizon_gain = gain
    got = p.predict_batch(flights, 30)
    h = np.concatenate([gain, np.full(20, gain[-1])])[None, :, None, None]
    np.testing.assert_allclose(got, base + h * (plain - base), atol=1e-3)


def test_horizon_gains_are_float32_and_padded_with_the_last_value():
    out = horizon_gains(np.array([0.5, 2.0]), 4)
    assert out.dtype == np.float32 and out.tolist() == [0.5, 2.0, 2.0, 2.0]
    assert horizon_gains(np.array([0.5, 2.0, 3.0]), 2).tolist() == [0.5, 2.0]


@pytest.mark.parametrize("bad", [[], [[1.0, 2.0]], [1.0, np.nan], [-0.1], [11.0]])
def test_bad_gains_are_refused_by_name(bad):
    with pytest.raises(ValueError, match="horizon_gain"):
        checked_horizon_gain(bad)


def test_the_gains_travel_in_the_model_file(tmp_path, flights):
    p = untrained()
    p.info = {**p.info, "horizon_gain": {"gain": [0.3, 0.7, 1.2]}}
    p.horizon_gain = np.array([0.3, 0.7, 1.2])
    p.save(tmp_path / "g.pt")
    q = GKAEPredictor.load(tmp_path / "g.pt")
    np.testing.assert_array_equal(q.horizon_gain, [0.3, 0.7, 1.2])
    q.limits = p.limits
    np.testing.assert_array_equal(q.predict_batch(flights, 12), p.predict_batch(flights, 12))


def test_solve_recovers_a_known_gain_per_step_and_clips():
    fit = HorizonGainFit(horizon=5, smooth=1)
    d2 = np.array([1.0, 4.0, 2.0, 3.0, 1.0])
    # e = a d + noise orthogonal to d: <d, e> = a <d, d>; two groups with the same a per step
    a = np.array([0.5, 1.0, 1.5, 0.0, 5.0])
    groups = [{"de": a * d2 * s, "dd": d2 * s, "ee": np.full(5, 10.0 * s)} for s in (1.0, 3.0)]
    got = solve(groups, [1.0, 1.0], fit)
    np.testing.assert_allclose(got, np.clip(a, *GAIN_RANGE))
    # no correction at a step: the gain there is 1 (the model as it is)
    groups = [{"de": np.zeros(5), "dd": np.zeros(5), "ee": np.ones(5)}]
    np.testing.assert_array_equal(solve(groups, [1.0], fit), np.ones(5))


def test_smoothing_is_a_centred_mean_that_keeps_a_constant():
    np.testing.assert_allclose(smoothed(np.full(12, 0.7), 9), np.full(12, 0.7))
    np.testing.assert_allclose(smoothed(np.array([0.0, 3.0, 0.0]), 3), [1.0, 1.0, 1.0])
    assert len(smoothed(np.arange(10.0), 4)) == 10


def test_the_fit_is_deterministic_and_refuses_what_it_cannot_fit():
    p = untrained()
    fit = HorizonGainFit(swarm_sizes=(3,), flights=1, validation_flights=1, flight_steps=60, horizon=20, stride=20)
    g1, report = fit_gain(p, fit, ["flock", "circles"])
    g2, _ = fit_gain(p, fit, ["flock", "circles"])
    np.testing.assert_array_equal(g1, g2)
    assert g1.shape == (20,) and ((g1 >= GAIN_RANGE[0]) & (g1 <= GAIN_RANGE[1])).all()
    table = report["validation_at_20"]
    assert set(table) == {"flock/3", "circles/3"}
    assert table["circles/3"]["ratio"] is None  # constant turn is exact there: metres only
    assert table["flock/3"]["ratio"] > 0 and table["flock/3"]["rmse_m_with_gain"] > 0
    with pytest.raises(ValueError, match="members"):
        fit_gain(p, fit, ["no_such_member"])
    with pytest.raises(ValueError, match="flight_steps"):
        fit_gain(p, HorizonGainFit(flight_steps=50, horizon=200))
    tracked = predictors.get("gkae", tracked=True)
    with pytest.raises(ValueError, match="clean-track"):
        fit_gain(getattr(tracked, "inner", tracked), fit, ["flock"])


def test_the_shipped_clean_gkae_carries_its_fitted_gains_and_the_ablation_inherits_them():
    gkae, nograph = predictors.get("gkae"), predictors.get("gkae_nograph")
    gain = gkae.horizon_gain
    assert gain is not None and gain.ndim == 1 and len(gain) == gkae.info["horizon_gain"]["fit"]["horizon"]
    np.testing.assert_array_equal(nograph.horizon_gain, gain)
    assert predictors.get("kae").horizon_gain is None  # fitted for the GKAE's file only
    tracked = predictors.get("gkae", tracked=True)
    assert getattr(tracked, "inner", tracked).horizon_gain is None
