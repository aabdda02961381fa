"""Predictors: known answers, exactness on the models they assume, input checking, eval-predictors."""

from __future__ import annotations

import json

import numpy as np
import pytest

import predictors
from covert_uav import cli
from predictors.classical.constant_turn import ConstantTurn
from predictors.classical.constant_velocity import ConstantVelocity
from predictors.training.windows import make_windows
from predictors.classical.dmd import DelayDMD, NotFittedError
from predictors.classical.last_seen import LastSeen
from predictors.tracking.limits import PhysicalLimits
from predictors.evaluation.metrics import eps_pred, rmse_by_horizon


@pytest.fixture(scope="module")
def ready() -> dict[str, predictors.Predictor]:
    """Every registered predictor, loaded once (dmd fits its default model in about a second)."""
    return {name: predictors.get(name) for name in predictors.available()}


@pytest.fixture(scope="module")
def paper_windows():
    return make_windows("paper", "test", 1)


def circles(turn_per_step: np.ndarray, step_m: float, length: int, seed: int = 0) -> np.ndarray:
    """Exact constant-turn flights (length, L, 3): displacement k is step_m * e^{i(phi0 + k delta_l)}."""
    rng = np.random.default_rng(seed)
    L = len(turn_per_step)
    phi0 = rng.uniform(0, 2 * np.pi, L)
    k = np.arange(length - 1)[:, None]
    steps = step_m * np.exp(1j * (phi0 + k * turn_per_step))
    planar = rng.uniform(0, 1000, L) + 1j * rng.uniform(0, 1000, L) + np.concatenate([np.zeros((1, L)), np.cumsum(steps, axis=0)])
    return np.stack([planar.real, planar.imag, np.full(planar.shape, 300.0)], axis=-1)


# --- every registered predictor -------------------------------------------------------


def test_every_registered_predictor_returns_forecast_shapes(ready):
    track = circles(np.array([0.025, -0.01, 0.0, 0.05]), 2.0, 10)
    for name, predictor in ready.items():
        forecast = predictor.predict(track, 7)
        assert forecast.shape == (7, 4, 3), name
        assert np.isfinite(forecast).all(), name
        assert predictor.predict_batch(np.stack([track, track + 5.0]), 3).shape == (2, 3, 4, 3), name


def test_registry_lists_the_classical_predictors():
    assert {"last_seen", "constant_velocity", "constant_turn", "dmd"} <= set(predictors.available())
    assert isinstance(predictors.get("constant_turn"), ConstantTurn)
    assert isinstance(predictors.get("dmd"), DelayDMD)


#: bounds no forecast reaches: for known answers on synthetic, unphysical motion
NO_LIMITS = PhysicalLimits(1e9, 1e9)

NUMPY_PREDICTORS = ("last_seen", "constant_velocity", "constant_turn", "dmd")


def test_batched_equals_one_by_one(ready, paper_windows):
    tracks = paper_windows.tracks[:5]
    for name, predictor in ready.items():
        batched = predictor.predict_batch(tracks, 20)
        single = np.stack([predictor.predict(t, 20) for t in tracks])
        # float64 numpy predictors agree to rounding; learned (float32) ones to a millimetre
        atol = 1e-9 if name in NUMPY_PREDICTORS else 1e-3
        np.testing.assert_allclose(batched, single, rtol=0, atol=atol, err_msg=name)


def test_short_track_nan_and_wrong_shape_are_value_errors_naming_the_problem(ready):
    track = circles(np.full(3, 0.02), 2.0, 10)
    for name, predictor in ready.items():
        with pytest.raises(ValueError, match="H=1"):
            predictor.predict_batch(track[None, :1], 5)
        bad = track.copy()
        bad[4, 1, 0] = np.nan
        with pytest.raises(ValueError, match="finite"):
            predictor.predict(bad, 5)
        with pytest.raises(ValueError, match=r"shape \(H, L, 3\)"):
            predictor.predict(track[..., :2], 5)
        with pytest.raises(ValueError, match=r"shape \(B, H, L, 3\)"):
            predictor.predict_batch(track, 5)
        with pytest.raises(ValueError, match="horizon"):
            predictor.predict(track, 0)


