"""The benchmark's statistics and frontiers against hand-computed answers: the episode
bootstrap, the Wilson interval, paired differences, the tie rule, the frontier's
interpolation and the value of prediction."""

from __future__ import annotations

import functools
import itertools

import numpy as np
import pytest

import baselines
from covert_uav import frontier, stats
from covert_uav.evaluation import METRIC_NAMES, TIMING_METRICS, concatenate, run_episodes

X = np.array([0.1, 0.4, 0.35, 0.8, 0.05])


def test_bootstrap_mean_equals_a_hand_computed_bootstrap_on_a_fixed_array():
    est = stats.bootstrap_mean(X, np.random.default_rng(3))
    idx = np.random.default_rng(3).integers(0, 5, size=(stats.RESAMPLES, 5))  # the same draws, by hand
    means = np.array([sum(X[i] for i in row) / 5 for row in idx])
    low, high = np.percentile(means, [2.5, 97.5])
    assert est.value == pytest.approx(0.34) and est.method == "bootstrap"
    assert est.low == pytest.approx(low, abs=1e-15) and est.high == pytest.approx(high, abs=1e-15)
    np.testing.assert_allclose(est.draws, means, rtol=1e-12)


def test_bootstrap_draws_have_the_exact_bootstrap_variance():
    x = np.array([1.0, 2.0, 6.0])
    # all 27 equally likely resamples: the exact bootstrap distribution of the mean
    exact = np.array([np.mean(x[list(r)]) for r in itertools.product(range(3), repeat=3)])
    assert exact.var() == pytest.approx(((x - x.mean()) ** 2).mean() / 3)
    draws = stats.bootstrap_mean(x, stats.resample_indices(3, np.random.default_rng(0), 40000)).draws
    assert draws.mean() == pytest.approx(exact.mean(), rel=0.01)
    assert draws.var() == pytest.approx(exact.var(), rel=0.03)


def test_weighted_bootstrap_mean_is_the_pooled_mean_over_steps():
    episodes = [np.array([1.0, 0.0, 1.0]), np.array([0.0]), np.array([1.0, 1.0])]
    values = [e.mean() for e in episodes]
    est = stats.bootstrap_mean(values, np.random.default_rng(1), weights=[len(e) for e in episodes])
    assert est.value == pytest.approx(np.concatenate(episodes).mean())
    pooled = stats.bootstrap_statistic(episodes, np.mean, est_indices := stats.resample_indices(3, np.random.default_rng(1)))
    np.testing.assert_allclose(pooled.draws, stats.bootstrap_mean(values, est_indices, [3, 1, 2]).draws, rtol=1e-12)
    with pytest.raises(ValueError, match="NaN value must have weight 0"):
        stats.bootstrap_mean([np.nan, 1.0], np.random.default_rng(0), weights=[1, 1])


def test_pooled_statistic_vectorised_equals_the_loop():
    rng = np.random.default_rng(5)
    groups = [rng.random(7) for _ in range(4)]
    idx = stats.resample_indices(4, np.random.default_rng(2), 300)
    p95 = functools.partial(np.percentile, q=95)
    fast = stats.bootstrap_statistic(groups, p95, idx)
    slow = [np.percentile(np.concatenate([groups[i] for i in row]), 95) for row in idx]
    np.testing.assert_allclose(fast.draws, slow, rtol=1e-12)
    assert fast.value == pytest.approx(np.percentile(np.concatenate(groups), 95))


def test_wilson_interval_known_values():
    z2 = 1.959963984540054 ** 2
    assert stats.wilson_interval(0, 16) == pytest.approx((0.0, z2 / (16 + z2)))  # 0 of n: [0, z^2/(n + z^2)]
    assert stats.wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert stats.wilson_interval(16, 16)[1] == 1.0
    est = stats.binomial([True, False, False, False], np.random.default_rng(0))
    assert est.value == 0.25 and est.method == "wilson" and (est.low, est.high) == stats.wilson_interval(1, 4)
    with pytest.raises(ValueError, match="successes"):
        stats.wilson_interval(5, 4)


def test_paired_difference_of_identical_rows_is_exactly_zero():
    idx = stats.resample_indices(5, np.random.default_rng(9))
    a, b = stats.bootstrap_mean(X, idx), stats.bootstrap_mean(X.copy(), idx)
    d = stats.difference(a, b)
    assert (d.value, d.low, d.high) == (0.0, 0.0, 0.0) and not d.excludes_zero
    assert not np.any(d.draws)
    undefined = stats.Estimate(None, None, None, "ratio")  # a metric one row does not have
    assert stats.difference(a, undefined).value is None and stats.difference(undefined, a).low is None
    with pytest.raises(ValueError, match="same resample indices"):
        stats.difference(a, stats.bootstrap_mean(X, stats.resample_indices(5, np.random.default_rng(1), 10)))
    shifted = stats.difference(stats.bootstrap_mean(X + 0.1, idx), a)
    assert shifted.value == pytest.approx(0.1) and shifted.low == pytest.approx(0.1) and shifted.excludes_zero


