"""The tracker's track consistency and the consistency blend of tracked learned models (round 11).

The consistency is high where a UAV kept its turn over the interval and falls where it changed
it; NaN at a first sight and where a UAV is not sensed; the compiled tracker reports the same
numbers as the reference, and recording it changes no estimate. The blend is l + a (m - l) +
b (s - l) per noise level, bin and step: all gains 0 is the learned forecast bit for bit, a = 1
the tracker's constant turn, b = 1 its straight line; first sights keep the shipped forecast.
The fit's least squares recover planted gains."""

from __future__ import annotations

import copy

import numpy as np
import pytest

import predictors
from covert_env.config import make_config
from predictors.learned.consistency_blend import ConsistencyBlend, nearest_distance, swarm_alignment
from predictors.tracking.compiled import available, new_tracker
from predictors.tracking.tracker import Tracker, TrackerConfig
from predictors.training.consistency_blend import (ConsistencyFit, kept_parts, main, relative_mse, solve_gains,
                                                  solve_kept_gain)
from predictors.training.families import simulate_flight
from predictors.training.tracked_data import sense_flight

CONFIG = make_config("flocking", num_uavs=4, sensing_noise_m=1.0)


def arc(turn_per_step: np.ndarray, steps: int, speed: float = 2.0) -> np.ndarray:
    """One UAV's positions (steps, 3) flying the given turn (rad per step) at each step, from the origin."""
    heading = np.cumsum(turn_per_step[:steps])
    xy = np.cumsum(speed * np.stack([np.cos(heading), np.sin(heading)], -1), axis=0)
    return np.concatenate([xy, np.full((steps, 1), 100.0)], -1)


def two_instants(paths: np.ndarray, noise_m: float, seed: int = 0, H: int = 10, S: int = 80) -> list[np.ndarray]:
    """Tracks (B, H, L, 3) at steps H - 1 and H - 1 + S of paths (B, T, L, 3), with noise."""
    rng = np.random.default_rng(seed)
    return [paths[:, k - H + 1 : k + 1] + rng.normal(0.0, noise_m, (paths.shape[0], H, paths.shape[2], 3))
            for k in (H - 1, H - 1 + S)]


def consistency_of(tracks, tracker: Tracker, visible=None) -> np.ndarray:
    tracker.reset(len(tracks[0]))
    tracker.record_consistency = True
    tracker.update(tracks[0])
    first = tracker.consistency.copy()
    tracker.update(tracks[1], visible, elapsed_steps=80)
    return first, tracker.consistency.copy()


def test_a_held_turn_is_consistent_and_a_changed_one_is_not():
    T = 100
    held = arc(np.full(T, 0.02), T)
    changed = arc(np.where(np.arange(T) < 40, 0.02, -0.02), T)
    straight_then_turn = arc(np.where(np.arange(T) < 40, 0.0, 0.03), T)
    paths = np.stack([held, changed, straight_then_turn], 1)[None]  # (1, T, 3 UAVs, 3)
    first, c = consistency_of(two_instants(paths, 1.0), Tracker(TrackerConfig()))
    assert np.isnan(first).all()  # no earlier instant
    assert c[0, 0] > 15.0
    assert c[0, 1] < c[0, 0] - 20.0 and c[0, 2] < c[0, 0] - 20.0


def test_consistency_is_nan_where_a_uav_is_not_sensed_and_recording_changes_no_estimate():
    truth = np.stack([simulate_flight("flock", 4, 200, np.random.default_rng([5, i])) for i in range(2)])
    tracks = two_instants(truth, 1.0, seed=1)
    visible = np.array([[True, False, True, True], [True, True, True, True]])
    tracks[1][~visible[:, None, :].repeat(10, 1)] = np.nan
    quiet = Tracker(TrackerConfig())
    quiet.reset(2)
    quiet.update(tracks[0])
    quiet.update(tracks[1], visible, elapsed_steps=80)
    assert np.isnan(quiet.consistency).all()  # not recorded
    loud = Tracker(TrackerConfig())
    _, c = consistency_of(tracks, loud, visible)
    assert np.isnan(c[0, 1]) and np.isfinite(np.delete(c.ravel(), 1)).all()
    for field in ("position", "velocity", "turn", "position_std", "turn_std"):
        np.testing.assert_array_equal(getattr(quiet.state, field), getattr(loud.state, field))