def test_track_shorter_than_a_predictor_needs_names_the_minimum():
    track = circles(np.full(2, 0.02), 2.0, 2)
    with pytest.raises(ValueError, match="at least 3, got H=2"):
        ConstantTurn().predict(track, 5)
    with pytest.raises(ValueError, match="at least 5, got H=4"):
        DelayDMD(delays=4).fit(circles(np.full(2, 0.02), 2.0, 50)).predict(circles(np.full(2, 0.02), 2.0, 4), 5)


# --- classical predictors: known answers -----------------------------------------------


def test_last_seen_holds_the_last_position():
    track = np.array([[[0.0, 0.0, 300.0]], [[1.0, 2.0, 300.0]], [[3.0, 5.0, 300.0]]])
    expected = np.array([[[3.0, 5.0, 300.0]]] * 4)
    np.testing.assert_array_equal(LastSeen().predict(track, 4), expected)


def test_constant_velocity_extends_the_last_step():
    track = np.array([[[0.0, 0.0, 300.0]], [[1.0, 2.0, 300.0]], [[2.2, 3.6, 300.0]]])  # last step (1.2, 1.6, 0): 2 m
    expected = np.array([[[3.4, 5.2, 300.0]], [[4.6, 6.8, 300.0]], [[5.8, 8.4, 300.0]]])
    np.testing.assert_allclose(ConstantVelocity().predict(track, 3), expected, atol=1e-12)


def test_constant_turn_is_exact_on_circles_of_different_rates():
    turns = np.array([0.025, -0.03, 0.055, 1e-7])  # rad per step, both directions, nearly straight (bound 0.06)
    flight = circles(turns, 2.0, 10 + 80)
    for fit_steps in (2, 4, None):
        forecast = ConstantTurn(fit_steps).predict(flight[:10], 80)
        np.testing.assert_allclose(forecast, flight[10:], rtol=0, atol=1e-8, err_msg=f"fit_steps={fit_steps}")
    speed, delta, _ = ConstantTurn().turn_rates(flight[None, :10])
    np.testing.assert_allclose(delta[0], turns, atol=1e-12)
    np.testing.assert_allclose(speed[0], 2.0, atol=1e-12)


def test_constant_turn_is_exact_on_a_straight_line_without_dividing_by_zero():
    t = np.arange(15, dtype=float)[:, None]
    flight = np.stack([100.0 + 1.2 * t, 50.0 - 1.6 * t, 300.0 + 0.5 * t], axis=-1)  # (15, 1, 3), 2.06 m/step, climbing
    with np.errstate(all="raise"):
        forecast = ConstantTurn().predict(flight[:5], 10)
    np.testing.assert_allclose(forecast, flight[5:], rtol=0, atol=1e-9)


def test_constant_turn_is_nearly_exact_on_the_paper_swarm(paper_windows):
    forecast = ConstantTurn().predict_batch(paper_windows.tracks, 80)
    rmse = rmse_by_horizon(forecast, paper_windows.futures)
    assert rmse[-1] < 0.1, rmse  # only the 1 mm/s wind is not modelled


def test_constant_turn_rejects_bad_fit_steps():
    with pytest.raises(ValueError, match="fit_steps must be an integer >= 2 or None, got 1"):
        ConstantTurn(fit_steps=1)


# --- DelayDMD --------------------------------------------------------------------------


