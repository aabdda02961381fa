"""The broad-instant blend (round 5) and the turn-history features computed only for a gate that reads them.

At a broad instant a model with ``broad_blend`` g forecasts mixture + g (learned - mixture): g = 0 is the
round-4 rule bit for bit, g = 1 the learned forecast, g = 0.5 halfway; settled UAVs keep the learned
forecast. The fit's gains have a known answer on hand-made sums. A model whose gate does not read the
turn history never computes it, and forecasts bit for bit as when it is computed."""

from __future__ import annotations

import copy

import numpy as np
import pytest

import predictors
from covert_env.config import make_config
from predictors.base import blend_gain, swarm_alignment
from predictors.learned import features
from predictors.learned.base import LearnedPredictor
from predictors.training.broad_blend import fit_gains, relative_error
from predictors.training.families import simulate_flight
from predictors.training.tracked_data import sense_flight

CONFIG = make_config("flocking", num_uavs=4, sensing_noise_m=2.0)


def sensed(noise_m: float = 2.0, steps: int = 420, seed: int = 3):
    truth = np.stack([simulate_flight("flock", 4, steps, np.random.default_rng([seed, i])) for i in range(3)])
    return sense_flight(truth, 80, 10, noise_m, 0.0, np.random.default_rng(seed))[1]


def drive(p, tracks, instants):
    p.reset(len(tracks[0]))
    return [p.sense(tracks[i], 80, elapsed_steps=0 if i == 0 else 80) for i in range(instants)]


@pytest.fixture(scope="module")
def model():
    return predictors.get("gkae+tracker")


def with_blend(model, gains):
    """The model with ``gains`` for every broad UAV (the shipped aligned gains taken off)."""
    p = copy.deepcopy(model).for_scenario(CONFIG)
    p.inner.broad_blend = None if gains is None else np.asarray(gains, dtype=float)
    p.inner.broad_blend_aligned = None
    return p


def test_blend_gain_holds_its_last_value_and_refuses_bad_gains():
    np.testing.assert_array_equal(blend_gain([0.1, 0.2, 0.3], 5), [0.1, 0.2, 0.3, 0.3, 0.3])
    np.testing.assert_array_equal(blend_gain([0.1, 0.2, 0.3], 2), [0.1, 0.2])
    assert blend_gain(None, 4) is None
    for bad in ([], [1.5], [-0.1], [[0.2]], [np.nan]):
        with pytest.raises(ValueError, match="broad_blend"):
            blend_gain(bad, 3)


def test_at_broad_instants_the_blend_is_mixture_plus_g_times_the_correction(model):
    tracks = sensed()
    mixture = drive(with_blend(model, None), tracks, 2)
    zero = drive(with_blend(model, np.zeros(80)), tracks, 2)
    off = with_blend(model, None)
    off.inner.mixture_where_broad = False
    learned = drive(off, tracks, 2)
    one = drive(with_blend(model, np.ones(80)), tracks, 2)
    np.testing.assert_array_equal(zero[0], mixture[0])  # g = 0: the round-4 rule bit for bit
    np.testing.assert_array_equal(zero[1], learned[1])  # settled at the second instant: the learned forecast
    assert np.abs(learned[0] - mixture[0]).max() > 0.5  # the first instant at 2 m is broad: they differ
    np.testing.assert_allclose(one[0], learned[0], atol=1e-9)
    for gains in (np.full(80, 0.5), np.linspace(0.0, 1.0, 80)):
        p = with_blend(model, gains)
        blend = drive(p, tracks, 1)[0]
        free = ~p.last_limited  # a blend that breaks the turn bound is projected onto it (a few, late steps)
        assert free.mean() > 0.75
        expected = mixture[0] + gains[None, :, None, None] * (learned[0] - mixture[0])
        np.testing.assert_allclose(np.moveaxis(blend, 2, 1)[free], np.moveaxis(expected, 2, 1)[free], atol=1e-9)



def test_swarm_alignment_known_answers():
    one_heading = np.tile([[3.0, 0.0, 0.0]], (1, 4, 1))
    np.testing.assert_allclose(swarm_alignment(one_heading), 1.0)
    np.testing.assert_allclose(swarm_alignment(np.array([[[1.0, 0, 0], [-2.0, 0, 5.0]]])), -1.0)  # vertical ignored
    a = np.radians([0.0, 120.0, 240.0])
    np.testing.assert_allclose(swarm_alignment(np.stack([np.cos(a), np.sin(a), 0 * a], -1)[None]), -0.5)  # others' mean: -u/2
    np.testing.assert_array_equal(swarm_alignment(np.ones((2, 1, 3))), 0.0)  # a UAV alone
    right = np.array([[[1.0, 0, 0], [1.0, 0, 0], [0.0, 1.0, 0]]])
    np.testing.assert_allclose(swarm_alignment(right)[0], [0.5, 0.5, 0.0])