@pytest.mark.skipif(not available(), reason="the compiled tracker cannot run here (numba missing or numpy's complex product unknown)")
def test_the_compiled_tracker_reports_the_reference_consistency():
    truth = np.stack([simulate_flight("mixed", 4, 200, np.random.default_rng([6, i])) for i in range(3)])
    tracks = two_instants(truth, 2.0, seed=2)
    _, ref = consistency_of(tracks, Tracker(TrackerConfig()))
    _, fast = consistency_of(tracks, new_tracker(TrackerConfig(), backend="numba"))
    assert type(new_tracker(TrackerConfig(), backend="numba")).__name__ == "CompiledTracker"
    np.testing.assert_array_equal(ref, fast)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("config, dropout", [(TrackerConfig(), 0.0), (TrackerConfig(), 0.3),
                                             (TrackerConfig(measurement_std_m=2.0), 0.2),
                                             (TrackerConfig(turn_grid=201), 0.2)])  # > 128 filters: halved sums
def test_the_recorded_consistency_is_the_reference_from_the_state_before_the_correction(backend, config, dropout):
    """Both trackers take the consistency's first term from their own correction; the reference
    (:func:`track_consistency`) computes both terms from the state just before it, bit for bit."""
    if backend == "numba" and not available():
        pytest.skip("the compiled tracker cannot run here")
    from predictors.tracking.consistency import track_consistency

    rng = np.random.default_rng(7)
    truth = np.stack([simulate_flight("mixed", 4, 10 + 80 * 6, np.random.default_rng([7, i])) for i in range(3)])
    tracker = new_tracker(config, backend=backend)
    tracker.reset(3)
    tracker.record_consistency = True
    refs = []
    correct = tracker._correct

    def spy(z, vis):
        refs.append(track_consistency(tracker, z, vis))
        return correct(z, vis)

    tracker._correct = spy
    compared = 0
    for i in range(6):
        tracks = truth[:, 80 * i : 80 * i + 10] + rng.normal(0.0, 2.0, (3, 10, 4, 3))
        visible = np.ones((3, 4), bool) if i == 0 else rng.random((3, 4)) >= dropout
        tracker.update(np.where(visible[:, None, :, None], tracks, np.nan), visible, 0 if i == 0 else 80)
        if i == 0:
            assert np.isnan(tracker.consistency).all()
            continue
        np.testing.assert_array_equal(tracker.consistency.view(np.uint64), refs[-1].view(np.uint64))
        compared += int(np.isfinite(tracker.consistency).sum())
    assert compared >= 40  # most UAV-instants carry a value


def blend_of(a_bins, b_bins, K: int = 4, levels=(1.0, 5.0), edges=((0.0, 10.0), (0.0, 5.0)), alignment=None) -> ConsistencyBlend:
    """A blend whose gains are a_bins[level][bin] (and b) at every step, or a_bins[level][group][bin]
    with an alignment threshold."""
    a, b = np.asarray(a_bins, float), np.asarray(b_bins, float)
    if alignment is None:
        a, b = a[:, None], b[:, None]
    a, b = (np.repeat(x[..., None], K, -1) for x in (a, b))
    return ConsistencyBlend(np.array(levels), np.array(edges, float), a, b, alignment=alignment)