def test_paired_differences_of_two_identical_runs_are_zero_for_every_metric():
    def run():
        return run_episodes(baselines.get("covert_first", "hard"), "hard", [0, 1, 2], 25, predictor="last_seen")

    idx = stats.resample_indices(3, np.random.default_rng(4))
    first, second = stats.metric_intervals(run(), idx), stats.metric_intervals(run(), idx)
    for name in METRIC_NAMES:
        if name in TIMING_METRICS or first[name].value is None:
            continue
        d = stats.difference(first[name], second[name])
        assert (d.value, d.low, d.high) == (0.0, 0.0, 0.0), name
        assert first[name].low <= first[name].value <= first[name].high, name


def test_per_episode_metrics_and_chunks_of_seeds_give_the_same_evaluation():
    controller = baselines.get("covert_first", "hard")
    whole = run_episodes(controller, "hard", [4, 5, 6], 20, predictor="constant_turn")
    parts = concatenate([run_episodes(controller, "hard", [4], 20, predictor="constant_turn"),
                         run_episodes(controller, "hard", [5, 6], 20, predictor="constant_turn")])
    assert len(whole.episodes) == 3 and whole.per_episode("link_satisfaction").shape == (3,)
    assert whole.metrics.link_satisfaction == pytest.approx(whole.per_episode("link_satisfaction").mean())
    keep = [k for k in METRIC_NAMES if k not in TIMING_METRICS]
    assert {k: whole.metrics.as_dict()[k] for k in keep} == {k: parts.metrics.as_dict()[k] for k in keep}
    np.testing.assert_array_equal(whole.records.episode, parts.records.episode)
    np.testing.assert_array_equal(whole.records.rx_ratio, parts.records.rx_ratio)


def test_the_tie_rule_is_interval_overlap():
    e = lambda low, high: stats.Estimate((low + high) / 2, low, high, "bootstrap")
    assert stats.tied(e(0.1, 0.3), e(0.25, 0.5)) and stats.tied(e(0.1, 0.3), e(0.3, 0.5))
    assert not stats.tied(e(0.1, 0.3), e(0.31, 0.5))
    assert stats.tied(e(0.1, 0.3), stats.Estimate(None, None, None, "bootstrap"))  # undefined: never ranked


def test_frontier_reach_on_a_known_curve():
    # (detection, links): 10% detected at 0.9, 0% at 0.5, then silence; at 1%: 0.5 + 0.01 / 0.1 * 0.4
    assert frontier.reach([0.1, 0.0, 0.0], [0.9, 0.5, 0.0], 0.01) == pytest.approx(0.54)
    assert frontier.reach([0.5, 0.0], [0.9, 0.0], 0.01) == pytest.approx(0.9 * 0.01 / 0.5)  # time-sharing with silence
    assert frontier.reach([0.005, 0.2, 0.0], [0.7, 0.95, 0.0], 0.01) == pytest.approx(0.7 + 0.005 / 0.195 * 0.25)
    assert frontier.reach([0.0, 0.001], [0.3, 0.6], 0.01) == pytest.approx(0.6)  # every point below the level
    assert np.isnan(frontier.reach([0.2, 0.3], [0.9, 0.95], 0.01))  # no point at or below it
    draws = frontier.reach(np.array([[0.1, 0.0], [0.02, 0.0]]), np.array([[0.9, 0.5], [0.9, 0.5]]), 0.01)
    np.testing.assert_allclose(draws, [0.54, 0.7])  # row by row


def test_value_at_detection_and_value_of_prediction_with_paired_intervals():
    idx = stats.resample_indices(4, np.random.default_rng(0))
    rows = {  # per-episode detection and links of three points of one forecaster
        "a": ([0.10, 0.12, 0.08, 0.10], [0.90, 0.92, 0.88, 0.90]),
        "b": ([0.0, 0.0, 0.0, 0.0], [0.50, 0.52, 0.48, 0.50]),
    }
    points = []
    for label, (d, l) in rows.items():
        est = {k: stats.bootstrap_mean(l, idx) for k in frontier.POINT_METRICS}
        est["detection_rate"] = stats.bootstrap_mean(d, idx)
        points.append((label, 1.0, est))
    curve = frontier.make_curve("mine", points)
    assert [p.label for p in curve.points] == ["a", "b", "silence"]
    value = frontier.value_at_detection(curve, 0.01)
    assert value.value == pytest.approx(0.54) and value.low <= 0.54 <= value.high
    bound, baseline = stats.bootstrap_mean([0.9] * 4, idx), stats.bootstrap_mean([0.4, 0.45, 0.35, 0.4], idx)
    vop = frontier.value_of_prediction(value, baseline, bound)
    assert vop.value == pytest.approx((0.54 - 0.4) / 0.5)
    assert frontier.value_of_prediction(bound, baseline, bound).value == 1.0
    zero = frontier.value_of_prediction(baseline, baseline, bound)
    assert (zero.value, zero.low, zero.high) == (0.0, 0.0, 0.0)
    assert frontier.value_of_prediction(bound, bound, bound).value is None  # no gap to close