def test_a_broad_uav_flying_with_its_swarm_takes_the_aligned_gains(model):
    tracks = sensed()
    tracks[:, :, :, 0] = tracks[:, :, ::-1, 0].copy()  # UAV 0 of every swarm flown backwards: against the others
    mixture = drive(with_blend(model, None), tracks, 1)[0]
    off = with_blend(model, None)
    off.inner.mixture_where_broad = False
    learned = drive(off, tracks, 1)[0]
    p = with_blend(model, np.zeros(80))
    p.inner.broad_blend_aligned, p.inner.broad_alignment = np.ones(80), 0.2
    blend = drive(p, tracks, 1)[0]
    aligned = p.last_alignment >= 0.2  # (B, L)
    assert not aligned[:, 0].any() and aligned[:, 1:].mean() > 0.5
    free = ~p.last_limited
    for b, l in zip(*np.nonzero(free)):
        np.testing.assert_allclose(blend[b, :, l], (learned if aligned[b, l] else mixture)[b, :, l], atol=1e-9)
    assert np.abs(learned - mixture)[:, :, 1:].max() > 0.5  # the aligned UAVs' gains changed their forecast


def test_the_fitted_gain_is_the_least_squares_share_on_hand_made_sums():
    rng = np.random.default_rng(0)
    d = rng.normal(size=(50, 6, 3))
    noise = rng.normal(size=(50, 6, 3))
    groups, weights = {}, {}
    for key, share, scale in (("a", 0.3, 1.0), ("b", 0.3, 100.0)):  # same share, errors 100x apart
        r = scale * (share * d + 1e-3 * noise)  # y - m
        dd = scale * d
        groups[key] = {"num": (dd * r).sum((0, 2)), "den": (dd * dd).sum((0, 2)), "mix": (r * r).sum((0, 2)),
                       "learned": ((r - dd) ** 2).sum((0, 2)), "count": np.array(50)}
        weights[key] = 1.0
    g = fit_gains(groups, weights)
    np.testing.assert_allclose(g, 0.3, atol=2e-3)
    err = relative_error(groups["a"], g)
    assert (err < 1.0).all() and (err < relative_error(groups["a"], np.zeros(6))).all()
    np.testing.assert_allclose(relative_error(groups["a"], np.ones(6)), groups["a"]["learned"] / groups["a"]["mix"])
    assert (fit_gains({"a": {**groups["a"], "num": -groups["a"]["num"]}}, {"a": 1.0}) == 0).all()  # never reversed
    smooth = fit_gains(groups, weights, smooth=3)
    assert smooth.shape == g.shape


def test_the_turn_history_is_computed_only_for_a_gate_that_reads_it_and_forecasts_do_not_change(model, monkeypatch):
    tracks = sensed(1.0)
    p = with_blend(model, None)
    assert p.inner.gate is not None and not p.inner.reads_history
    calls = []
    original = features.turn_history_features
    monkeypatch.setattr(features, "turn_history_features", lambda *a: calls.append(1) or original(*a))
    lean = drive(p, tracks, 4)
    assert calls == []  # the shipped gate does not read it: never computed
    monkeypatch.setattr(LearnedPredictor, "reads_history", property(lambda self: True))
    full = drive(with_blend(model, None), tracks, 4)
    assert len(calls) >= 4  # computed at every instant, as before round 5
    for a, b in zip(lean, full):
        np.testing.assert_array_equal(a, b)


def test_the_blend_fit_runs_on_a_tiny_budget_and_its_file_carries_the_gains(tmp_path):
    from predictors.training.broad_blend import main

    out = tmp_path / "blend.pt"
    assert main(["--model", "gkae", "--members", "flock,circles", "--flights", "1", "--noise-levels", "2",
                 "--out", str(out), "--report", str(tmp_path / "fit.json")]) == 0
    loaded = predictors.get("gkae", path=out)
    assert loaded.broad_blend is not None and loaded.broad_blend.shape == (160,)
    assert ((loaded.broad_blend >= 0) & (loaded.broad_blend <= 1)).all()
    assert list(loaded.info["broad_blend"]["fit"]["noise_levels_m"]) == [2.0]
    split = tmp_path / "split.pt"
    main(["--model", "gkae", "--members", "flock,circles", "--flights", "1", "--noise-levels", "2", "--alignment", "0.8",
          "--out", str(split)])
    aligned = predictors.get("gkae", path=split)
    assert aligned.broad_alignment == 0.8 and aligned.broad_blend_aligned.shape == (160,)
    assert ((aligned.broad_blend_aligned >= 0) & (aligned.broad_blend_aligned <= 1)).all()
    again = tmp_path / "again.pt"
    main(["--model", "gkae", "--members", "flock,circles", "--flights", "1", "--noise-levels", "2", "--out", str(again)])
    np.testing.assert_array_equal(predictors.get("gkae", path=again).broad_blend, loaded.broad_blend)  # deterministic


def test_bad_fit_settings_are_refused_naming_the_field():
    from predictors.training.broad_blend import BlendFit

    with pytest.raises(ValueError, match="noise_levels_m"):
        BlendFit(noise_levels_m=()).validate()
    with pytest.raises(ValueError, match="flights"):
        BlendFit(flights=0).validate()
    with pytest.raises(ValueError, match="exact_weight"):
        BlendFit(exact_weight=-1.0).validate()
    with pytest.raises(ValueError, match="alignment"):
        BlendFit(alignment=1.5).validate()