def test_gains_are_looked_up_by_nearest_noise_level_and_by_bin():
    blend = blend_of([[0.1, 0.2, 0.3], [-0.4, -0.5, -0.6]], [[0.0, 0.1, 0.2], [0.3, 0.4, 0.5]], K=2)
    c = np.array([[-1.0, 5.0, 20.0, np.nan], [-1.0, 2.0, 7.0, np.nan]])
    a, b = blend.gains(c, np.array([1.3, 3.0]), horizon=3)  # 3 m is nearer 5 m than 1 m in log
    assert a.shape == b.shape == (2, 3, 4)
    np.testing.assert_array_equal(a[0, 0], [0.1, 0.2, 0.3, 0.0])
    np.testing.assert_array_equal(a[1, 2], [-0.4, -0.5, -0.6, 0.0])  # step 3 holds the last fitted gain
    np.testing.assert_array_equal(b[1, 1], [0.3, 0.4, 0.5, 0.0])
    learned, turn, straight = (np.full((2, 3, 4, 3), v) for v in (1.0, 3.0, 11.0))
    out = blend.apply(learned, turn, straight, c, np.array([1.0, 5.0]))
    np.testing.assert_allclose(out[0, :, 1, 0], 1.0 + 0.2 * 2.0 + 0.1 * 10.0)
    np.testing.assert_array_equal(out[:, :, 3], learned[:, :, 3])  # NaN: unchanged


def test_a_blend_fitted_by_alignment_takes_each_uavs_group():
    blend = blend_of([[[0.1, 0.2, 0.3], [0.6, 0.7, 0.8]]] * 2, [[[0.0] * 3, [0.5] * 3]] * 2, K=1, alignment=0.8)
    c = np.array([[5.0, 5.0, 20.0]])
    a, b = blend.gains(c, np.array([1.0]), 2, alignment=np.array([[0.9, 0.2, 0.8]]))
    np.testing.assert_array_equal(a[0, 0], [0.7, 0.2, 0.8])
    np.testing.assert_array_equal(b[0, 1], [0.5, 0.0, 0.5])
    with pytest.raises(ValueError, match="alignment"):
        blend.gains(c, np.array([1.0]), 2)
    restored = ConsistencyBlend.from_info(blend.to_info())
    assert restored.alignment == 0.8
    np.testing.assert_array_equal(restored.ct_gain, blend.ct_gain)


@pytest.mark.parametrize("bad, match", [
    (dict(noise_levels_m=np.array([5.0, 1.0])), "noise_levels_m"),
    (dict(edges=np.array([[1.0, 0.0], [0.0, 5.0]])), "edges"),
    (dict(ct_gain=np.full((2, 1, 3, 2), -3.0)), "ct_gain"),
    (dict(cv_gain=np.full((2, 1, 2, 2), 0.5)), "cv_gain"),
    (dict(cv_gain=np.full((2, 3, 2), 0.5)), "cv_gain"),
    (dict(alignment=1.5), "alignment"),
])
def test_a_bad_blend_is_refused_by_name(bad, match):
    good = dict(noise_levels_m=np.array([1.0, 5.0]), edges=np.array([[0.0, 1.0], [0.0, 5.0]]),
                ct_gain=np.zeros((2, 1, 3, 2)), cv_gain=np.zeros((2, 1, 3, 2)))
    with pytest.raises(ValueError, match=match):
        ConsistencyBlend(**{**good, **bad})


def test_nearest_distance_and_the_four_groups_of_alignment_and_nearness():
    pos = np.array([[[0.0, 0.0, 100.0], [30.0, 40.0, 500.0], [300.0, 0.0, 100.0]]])
    np.testing.assert_allclose(nearest_distance(pos), [[50.0, 50.0, np.hypot(270.0, 40.0)]])
    assert np.isinf(nearest_distance(pos[:, :1])).all()
    blend = ConsistencyBlend(np.array([1.0]), np.array([[0.0]]), np.zeros((1, 4, 2, 1)), np.zeros((1, 4, 2, 1)),
                             alignment=0.8, near_m=100.0)
    groups = blend.group(np.array([[0.9, 0.9, 0.1, 0.1]]), (1, 4), np.array([[50.0, 500.0, 50.0, 500.0]]))
    np.testing.assert_array_equal(groups, [[3, 2, 1, 0]])  # aligned * 2 + near
    with pytest.raises(ValueError, match="nearest"):
        blend.group(np.zeros((1, 4)), (1, 4))
    with pytest.raises(ValueError, match="near_m"):
        ConsistencyBlend(np.array([1.0]), np.array([[0.0]]), np.zeros((1, 2, 2, 1)), np.zeros((1, 2, 2, 1)), near_m=-1.0)