def linear_flights(num: int, length: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions (num, length, 2, 3) whose displacements follow d_{t+1} = M1 d_t + M2 d_{t-1}; and [[M1, M2], [I, 0]].

    The system is the same for every call; ``seed`` draws the initial displacements and positions."""
    system = np.random.default_rng(12345)
    m1 = 0.6 * np.linalg.qr(system.normal(size=(3, 3)))[0]
    m2 = 0.3 * np.linalg.qr(system.normal(size=(3, 3)))[0]
    rng = np.random.default_rng(seed)
    d = np.empty((num, length - 1, 2, 3))
    d[:, :2] = rng.normal(size=(num, 2, 2, 3))
    for t in range(2, length - 1):
        d[:, t] = d[:, t - 1] @ m1.T + d[:, t - 2] @ m2.T
    start = rng.uniform(0, 100, size=(num, 1, 2, 3))
    positions = np.concatenate([start, start + np.cumsum(d, axis=1)], axis=1)
    return positions, np.block([[m1, m2], [np.eye(3), np.zeros((3, 3))]])


def test_dmd_recovers_a_linear_system_exactly():
    train, operator = linear_flights(20, 12, seed=1)
    model = DelayDMD(delays=2).fit(train)
    model.limits = NO_LIMITS  # the synthetic system moves faster and turns sharper than any UAV
    np.testing.assert_allclose(model.operator_, operator, rtol=0, atol=1e-8)
    assert model.n_pairs_ == 20 * 2 * (12 - 3)
    test, _ = linear_flights(3, 30, seed=2)
    forecast = model.predict_batch(test[:, :6], 24)
    np.testing.assert_allclose(forecast, test[:, 6:], rtol=0, atol=1e-8)


def test_dmd_accepts_trajectories_lists_and_windows():
    train, operator = linear_flights(4, 40, seed=3)
    from_list = DelayDMD(delays=2).fit([train[0], train[1, :20], train[2:]])
    np.testing.assert_allclose(from_list.operator_, operator, rtol=0, atol=1e-8)
    windows = make_windows("paper", "train", 1, flight_steps=200, stride=90)
    assert DelayDMD(delays=3).fit(windows).operator_.shape == (9, 9)


def test_dmd_learns_the_paper_turn_and_simulate_matches_predict(paper_windows):
    model = DelayDMD(delays=2).fit(make_windows("paper", "train", 1, stride=90))
    forecast = model.predict_batch(paper_windows.tracks, 80)
    assert rmse_by_horizon(forecast, paper_windows.futures)[-1] < 1.0  # one shared turn rate is linear
    states = model._states(paper_windows.tracks[:1, -3:])[:, -1]  # (1, L, 6)
    steps = model.simulate(states[0], 5)[:, :, :3]  # (L, 5, 3)
    np.testing.assert_allclose(forecast[0, :5], paper_windows.tracks[0, -1] + np.cumsum(steps, axis=1).transpose(1, 0, 2))


def test_unfitted_dmd_says_so():
    track = circles(np.full(2, 0.02), 2.0, 10)
    for model in (DelayDMD(), predictors.get("dmd", untrained=True)):
        assert not hasattr(model, "operator_")
        with pytest.raises(NotFittedError, match="not fitted yet: call fit"):
            model.predict(track, 5)
        with pytest.raises(NotFittedError, match="not fitted"):
            model.simulate(np.zeros((1, 27)), 3)


def test_dmd_rejects_bad_arguments_and_data():
    with pytest.raises(ValueError, match="delays must be an integer >= 1, got 0"):
        DelayDMD(delays=0).fit(linear_flights(2, 10, 0)[0])
    with pytest.raises(ValueError, match="ridge must be a number >= 0, got -1"):
        DelayDMD(ridge=-1.0).fit(linear_flights(2, 10, 0)[0])
    with pytest.raises(ValueError, match="at least delays \\+ 2 = 11 positions"):
        DelayDMD(delays=9).fit(linear_flights(2, 10, 0)[0])
    with pytest.raises(ValueError, match=r"shape \(T, L, 3\) or \(M, T, L, 3\)"):
        DelayDMD().fit(np.zeros((10, 3)))


def test_the_shipped_dmd_equals_a_fresh_fit_of_its_recipe(ready):
    from predictors.training.windows import fit_default_dmd

    np.testing.assert_array_equal(fit_default_dmd().operator_, ready["dmd"].operator_)


def test_dmd_file_round_trips_and_refuses_an_edited_operator(tmp_path):
    import json

    model = DelayDMD(delays=3).fit(linear_flights(2, 40, 0)[0])
    path = model.save(tmp_path / "dmd.json")
    np.testing.assert_array_equal(DelayDMD.load(path).operator_, model.operator_)
    body = json.loads(path.read_text())
    body["operator"][0][0] += 1e-9
    path.write_text(json.dumps(body))
    with pytest.raises(ValueError, match="dmd.json.*sha256"):
        DelayDMD.load(path)
    path.write_text("not json")
    with pytest.raises(ValueError, match="dmd.json: not a readable DMD model file"):
        DelayDMD.load(path)


# --- eval-predictors -------------------------------------------------------------------


def test_eps_pred_leaves_out_the_constant_coordinate():
    rng = np.random.default_rng(0)
    truth = rng.uniform(0, 10, size=(2, 5, 3, 3))
    truth[..., 2] = 300.0
    forecast = truth + rng.normal(size=truth.shape)
    lo, hi = np.array([0.0, 0.0, 300.0]), np.array([10.0, 20.0, 300.0])
    scaled = (forecast - truth)[:, 1:, :, :2] / np.array([10.0, 20.0])
    expected = (scaled**2).sum(axis=1).mean()
    assert eps_pred(forecast, truth, lo, hi) == pytest.approx(expected, rel=1e-12)  # z error ignored
    with pytest.raises(ValueError, match="every coordinate is constant"):
        eps_pred(forecast, truth, np.full(3, 5.0), np.full(3, 5.0))


def test_eval_predictors_runs_end_to_end(tmp_path, monkeypatch):
    monkeypatch.setitem(predictors.REGISTRY, "not_shipped", "predictors.no_such_model:Missing")
    names = "last_seen,constant_velocity,constant_turn,not_shipped"
    rc = cli.main(["eval-predictors", "--flights", "1", "--predictors", names, "--out", str(tmp_path), "--no-sensed"])
    assert rc == 0
    for file in ("results.json", "results.csv", "fig4_trajectories.png"):
        assert (tmp_path / file).stat().st_size > 0, file
    rows = json.loads((tmp_path / "results.json").read_text())["rows"]
    assert len(rows) == 3 * 4
    assert {r["preset"] for r in rows} == {"paper", "flocking", "patrol"}
    assert all(r["status"] == "missing" for r in rows if r["predictor"] == "not_shipped")
    by = {(r["preset"], r["predictor"]): r for r in rows}
    assert by["paper", "constant_turn"]["rmse_m"]["80"] < 0.1
    assert by["paper", "last_seen"]["rmse_m"]["1"] == pytest.approx(2.0, rel=1e-3)  # 20 m/s for 0.1 s
    assert by["flocking", "constant_turn"]["eps_pred"] < by["flocking", "last_seen"]["eps_pred"]
    assert (tmp_path / "results.csv").read_text().count("\n") == 1 + 12


def test_eval_predictors_sensed_rows(tmp_path, capsys):
    rc = cli.main(["eval-predictors", "--flights", "1", "--predictors", "last_seen,constant_turn", "--out", str(tmp_path),
                   "--figure-predictor", "constant_turn", "--sensed-flights", "2", "--noise-levels", "1", "--swarm-sizes", "8"])
    assert rc == 0
    assert (tmp_path / "fig4_trajectories_noisy.png").stat().st_size > 0
    sensed = json.loads((tmp_path / "results.json").read_text())["sensed_rows"]
    assert {r["preset"] for r in sensed} == {"paper", "flocking", "patrol", "hard_flocking_noisy"}
    assert {r["num_uavs"] for r in sensed} == {8} and {r["noise_m"] for r in sensed} == {1.0}
    by = {(r["preset"], r["predictor"]): r for r in sensed}
    assert by["paper", "last_seen"]["next_step_rms_ratio"] == 1.0
    assert by["paper", "constant_turn"]["next_step_rms_ratio"] < 0.2
    assert 0.8 < by["paper", "constant_turn"]["coverage"] <= 1.0
    rc = cli.main(["eval-predictors", "--flights", "1", "--predictors", "last_seen", "--out", str(tmp_path),
                   "--no-plots", "--noise-levels", "x"])
    assert rc == 2
    assert "--noise-levels must be a comma list of float values, got 'x'" in capsys.readouterr().err


def test_eval_predictors_rejects_unknown_names(tmp_path, capsys):
    rc = cli.main(["eval-predictors", "--flights", "1", "--predictors", "last_seen,nope", "--out", str(tmp_path)])
    assert rc == 2
    assert "unknown name(s) ['nope']" in capsys.readouterr().err


# --- strict inputs (validated before converting) --------------------------------------


@pytest.mark.parametrize(
    "bad",
    [
        np.ones((10, 2, 3), dtype=bool),
        np.ones((10, 2, 3), dtype=complex),
        np.ones((10, 2, 3)).astype(object),
        np.full((10, 2, 3), "1.0"),
    ],
    ids=["bool", "complex", "object", "string"],
)
def test_non_real_tracks_are_refused_by_predict_and_predict_batch_alike(ready, bad):
    for name, predictor in ready.items():
        with pytest.raises(TypeError, match="real numbers"):
            predictor.predict(bad, 5)
        with pytest.raises(TypeError, match="real numbers"):
            predictor.predict_batch(bad[None], 5)
        predictor.reset(1)
        with pytest.raises(TypeError, match="real numbers"):
            predictor.sense(bad[None], 5)


def test_horizons_are_bounded_and_checked():
    from covert_env.validation import MAX_HORIZON_STEPS

    track = circles(np.full(2, 0.02), 2.0, 10)
    for predictor in (LastSeen(), ConstantTurn(), ConstantVelocity()):
        with pytest.raises(ValueError, match=f"horizon must be at most {MAX_HORIZON_STEPS}, got 1000000000"):
            predictor.predict(track, 10**9)
        with pytest.raises(ValueError, match="horizon must be an integer"):
            predictor.predict_batch(track[None], 5.0)
        predictor.reset(1)
        with pytest.raises(ValueError, match="horizon must be at most"):
            predictor.sense(track[None], MAX_HORIZON_STEPS + 1)
    assert LastSeen().predict(track, MAX_HORIZON_STEPS).shape == (MAX_HORIZON_STEPS, 2, 3)


# --- your own predictor ----------------------------------------------------------------


class HoldOnly(predictors.Predictor):
    """A user's predictor with only predict(): hold the last position, shifted by 1 m in x."""

    name = "hold_only"

    def predict(self, track, horizon):
        return np.repeat(np.asarray(track)[-1:] + [1.0, 0.0, 0.0], horizon, axis=0)


def test_a_predict_only_subclass_works_batched_and_through_sense():
    tracks = np.stack([circles(np.full(3, 0.02), 2.0, 10, seed=s) for s in range(4)])
    p = HoldOnly()
    batched = p.predict_batch(tracks, 6)
    np.testing.assert_array_equal(batched, np.stack([p.predict(t, 6) for t in tracks]))
    np.testing.assert_array_equal(batched[:, 3], tracks[:, -1] + [1.0, 0.0, 0.0])
    p.reset(4)
    np.testing.assert_array_equal(p.sense(tracks, 6), batched)


def test_a_subclass_without_either_method_is_a_type_error():
    class Nothing(predictors.Predictor):
        pass

    with pytest.raises(TypeError, match="must define predict"):
        Nothing()


def test_as_predictor_wraps_any_object_with_predict():
    class Plain:
        def predict(self, track, horizon):
            return np.repeat(np.asarray(track)[-1:], horizon, axis=0)

    wrapped = predictors.as_predictor(Plain())
    track = circles(np.full(2, 0.02), 2.0, 10)
    np.testing.assert_array_equal(wrapped.predict_batch(track[None], 4)[0], LastSeen().predict(track, 4))
    assert predictors.as_predictor(wrapped) is wrapped
    assert predictors.known("gkae+tracker") and predictors.known("dmd") and not predictors.known("nope+tracker")
    with pytest.raises(TypeError, match="predict\\(track, horizon\\)"):
        predictors.as_predictor(object())


# --- the stateful path: sense, dropouts, NaN -------------------------------------------


def test_dropout_path_forecasts_the_old_track_further_ahead():
    flight = circles(np.array([0.02, -0.01]), 2.0, 200)  # (200, 2, 3)
    p = ConstantVelocity(tracker=False)
    p.reset(1)
    first = p.sense(flight[None, 0:10], 30)
    np.testing.assert_allclose(first[0], p.predict(flight[:10], 30))
    tracks = flight[None, 40:50].copy()
    tracks[0, :, 1] = np.nan  # UAV 1 missed at the second instant
    out = p.sense(tracks, 30, visible=np.array([[True, False]]), elapsed_steps=40)
    np.testing.assert_allclose(out[0, :, 0], p.predict(flight[40:50], 30)[:, 0])
    np.testing.assert_allclose(out[0, :, 1], p.predict(flight[:10], 70)[40:, 1])  # 40 steps older


def test_tracked_predictors_forecast_missed_uavs_from_the_predicted_state():
    t = np.arange(200, dtype=float)[:, None]
    line = np.stack([100 + 1.2 * t, 50 + 1.6 * t, 300 + 0 * t], -1)  # (200, 1, 3), 2 m/step
    flight = np.concatenate([line, line + 500.0], axis=1)
    for p in (ConstantVelocity(), ConstantTurn(), predictors.get("dmd"), predictors.tracked(LastSeen())):
        p.reset(1)
        p.sense(flight[None, 0:10], 30)
        tracks = flight[None, 70:80].copy()
        tracks[0, :, 0] = np.nan
        out = p.sense(tracks, 30, visible=np.array([[False, True]]), elapsed_steps=70)
        expected = flight[80:110] if p.name != "last_seen+tracker" else np.repeat(flight[79:80], 30, axis=0)
        atol = 1.0 if p.name == "dmd" else 1e-2  # the fitted operator is not exactly a straight line
        np.testing.assert_allclose(out[0], expected, atol=atol, err_msg=repr(p))


def test_nan_outside_the_dropout_path_is_a_clear_error():
    track = circles(np.full(2, 0.02), 2.0, 10)[None]
    for p in (LastSeen(), ConstantTurn()):
        p.reset(1)
        with pytest.raises(ValueError, match="visible=False at the first sensing instant|is False at the first"):
            p.sense(np.where(np.arange(2)[None, None, :, None] == 1, np.nan, track), 5, visible=np.array([[True, False]]))
        p.reset(1)
        bad = track.copy()
        bad[0, 3, 1, 0] = np.nan
        with pytest.raises(ValueError, match=r"tracks\[0, :, 1\] holds NaN or inf but visible\[0, 1\] is True"):
            p.sense(bad, 5)
        with pytest.raises(ValueError, match="finite"):
            p.predict(bad[0], 5)
        with pytest.raises(ValueError, match="visible must have shape"):
            p.sense(track, 5, visible=np.ones((1, 3), dtype=bool))
        with pytest.raises(ValueError, match="elapsed_steps must be at least 0"):
            p.sense(track, 5, elapsed_steps=-1)


def test_tracked_constant_turn_fuses_instants_under_noise(paper_windows):
    """1 m of noise: after a few instants the tracked forecast beats the one-track fit by far."""
    from covert_env.config import make_config
    from predictors.evaluation.sensed import rms, run_sensed, sensed_flights

    config = make_config("paper")
    truth = sensed_flights(config, "test", 2, 400)
    tracked = run_sensed(ConstantTurn(), config, truth, 400, noise_m=1.0)
    raw = run_sensed(ConstantTurn(tracker=False), config, truth, 400, noise_m=1.0)
    assert rms(tracked.errors[:, 2:, -1]) < 0.1 * rms(raw.errors[:, 2:, -1])


# --- physics bounds on adversarial tracks ----------------------------------------------


def adversarial_tracks() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(11)
    base = circles(np.array([0.02, -0.02, 0.0, 0.05]), 2.0, 10, seed=4)
    zigzag = base.copy()
    zigzag[1::2, :, :2] += 15.0  # 15 m jumps every other position
    noisy = base + rng.normal(0, 50.0, base.shape)
    spike = base.copy()
    spike[-1, 2] += [1000.0, -800.0, 50.0]
    return {"zigzag": zigzag, "huge_noise": noisy, "spike": spike}


def test_no_forecast_breaks_the_physical_bounds_on_adversarial_tracks(ready):
    from predictors.base import default_limits
    from predictors.tracking.limits import violations

    limits = default_limits()
    for kind, track in adversarial_tracks().items():
        for name, p in ready.items():
            forecast = p.predict_batch(track[None], 80)
            assert not violations(track[None, -1], forecast, limits).any(), (kind, name)
            p.reset(1)
            sensed = p.sense(track[None], 80)
            start = sensed[:, :1]  # the bounds hold along the forecast of sense too
            assert not violations(start[:, 0], sensed[:, 1:], limits).any(), (kind, name, "sense")
    dmd = ready["dmd"]
    before = dmd.limited_forecasts
    dmd.predict(adversarial_tracks()["huge_noise"], 80)
    assert dmd.limited_forecasts > before and dmd.last_limited.any()  # it says so


def test_the_projection_keeps_lawful_forecasts_and_bounds_the_others():
    from predictors.tracking.limits import PhysicalLimits, project, violations

    limits = PhysicalLimits(30.0, 0.6)
    lawful = circles(np.array([0.05]), 2.5, 41)
    assert not violations(lawful[None, 0], lawful[None, 1:], limits).any()
    np.testing.assert_allclose(project(lawful[None, 0], lawful[None, 1:], limits)[0], lawful[1:], atol=1e-9)
    wild = lawful.copy()
    wild[20:] += np.arange(21)[:, None, None] * [10.0, 0.0, 0.0]  # 12 m/step from step 20
    fixed = project(wild[None, 0], wild[None, 1:], limits)
    assert violations(wild[None, 0], wild[None, 1:], limits).all()
    assert not violations(wild[None, 0], fixed, limits).any()
    np.testing.assert_allclose(fixed[0, :19], wild[1:20], atol=1e-9)  # untouched before the jump


def _flights_near_the_bounds(B: int, T: int, L: int, turn_std: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Starts (B, L, 3) and forecasts (B, T, L, 3) m of UAVs at 0.1-3 m per step turning by
    ``turn_std`` rad per step: a share of them break one bound or the other."""
    rng = np.random.default_rng(seed)
    heading = rng.uniform(0, 2 * np.pi, (B, L))[:, None] + np.cumsum(rng.normal(0, turn_std, (B, T, L)), 1)
    speed = rng.uniform(0.01, 3.0, (B, 1, L))
    steps = np.stack([speed * np.cos(heading), speed * np.sin(heading), rng.normal(0, 0.05, (B, T, L))], -1)
    start = rng.uniform(0, 1000, (B, L, 3))
    return start, start[:, None] + np.cumsum(steps, 1)


@pytest.mark.parametrize("turn_std", [0.002, 0.01, 0.03])
def test_the_compiled_bound_check_gives_numpys_flags(turn_std):
    from predictors.tracking.limits import violations

    limits = PhysicalLimits(45.0, 0.3)  # 4.5 m per step, 0.03 rad per step
    start, forecast = _flights_near_the_bounds(300, 80, 4, turn_std, seed=int(turn_std * 1e4))
    forecast[0, 5, 1] = np.nan  # a NaN step breaks nothing in either
    forecast[1, :, 2] = start[1, 2]  # a hovering UAV has no heading
    forecast[2, 40, 3, 0] += 4.0  # a jump
    want = violations(start, forecast, limits, backend="numpy")
    assert 0.05 < want.mean() < 0.95 or turn_std != 0.01  # both flags occur in the middle case
    for f in (forecast, np.moveaxis(np.moveaxis(forecast, 1, 2).copy(), 2, 1)):  # another memory layout
        np.testing.assert_array_equal(violations(start, f, limits, backend="numba"), want)
    for T in (1, 2):  # one step: the speed bound alone
        np.testing.assert_array_equal(violations(start, forecast[:, :T], limits, backend="numba"),
                                      violations(start, forecast[:, :T], limits, backend="numpy"))


def test_the_bound_check_by_hand_on_both_backends():
    from predictors.tracking.limits import violations

    limits = PhysicalLimits(45.0, 0.3)  # 4.5 m per step, 0.03 rad per step
    start = np.zeros((1, 4, 3))
    straight = np.arange(1, 6)[:, None] * np.array([4.0, 0.0, 0.0])
    fast = np.arange(1, 6)[:, None] * np.array([4.6, 0.0, 0.0])
    bend = straight.copy()
    bend[3:] = straight[2] + np.arange(1, 3)[:, None] * 4.0 * np.array([np.cos(0.05), np.sin(0.05), 0.0])
    gentle = straight.copy()
    gentle[3:] = straight[2] + np.arange(1, 3)[:, None] * 4.0 * np.array([np.cos(0.02), np.sin(0.02), 0.0])
    forecast = np.stack([straight, fast, bend, gentle], axis=1)[None]  # (1, 5, 4, 3)
    for backend in ("numpy", "numba"):
        np.testing.assert_array_equal(violations(start, forecast, limits, backend=backend), [[False, True, True, False]])
    with pytest.raises(ValueError, match="backend must be one of"):
        violations(start, forecast, limits, backend="cuda")


def test_any_predictor_forecasts_from_the_tracker_through_the_generic_path():
    """"gkae+tracker": the GKAE fed the smoothed track the tracker's state implies."""
    from covert_env.config import make_config
    from predictors.evaluation.sensed import rms, run_sensed, sensed_flights

    config = make_config("paper")
    truth = sensed_flights(config, "test", 2, 400)
    plain = run_sensed(predictors.get("gkae"), config, truth, 400, noise_m=1.0)
    generic = run_sensed(predictors.get("gkae+tracker"), config, truth, 400, noise_m=1.0)
    assert repr(predictors.get("gkae+tracker")).startswith("tracked(")
    assert rms(generic.errors[:, 2:, -1]) < 0.2 * rms(plain.errors[:, 2:, -1])
    with pytest.raises(ValueError, match="noise_m must be >= 0.0 m, got -1"):
        run_sensed(LastSeen(), config, truth, 400, noise_m=-1.0)
    with pytest.raises(ValueError, match="dropout must be < 1.0"):
        run_sensed(LastSeen(), config, truth, 400, dropout=1.0)
