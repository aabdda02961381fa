"""The clean-track blend (predictors.learned.clean_blend): the turn miss and the gains by hand,
the blend through sense against the learned and the constant-turn forecasts it mixes, its file
round trip, and the fit on a tiny budget."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

import predictors
from covert_env.config import make_config
from predictors.classical.constant_turn import ConstantTurn
from predictors.learned.clean_blend import CleanTrackBlend, turn_miss
from predictors.training.clean_blend import CleanFit, fit

torch.set_num_threads(1)


def _straight(L=2, H=10, step=2.0, start=1000.0):
    t = np.arange(H, dtype=float)
    xy = np.stack([start + step * t, np.full(H, start), np.full(H, 300.0)], -1)  # along x at `step` m per step
    return np.repeat(xy[None, :, None], L, axis=2)  # (1, H, L, 3)


def test_the_turn_miss_by_hand():
    prev = _straight()
    ct = ConstantTurn()
    newest = prev[:, -1] + np.array([2.0 * 80, 0.0, 0.0])  # 80 steps further on the same line
    newest[0, 1, 1] += 3.0  # the second UAV 3 m off it
    miss = turn_miss(ct, prev, np.full((1, 2), 80), newest, 80)
    np.testing.assert_allclose(miss, [[0.0, 3.0]], atol=1e-6)
    half = turn_miss(ct, prev, np.full((1, 2), 40), prev[:, -1] + np.array([80.0, 3.0, 0.0]), 80)
    np.testing.assert_allclose(half, [[12.0, 12.0]], atol=1e-6)  # scaled by (80 / 40)^2
    none = turn_miss(ct, prev, np.array([[0, 80]]), newest, 80)
    assert np.isnan(none[0, 0]) and none[0, 1] == pytest.approx(3.0, abs=1e-6)


def test_gains_by_bin_hold_past_the_fit_and_are_zero_for_a_first_sight():
    blend = CleanTrackBlend(np.array([1.0, 10.0]), np.array([[1.0, 0.5], [0.2, 0.1], [-1.0, -2.0]]),
                            np.array([[0.0, 0.0], [0.3, 0.4], [1.0, 0.9]]))
    a, b = blend.gains(np.array([[0.5, 1.0, 50.0, np.nan]]), 3)
    assert a.shape == b.shape == (1, 3, 4)
    np.testing.assert_array_equal(a[0], [[1.0, 0.2, -1.0, 0.0], [0.5, 0.1, -2.0, 0.0], [0.5, 0.1, -2.0, 0.0]])
    np.testing.assert_array_equal(b[0], [[0.0, 0.3, 1.0, 0.0], [0.0, 0.4, 0.9, 0.0], [0.0, 0.4, 0.9, 0.0]])
    again = CleanTrackBlend.from_info(blend.to_info())
    for k in ("edges", "ct_gain", "cv_gain"):
        np.testing.assert_array_equal(getattr(again, k), getattr(blend, k))
    with pytest.raises(ValueError, match="ct_gain must lie in"):
        CleanTrackBlend(np.array([1.0]), np.full((2, 3), 1.5), np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"cv_gain must have shape \(2, horizon\)"):
        CleanTrackBlend(np.array([1.0]), np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="reference_steps must be an integer"):
        CleanTrackBlend(np.array([1.0]), np.zeros((2, 3)), np.zeros((2, 3)), reference_steps=0)


def _episode(p, flight, interval=80, instants=4, horizon=100):
    p.reset(len(flight))
    return [p.sense(flight[:, i * interval : i * interval + 10], horizon, elapsed_steps=interval if i else 0)
            for i in range(instants)]


@pytest.fixture(scope="module")
def flight():
    from predictors.training.families import simulate_flight

    return np.stack([simulate_flight("flock", 4, 500, np.random.default_rng(s)) for s in (1, 2)])  # (2, 500, 4, 3)


def test_zero_gains_give_the_learned_forecast_and_unit_turn_gains_give_constant_turn(flight):
    base = copy.deepcopy(predictors.get("gkae")).for_scenario(make_config("paper"))
    base.clean_blend = None
    plain = _episode(base, flight)
    zero = copy.deepcopy(base)
    zero.clean_blend = CleanTrackBlend(np.array([1.0]), np.zeros((2, 5)), np.zeros((2, 5)))
    for a, b in zip(plain, _episode(zero, flight)):
        np.testing.assert_array_equal(a, b)
    turn = copy.deepcopy(base)
    turn.clean_blend = CleanTrackBlend(np.array([1.0]), np.ones((2, 5)), np.zeros((2, 5)))
    got = _episode(turn, flight)
    np.testing.assert_array_equal(got[0], plain[0])  # a first sight keeps the learned forecast
    ct = ConstantTurn()
    ct.limits = base.limits
    for i in (1, 2, 3):
        np.testing.assert_allclose(got[i], ct.predict_batch(flight[:, i * 80 : i * 80 + 10], 100), atol=1e-9)
        assert np.abs(got[i] - plain[i]).max() > 0.1


def test_the_shipped_clean_model_carries_a_blend_and_the_tracked_one_does_not():
    assert isinstance(predictors.get("gkae").clean_blend, CleanTrackBlend)
    assert getattr(predictors.get("gkae+tracker").inner, "clean_blend", None) is None


def test_a_tiny_fit_writes_gains_that_load_and_refuses_a_tracked_model(tmp_path):
    model = predictors.get("gkae")
    model.clean_blend = None
    blend, report = fit(model, CleanFit(swarm_sizes=(3,), intervals=(80,), flights=2, instants=3, horizon=80, smooth=3),
                        members=["circles", "flock"], progress=None)
    assert blend.ct_gain.shape == (6, 80) and set(report["relative_mse_at_80"]) == {"circles/3/80", "flock/3/80"}
    assert report["relative_mse_at_80"]["flock/3/80"]["count"] == 2 * 2 * 3  # flights x later instants x UAVs
    model.info = {**model.info, "clean_blend": blend.to_info()}
    model.save(tmp_path / "g.pt")
    loaded = predictors.get("gkae", path=tmp_path / "g.pt")
    np.testing.assert_allclose(loaded.clean_blend.ct_gain, np.round(blend.ct_gain, 6))
    with pytest.raises(ValueError, match="horizon=40 must be at least the longest interval, 150"):
        fit(model, CleanFit(horizon=40), members=["flock"], progress=None)
    with pytest.raises(ValueError, match="clean-track blend is for a clean-track model"):
        fit(predictors.get("gkae+tracker").inner, CleanFit(flights=1, instants=2), members=["flock"], progress=None)