def sensed(noise_m: float = 1.0, steps: int = 420, seed: int = 3):
    truth = np.stack([simulate_flight("mixed", 4, steps, np.random.default_rng([seed, i])) for i in range(3)])
    return sense_flight(truth, 80, 10, noise_m, 0.0, np.random.default_rng(seed))[1]


def drive(p, tracks, instants: int = 4):
    p.reset(len(tracks[0]))
    return [p.sense(tracks[i], 80, elapsed_steps=0 if i == 0 else 80) for i in range(instants)]


@pytest.fixture(scope="module")
def model():
    return predictors.get("gkae+tracker").for_scenario(CONFIG)


def with_gains(model, a: float, b: float):
    p = copy.deepcopy(model)
    p.inner.consistency_blend = blend_of([[a] * 3, [a] * 3], [[b] * 3, [b] * 3], K=80)
    return p


def test_zero_gains_forecast_as_without_the_blend_and_a_one_gives_constant_turn(model):
    tracks = sensed()
    plain = copy.deepcopy(model)
    plain.inner.consistency_blend = None
    want = drive(plain, tracks)
    zero = with_gains(model, 0.0, 0.0)
    got = drive(zero, tracks)
    for w, g in zip(want, got):
        np.testing.assert_array_equal(w, g)
    # a UAV the blend leaves alone keeps the limit flag of its learned forecast (it used to be
    # cleared when the held forecast was checked a second time, which undercounted the limits)
    assert zero.limited_forecasts == plain.limited_forecasts
    np.testing.assert_array_equal(zero.last_limited, plain.last_limited)
    turned = with_gains(model, 1.0, 0.0)
    out = drive(turned, tracks)
    np.testing.assert_array_equal(out[0], want[0])  # the first instant: first sights, no consistency
    t = turned._tracker
    use = np.isfinite(t.consistency) & ~t.broad
    assert use.sum() >= 8
    ct = t.forecast(80)
    np.testing.assert_allclose(np.moveaxis(out[-1], 1, 2)[use], np.moveaxis(ct, 1, 2)[use], atol=1e-6)
    straight = drive(with_gains(model, 0.0, 1.0), tracks)[-1]
    cv = t.state.forecast(80, turning=False)  # the same tracks: the same tracker state
    np.testing.assert_allclose(np.moveaxis(straight, 1, 2)[use], np.moveaxis(cv, 1, 2)[use], atol=1e-6)


def whole_swarm_blend(adapter, tracker, out, horizon, tracks, state, blend):
    """The blend over whole swarms, as before round 14's per-UAV gathering (zero-gain UAVs kept)."""
    use = np.isfinite(tracker.consistency) & ~tracker.broad
    if horizon < 2 or not use.any():
        return out
    est = tracker.state
    a, b = blend.gains(tracker.consistency, tracker.measurement_std_m, horizon,
                       swarm_alignment(est.velocity), nearest_distance(est.position))
    use &= (a != 0).any(axis=1) | (b != 0).any(axis=1)
    if not use.any():
        return out
    rows = use.any(axis=1)
    keep, count = adapter.last_limited, adapter.limited_forecasts
    learned = out[rows]
    mixed = (learned + a[rows][..., None] * (tracker.forecast(horizon)[rows] - learned)
             + b[rows][..., None] * (est.forecast(horizon, turning=False)[rows] - learned))
    held = adapter._held_blend(mixed, tracks[rows], None if state is None else state[rows], est.position[rows][:, None])
    limited = np.zeros(use.shape, dtype=bool)
    limited[rows] = adapter.last_limited & use[rows]
    before = keep if keep is not None else np.zeros(use.shape, dtype=bool)
    adapter.limited_forecasts = count - int((before & use).sum()) + int(limited.sum())
    out[rows] = np.where(use[rows][:, None, :, None], held, learned)
    adapter.last_limited = np.where(use, limited, before)
    return out


@pytest.mark.parametrize("noise_m", [1.0, 5.0])
def test_the_per_uav_blend_equals_the_blend_over_whole_swarms(model, noise_m, monkeypatch):
    import predictors.base

    tracks = sensed(noise_m, steps=660, seed=5)
    shipped = copy.deepcopy(model)
    got = drive(shipped, tracks, instants=7)
    t = shipped._tracker
    est = t.state
    a, b = shipped.inner.consistency_blend.gains(t.consistency, t.measurement_std_m, 80, swarm_alignment(est.velocity),
                                                 nearest_distance(est.position))
    blended = np.isfinite(t.consistency) & ~t.broad & ((a != 0).any(axis=1) | (b != 0).any(axis=1))
    assert 0 < blended.sum() < blended.size  # some UAVs blended, some left alone: both paths are exercised
    monkeypatch.setattr(predictors.base, "blend_tracked", whole_swarm_blend)
    reference = copy.deepcopy(model)
    want = drive(reference, tracks, instants=7)
    for w, g in zip(want, got):  # the bound check's vectorised math on other array shapes may change a last bit
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-9)
    assert shipped.limited_forecasts == reference.limited_forecasts
    np.testing.assert_array_equal(shipped.last_limited, reference.last_limited)


def planted_group(rng, n: int, a, b, edges, K: int = 3) -> dict:
    """Group stats of n UAV-instants whose truth is l + a (m - l) + b (s - l) with a, b per bin."""
    c = rng.uniform(-20, 40, n)
    bins = np.digitize(c, edges)
    D = rng.normal(0, 5, (n, K, 3, 2))
    r = np.einsum("nkxi,ni->nkx", D, np.stack([np.asarray(a)[bins], np.asarray(b)[bins]], -1))
    return {"c": c, "A": np.einsum("nkxi,nkxj->nkij", D, D), "b": np.einsum("nkxi,nkx->nki", D, r),
            "ct": ((r - D[..., 0]) ** 2).sum(-1), "learned": (r**2).sum(-1)}


def test_the_fit_recovers_planted_gains():
    rng = np.random.default_rng(0)
    edges = np.array([0.0, 20.0])
    a, b = [-0.8, 0.3, 0.9], [0.4, 0.1, 0.0]
    groups = [planted_group(rng, 300, a, b, edges) for _ in range(3)]
    ga, gb = solve_gains(groups, [1.0, 4.0, 1.0], edges)
    np.testing.assert_allclose(ga, np.repeat(np.array(a)[:, None], 3, 1), atol=1e-6)
    np.testing.assert_allclose(gb, np.repeat(np.array(b)[:, None], 3, 1), atol=1e-6)
    assert relative_mse(groups[0], ga, gb, edges, 1) < 1e-9  # the planted gains explain the truth
    far = solve_gains([planted_group(rng, 300, [-5.0] * 3, [2.0] * 3, edges)], [1.0], edges)
    assert far[0].min() == -2.0 and far[1].max() == 1.0  # clipped to the documented ranges


def test_the_fit_writes_a_model_file_that_loads_with_its_blend(tmp_path, capsys):
    out = tmp_path / "gkae_tracked.pt"
    assert main(["--model", "gkae", "--out", str(out), "--members", "circles,flock", "--flights", "1", "--instants", "3",
                 "--noise-levels", "1,5", "--intervals", "80", "--sizes", "4"]) == 0
    loaded = predictors.get("gkae", path=str(out))
    blend = loaded.consistency_blend
    assert blend is not None and blend.edges.shape == (2, 5) and blend.ct_gain.shape == (2, 2, 6, 160)
    assert blend.alignment == 0.8
    apart = tmp_path / "apart.pt"
    assert main(["--model", "gkae", "--out", str(apart), "--members", "circles,flock", "--flights", "1", "--instants", "3",
                 "--noise-levels", "1", "--intervals", "80", "--sizes", "4", "--apart-only"]) == 0
    kept = predictors.get("gkae", path=str(apart)).consistency_blend
    assert not kept.ct_gain[:, 1].any() and not kept.cv_gain[:, 1].any()  # aligned UAVs: the learned forecast
    assert kept.ct_gain[:, 0].any()
    far = tmp_path / "far.pt"
    assert main(["--model", "gkae", "--out", str(far), "--members", "circles,flock", "--flights", "1", "--instants", "3",
                 "--noise-levels", "1", "--intervals", "80", "--sizes", "4", "--apart-only", "--near", "200",
                 "--far-only"]) == 0
    shipped_kind = predictors.get("gkae", path=str(far)).consistency_blend
    assert shipped_kind.num_groups == 4 and shipped_kind.near_m == 200.0
    assert not shipped_kind.ct_gain[:, 1:].any() and not shipped_kind.cv_gain[:, 1:].any()  # only apart and far
    assert shipped_kind.ct_gain[:, 0].any()
    assert "MSE / constant turn at 80" in capsys.readouterr().out


def test_the_kept_horizon_gain_recovers_a_planted_gain_per_step_and_is_clipped():
    rng = np.random.default_rng(1)
    planted = np.array([-0.6, 0.2, 0.7])  # one gain per step k, the same in every bin
    groups = []
    for _ in range(3):
        D = rng.normal(0, 5, (200, 3, 3, 2))
        D[..., 1] = 0.0  # no straight-line term: the truth is l + a_k (m - l)
        r = D[..., 0] * planted[None, :, None]
        groups.append({"c": rng.uniform(-20, 40, 200), "A": np.einsum("nkxi,nkxj->nkij", D, D),
                       "b": np.einsum("nkxi,nkx->nki", D, r), "ct": ((r - D[..., 0]) ** 2).sum(-1), "learned": (r**2).sum(-1)})
    np.testing.assert_allclose(solve_kept_gain(groups, [1.0, 4.0, 1.0]), planted, atol=1e-9)
    far = solve_kept_gain([{**groups[0], "b": groups[0]["b"] * 10}], [1.0])  # gains -6, 2, 7
    np.testing.assert_array_equal(far, [-2.0, 1.0, 1.0])  # clipped to CT_GAIN_RANGE


def test_kept_parts_are_every_kept_part_or_only_the_formation():
    kept = np.array([False, True, True, True])  # apart and far blended; the other three kept
    assert kept_parts(kept, None) == []
    assert kept_parts(kept, "parts") == [1, 2, 3]
    assert kept_parts(kept, "formation") == [3]
    assert kept_parts(np.array([False, True]), "formation") == [1]


def test_a_formation_horizon_fit_gains_only_the_aligned_and_near_uavs(tmp_path):
    out = tmp_path / "formation.pt"
    assert main(["--model", "gkae", "--out", str(out), "--members", "circles,flock", "--flights", "1", "--instants", "3",
                 "--noise-levels", "1", "--intervals", "80", "--sizes", "4", "--apart-only", "--near", "200",
                 "--far-only", "--kept-horizon", "formation"]) == 0
    blend = predictors.get("gkae", path=str(out)).consistency_blend
    assert not blend.ct_gain[:, 1:3].any() and not blend.cv_gain[:, 1:].any()  # kept parts 1, 2 and every b
    formation = blend.ct_gain[:, 3]  # (levels, bins, K): one gain per step, the same in every bin
    assert formation.any() and (formation == formation[:, :1]).all()


@pytest.mark.parametrize("settings, match", [
    (dict(kept_horizon="all"), "kept_horizon"),
    (dict(kept_horizon="parts"), "kept_horizon"),
    (dict(apart_only=True, kept_horizon="formation"), "kept_horizon"),
    (dict(noise_levels_m=(5.0, 1.0)), "noise_levels_m"),
    (dict(quantiles=(50.0, 10.0)), "quantiles"),
    (dict(instants=1), "instants"),
    (dict(noise_levels_m=(0.0,)), "noise_levels_m"),
    (dict(alignment=2.0), "alignment"),
    (dict(alignment=None, apart_only=True), "apart_only"),
    (dict(far_only=True), "far_only"),
    (dict(near_m=-5.0), "near_m"),
])
def test_bad_fit_settings_are_refused_by_name(settings, match):
    with pytest.raises(ValueError, match=match):
        ConsistencyFit(**settings).validate()
