"""Learned forecasters under realistic sensing: the tracked training data is what the tracker
feeds at run time, a learned name on imperfect sensing runs through the tracker, the tracked
models forecast any swarm size, and the fast inference paths equal their references."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import predictors
from covert_env.config import make_config
from predictors.learned.features import add_from_heading_frame, constant_turn_base, corrected_forecast
from predictors.tracking.limits import PhysicalLimits, violations
from predictors.tracking.tracker import Tracker
from predictors.training.datasets import DatasetConfig
from predictors.training.tracked_data import (SensingDraw, load_training_data, make_tracked_dataset, sense_flight,
                                              tracked_inputs, tracked_meta, tracker_for)


# --- the tracked training data ----------------------------------------------------------


def test_sensed_flights_carry_the_configured_noise_and_dropout():
    rng = np.random.default_rng(0)
    truth = np.cumsum(np.full((4, 8000, 8, 3), 2.0), axis=1)
    steps, tracks, visible = sense_flight(truth, 80, 10, 1.5, 0.25, rng)
    np.testing.assert_array_equal(steps, np.arange(9, 8000, 80))
    assert visible[0].all()  # every UAV at the first instant
    assert abs((~visible[1:]).mean() - 0.25) < 0.03
    seen = np.isfinite(tracks).all(axis=(2, 4))
    np.testing.assert_array_equal(seen, visible)  # a missed UAV's rows are NaN, nothing else is
    true = truth[:, steps[:, None] + np.arange(-9, 1)].transpose(1, 0, 2, 3, 4)
    residual = (tracks - true)[np.isfinite(tracks)]
    assert abs(residual.std() - 1.5) < 0.03 and abs(residual.mean()) < 0.03


def test_tracked_inputs_are_the_trackers_smoothed_track_at_each_instant():
    """Through sense (the run-time path) and through a Tracker driven by hand: the same tracks."""
    from predictors.training.families import simulate_flight

    truth = simulate_flight("flock", 4, 700, np.random.default_rng(3))[None].repeat(2, axis=0)
    inputs, states, steps, visible = tracked_inputs(truth, "flock", 80, 10, 2.0, 0.3, np.random.default_rng(5))
    _, tracks, vis = sense_flight(truth, 80, 10, 2.0, 0.3, np.random.default_rng(5))
    tracker = Tracker(tracker_for("flock", 4))
    tracker.reset(2)
    previous = None
    for i in range(len(steps)):
        tracker.update(tracks[i], vis[i], 0 if i == 0 else 80)
        st = tracker.state
        np.testing.assert_allclose(inputs[i], st.track(10), atol=1e-9)
        turn_change = np.zeros_like(st.turn) if previous is None else st.turn - previous
        expected = np.stack([np.log10(np.maximum(st.turn_std, 1e-5)) + 3, np.log10(np.maximum(st.position_std, 1e-3)),
                             np.log10(np.maximum(tracker.measurement_std_m, 1e-3))[:, None].repeat(4, 1),
                             np.clip(100 * turn_change, -3, 3), np.full(st.turn.shape, float(previous is None))], -1)
        np.testing.assert_allclose(states[i], expected, atol=1e-5)
        previous = st.turn.copy()
    assert abs(states[-1][..., 2].mean() - np.log10(2.0)) < 0.1  # the tracker's noise estimate: about 2 m
    # noise-free and all seen: the smoothed track of a constant-turn swarm is the true track
    circles = simulate_flight("circles", 3, 400, np.random.default_rng(1))[None]
    clean, _, steps, _ = tracked_inputs(circles, "circles", 80, 10, 0.0, 0.0, np.random.default_rng(0))
    true = circles[0, steps[:, None] + np.arange(-9, 1)]
    assert np.abs(clean[:, 0] - true).max() < 0.05


def test_tracked_dataset_records_its_draws_and_cuts_futures_after_each_track(tmp_path):
    cfg = DatasetConfig(members=("circles", "flock"), train_flights=6, val_flights=1, test_flights=1,
                        flight_steps=400, min_uavs=3, max_uavs=4, stride=40)
    sensing = SensingDraw(noise_range_m=(0.5, 4.0), clean_share=0.25, max_dropout=0.2, full_share=0.5, intervals=(40, 80))
    counts = make_tracked_dataset(tmp_path / "t.npz", cfg, sensing, progress=False)
    make_tracked_dataset(tmp_path / "u.npz", cfg, sensing, progress=False)
    data, again = load_training_data(tmp_path / "t.npz"), load_training_data(tmp_path / "u.npz")
    assert {s: v.num_windows() for s, v in data.items()} == counts
    for L, g in data["train"].groups.items():
        np.testing.assert_array_equal(g.tracks, again["train"].groups[L].tracks)  # deterministic
    draws = tracked_meta(tmp_path / "t.npz")["flights"]["train"]
    assert len(draws) == 12
    for d in draws:
        assert d["noise_m"] == 0.0 or 0.5 <= d["noise_m"] <= 4.0
        assert 0.0 <= d["dropout"] <= 0.2 and d["interval"] in (40, 80)
        assert d["missed"] <= 0.2 + 0.25  # realised share of missed UAVs, a few instants
    # windows start right after their track: noise-free circles end their input at the truth
    clean = SensingDraw(clean_share=1.0, full_share=1.0, intervals=(80,))
    make_tracked_dataset(tmp_path / "c.npz", DatasetConfig(members=("circles",), train_flights=2, val_flights=1, test_flights=1,
                                                           flight_steps=400, min_uavs=3, max_uavs=3, stride=40), clean, progress=False)
    g = load_training_data(tmp_path / "c.npz")["train"].groups[3]
    idx = g.window_index(10, 80, 40)
    tracks, futures = g.cut(idx, 10, 80)
    assert futures.shape == (len(idx), 80, 3, 3) and len(idx) == 2 * 2 * 4  # flights x phases x instants
    np.testing.assert_allclose(tracks[:, -1], g.positions[g.row, g.start - 1], atol=0.05)
    np.testing.assert_allclose(futures[:, 0], g.positions[g.row, g.start])


# --- no trap: a learned name on imperfect sensing runs through the tracker ------------


@pytest.mark.parametrize("setting", [{"sensing_noise_m": 1.0}, {"sensing_dropout": 0.1}, {"sensing_delay_steps": 5}])
def test_a_learned_name_on_imperfect_sensing_runs_through_the_tracker(setting):
    noisy, clean = make_config("flocking", **setting), make_config("flocking")
    assert not predictors.perfect_sensing(noisy) and predictors.perfect_sensing(clean)
    for name in ("gkae", "kae", "gru"):
        p = predictors.for_scenario(name, noisy)
        assert p.name == name + "+tracker" and p.tracker_config is not None
        q = predictors.for_scenario(name, clean)
        assert q.name == name and q.tracker_config is None
    assert predictors.scenario_name("constant_turn", noisy) == "constant_turn"  # classical: tracked already
    from covert_env.gym_env import CovertCommEnv

    env = CovertCommEnv(config=noisy, predictor="gkae")
    assert env.sim.predictor.name == "gkae+tracker"
    env.reset(seed=0)
    env.step(env.action_space.sample())


def test_the_benchmark_resolves_a_learned_name_as_the_env_does():
    from covert_uav.benchmark import Pairing, Resources

    r = Resources(note=lambda m: None)
    noisy, clean = make_config("hard_flocking_noisy"), make_config("hard_flocking")
    assert r.run_name("gkae", noisy) == "gkae+tracker" and r.run_name("gkae", clean) == "gkae"
    assert r.run_name("oracle", noisy) == "oracle" and r.run_name("constant_turn", noisy) == "constant_turn"
    plan = r.plan(Pairing("covert_first", "gkae", "calibrated"), noisy, "hard_flocking_noisy")
    assert plan.label == "covert_first+gkae:calibrated"  # the row keeps its label
    assert plan.predictor == "gkae+tracker" and plan.options["calibrated"] == "gkae+tracker"  # and runs tracked
    assert r.plan(Pairing("covert_first", "gkae", "calibrated"), clean, "hard_flocking").predictor == "gkae"


def test_the_suites_default_gkae_rows_run_the_model_trained_for_each_tasks_sensing():
    from covert_uav import suite
    from covert_uav.benchmark import Resources

    r = Resources(note=lambda m: None)
    assert {"covert_first+gkae:calibrated", "per_node+gkae"} <= set(suite.DEFAULT_ROWS) and "gkae" in suite.DEFAULT_FRONTIERS
    for task in suite.TASKS.values():
        config = task.config()
        assert r.run_name("gkae", config) == ("gkae" if predictors.perfect_sensing(config) else "gkae+tracker"), task.name
    assert r.run_name("gkae", suite.get_task("sparse_sensing").config()) == "gkae"  # the main job's tasks: clean
    assert r.run_name("gkae", suite.get_task("noisy_tracks").config()) == "gkae+tracker"


def test_an_untracked_learned_instance_bound_to_noisy_sensing_warns_naming_the_tracked_form():
    p = predictors.get("gkae")
    with pytest.warns(UserWarning, match=r"'gkae\+tracker'"):
        p.for_scenario(make_config("hard_flocking_noisy"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        predictors.get("gkae+tracker").for_scenario(make_config("hard_flocking_noisy"))
        predictors.get("gkae").for_scenario(make_config("hard_flocking"))


@pytest.mark.parametrize("name", ["gkae", "gkae_nograph", "kae", "gru", "transformer"])
def test_the_tracked_models_load_and_forecast_two_to_twelve_uavs_from_noisy_instants(name):
    p = predictors.get(name + "+tracker")
    assert p.inner.info.get("command", "").find("tracked") >= 0  # trained on the tracked data set
    for L in (2, 12):
        config = make_config("flocking", num_uavs=L, sensing_noise_m=2.0)
        p.for_scenario(config)
        from predictors.evaluation.sensed import run_sensed, sensed_flights

        truth = sensed_flights(config, "test", 2, 240)
        run = run_sensed(p, config, truth, 240, noise_m=2.0, dropout=0.2, seed=1)
        assert run.forecasts.shape == (2, 3, 80, L, 3) and np.isfinite(run.forecasts).all()
        # accuracy without dropout (a UAV missed at an instant is forecast from an old fix: tens of
        # metres off for constant turn too): the first ten steps within 20 m and 1.5x constant turn's
        run = run_sensed(p, config, truth, 240, noise_m=2.0, seed=1)
        ct = run_sensed(predictors.get("constant_turn").for_scenario(config), config, truth, 240, noise_m=2.0, seed=1)
        first = np.sqrt((run.errors[:, :, :10] ** 2).mean())
        assert first < 20.0 and first < 1.5 * np.sqrt((ct.errors[:, :, :10] ** 2).mean())


# --- the fast inference paths equal their references -----------------------------------


def test_corrected_forecast_equals_the_base_plus_the_rotated_correction():
    rng = np.random.default_rng(0)
    from predictors.training.windows import make_windows

    tracks = make_windows("flocking", "test", 1, flight_steps=300).tracks[:6].copy()
    tracks[0, -3:, 0] = tracks[0, -3:, 0] * 0 + tracks[0, -1, 0, 0] + np.arange(3)[:, None] * 2.0  # a straight UAV
    tracks[0, -3:, 0, 1] = tracks[0, -1, 0, 1]
    corr = rng.normal(0.0, 0.3, (6, 80, tracks.shape[2], 2)).astype(np.float32)
    base, theta = constant_turn_base(tracks, 80)
    reference = add_from_heading_frame(base, corr, theta, 20.0)
    np.testing.assert_allclose(corrected_forecast(tracks, corr, 20.0), reference, atol=2e-3)


def _violations_by_angle(start, forecast, limits):
    """The definition: 3-D step lengths and heading changes (angles) between long-enough steps."""
    steps = np.diff(np.concatenate([start[:, None], forecast], axis=1), axis=1)
    length = np.linalg.norm(steps, axis=-1)
    too_fast = (length > limits.max_step_m * (1 + 1e-9)).any(axis=1)
    planar = steps[..., 0] + 1j * steps[..., 1]
    turn = np.abs(np.angle(planar[:, 1:] * np.conj(planar[:, :-1])))
    ok = (length[:, 1:] > 0.01 * limits.max_step_m) & (length[:, :-1] > 0.01 * limits.max_step_m)
    return too_fast | (ok & (turn > limits.max_turn_rad * (1 + 1e-9))).any(axis=1)


def test_violations_by_cosine_equal_violations_by_angle():
    rng = np.random.default_rng(1)
    limits = PhysicalLimits(30.0, 0.3, 0.1)
    heading = np.cumsum(rng.normal(0.0, 0.012, (300, 40, 3)), axis=1)  # some turn beyond 0.03 rad/step
    speed = rng.uniform(1.0, 3.1, (300, 1, 3))  # some beyond 3 m/step
    steps = np.stack([speed * np.cos(heading), speed * np.sin(heading), rng.normal(0, 0.05, heading.shape)], -1)
    start = rng.normal(0, 500, (300, 3, 3))
    forecast = start[:, None] + np.cumsum(steps, axis=1)
    expected = _violations_by_angle(start, forecast, limits)
    assert 0.1 < expected.mean() < 0.9
    np.testing.assert_array_equal(violations(start, forecast, limits), expected)
    # a circle exactly at the bounds is lawful
    k = np.arange(1, 81)
    arc = np.stack([3.0 * np.cumsum(np.cos(0.03 * k)), 3.0 * np.cumsum(np.sin(0.03 * k)), 0 * k], -1)
    assert not violations(np.zeros((1, 1, 3)), arc[None, :, None], limits).any()


def test_the_speed_script_runs_on_a_tiny_budget(tmp_path):
    from scripts import load_script

    rows = load_script("benchmarks/predictor_speed.py").main(
        ["gkae", "--uavs", "4", "--repeats", "2", "--batch", "8", "--batch-repeats", "1", "--json", str(tmp_path / "s.json")])
    by = {r["predictor"]: r for r in rows}
    assert set(by) == {"constant_turn", "gkae"} and by["constant_turn"]["ratio_to_constant_turn"] == 1.0
    assert by["gkae"]["forecasts_per_s"] > 0 and (tmp_path / "s.json").is_file()


def test_the_speed_script_times_sense_through_the_tracker_and_its_table_renders(tmp_path):
    import json

    from scripts import load_script
    from tools.forecast_tables import predictor_speed_table

    rows = load_script("benchmarks/predictor_speed.py").main(
        ["gkae", "--uavs", "4", "--repeats", "2", "--batch", "8", "--batch-repeats", "1", "--sense", "2",
         "--json", str(tmp_path / "s.json")])
    sense = {r["predictor"]: r for r in rows if "sense_ms" in r}
    assert set(sense) == {"constant_turn", "gkae+tracker"}  # the learned name's tracked form, beside the reference
    assert sense["constant_turn"]["sense_ratio_to_constant_turn"] == 1.0 and sense["gkae+tracker"]["sense_ms"] > 0
    table = predictor_speed_table(json.loads((tmp_path / "s.json").read_text()))
    assert "| gkae+tracker | 4 |" in table and "B = 2" in table and table.count("| constant_turn | 4 |") == 2


def test_sensed_behaviour_rows_pair_each_forecaster_with_constant_turn_on_the_same_flights():
    from predictors.evaluation.family_sensed import evaluate_behaviours, family_fly, family_members

    factories = {"constant_turn": lambda: predictors.get("constant_turn"),
                 "again": lambda: predictors.get("constant_turn"),
                 "last_seen": lambda: predictors.get("last_seen")}
    rows = evaluate_behaviours(factories, family_members(["flock", "flocking"]), family_fly, noise_levels=(0.0, 2.0),
                               swarm_sizes=(3,), flights=4, steps=160, resamples=200)
    assert len(rows) == 2 * 2 * 3
    for r in rows:
        assert r["flights"] == 4 and r["num_uavs"] == 3 and r["coupled"] is True
        lo, hi = r["ci95_m"]["80"]
        assert lo <= r["rmse_m"]["80"] <= hi
        if r["predictor"] == "again":  # the same forecasts: exactly 1, with a zero-width paired interval
            assert r["ratio"]["80"] == pytest.approx(1.0) and r["ratio_ci95"]["80"] == pytest.approx([1.0, 1.0])
        if r["predictor"] == "last_seen":  # a standing UAV 80 steps on: worse, and surely so
            assert r["ratio"]["80"] > 1.2 and r["ratio_ci95"]["80"][0] > 1.0
    noisy = {r["predictor"]: r["rmse_m"]["80"] for r in rows if r["noise_m"] == 2.0 and r["member"] == "flock"}
    clean = {r["predictor"]: r["rmse_m"]["80"] for r in rows if r["noise_m"] == 0.0 and r["member"] == "flock"}
    assert noisy["constant_turn"] > clean["constant_turn"]  # noise costs constant turn accuracy


def test_a_tracked_forecast_may_correct_the_position_within_its_uncertainty_then_must_fly_lawfully():
    from predictors.learned.base import SETTLE_STEPS, START_CORRECTION_STDS, tracked_violations

    limits = PhysicalLimits(30.0, 0.3, 0.1)  # 3 m per step, 0.03 rad per step
    start = np.zeros((1, 4, 3))
    sigma = np.full((1, 4), 0.5)  # m
    k = np.arange(1, 81, dtype=float)
    straight = np.stack([2.0 * k, 0 * k, 0 * k], -1)[None, :, None].repeat(4, axis=2)  # 2 m per step along x
    fc = straight.copy()
    fc[:, :, 1, 1] += 0.9 * START_CORRECTION_STDS * 0.5  # UAV 1: the whole forecast shifted sideways within 3 sigma
    fc[:, :, 2, 1] += 1.1 * START_CORRECTION_STDS * 0.5 + 3.0 * SETTLE_STEPS  # UAV 2: a jump no flight can make
    turn = np.cumsum(np.full(80 - SETTLE_STEPS, 0.05))  # UAV 3: turns at 0.05 rad/step once settled
    fc[0, SETTLE_STEPS:, 3, 0] = fc[0, SETTLE_STEPS - 1, 3, 0] + np.cumsum(2.0 * np.cos(turn))
    fc[0, SETTLE_STEPS:, 3, 1] = np.cumsum(2.0 * np.sin(turn))
    jump, flight = tracked_violations(start, fc, sigma, limits)
    np.testing.assert_array_equal(jump, [[False, False, True, False]])
    np.testing.assert_array_equal(flight, [[False, False, False, True]])
    assert violations(start, fc, limits)[0, 1]  # the plain check calls the sideways shift a violation


def test_a_tracked_model_replaces_an_unlawful_uav_forecast_by_the_trackers_constant_turn_and_counts_it():
    p = predictors.get("gkae+tracker")
    config = make_config("flocking", num_uavs=4, sensing_noise_m=1.0)
    p.for_scenario(config)
    from predictors.evaluation.sensed import run_sensed, sensed_flights

    truth = sensed_flights(config, "test", 2, 400)
    p.inner.mixture_where_broad = False  # the model's own forecast everywhere
    p.inner.consistency_blend = None  # (the blend replaces some of them at later instants)
    run = run_sensed(p, config, truth, 400, noise_m=1.0, seed=4)
    assert p.limited_forecasts == p.inner.limited_forecasts  # the wrapper counts what the model held
    assert p.last_limited.shape == (2, 4)
    assert np.isfinite(run.forecasts).all()


def test_a_tracked_forecast_that_jumps_is_eased_in_and_one_that_cannot_be_falls_back_to_constant_turn():
    from predictors.learned.base import SETTLE_STEPS
    from predictors.learned.gkae import GKAEPredictor

    p = GKAEPredictor.untrained()
    p.limits = PhysicalLimits(30.0, 0.3, 0.1)
    k = np.arange(-9, 1, dtype=float)
    tracks = np.stack([2.0 * k, 0 * k, 300 + 0 * k], -1)[None, :, None].repeat(3, axis=2)  # straight, 2 m per step
    base, _ = constant_turn_base(tracks, 80)
    out = base.copy()
    out[:, :, 0, 1] += 5.0  # UAV 0: moved 5 m sideways from the first step on: a jump, but one a UAV can ease into
    out[:, :, 1, 1] += 500.0  # UAV 1: 500 m: nowhere a UAV can be
    fixed = p._checked_tracked(tracks, out.copy(), np.full((1, 3), 0.3))
    np.testing.assert_array_equal(p.last_limited, [[True, True, False]])
    ramp = np.minimum(1.0, np.arange(1, 81) / SETTLE_STEPS)
    np.testing.assert_allclose(fixed[0, :, 0, 1], 5.0 * ramp, atol=1e-6)  # eased in, then the learned offset
    np.testing.assert_allclose(fixed[0, :, 1], base[0, :, 1], atol=1e-6)  # the tracker's constant turn
    np.testing.assert_array_equal(fixed[0, :, 2], base[0, :, 2])  # lawful: as it was
    assert not violations(fixed[:, SETTLE_STEPS - 1], fixed[:, SETTLE_STEPS:], p.limits).any()  # settled: lawful


def test_the_radius_cache_keys_a_tracked_learned_name_on_the_tracked_model_file():
    import hashlib

    from predictors.evaluation import radius_cache as rc

    config = make_config("flocking", sensing_interval=20, prediction_horizon=20)
    for name in ("gkae", "kae"):
        tracked = rc.signature(name + "+tracker", config)["model_sha256"]
        assert tracked == hashlib.sha256(predictors.get(name + "+tracker").inner.default_path(tracked=True).read_bytes()).hexdigest()
        assert tracked != rc.signature(name, config)["model_sha256"]  # not the clean-track model's radii
    assert rc.model_file("gkae_nograph+tracker").name == "gkae_tracked.pt"


@pytest.mark.parametrize("name", ["gkae", "kae"])
def test_a_shipped_tracked_model_is_equivariant_with_its_tracker_features(name):
    """Permuting the UAVs (tracks and tracker features together) permutes the forecast; rotating
    and shifting the tracks (the features are invariant) rotates and shifts it."""
    from predictors.training.families import simulate_flight

    rng = np.random.default_rng(5)
    flights = np.stack([simulate_flight("flock", 4, 12, rng) for _ in range(3)])  # (3, 12, 4, 3): 12-position tracks
    state = (0.4 * rng.standard_normal((3, 4, 5))).astype(np.float32)
    state[..., 4] = 0.0
    p = predictors.get(name + "+tracker").inner
    fc = p.predict_batch(flights, 60, state=state)
    perm = np.array([2, 0, 3, 1])
    np.testing.assert_allclose(p.predict_batch(flights[:, :, perm], 60, state=state[:, perm]), fc[:, :, perm], atol=2e-3)
    c, s, shift = np.cos(1.1), np.sin(1.1), np.array([321.0, -654.0, 0.0])

    def move(x):
        out = x.copy()
        out[..., 0], out[..., 1] = c * x[..., 0] - s * x[..., 1], s * x[..., 0] + c * x[..., 1]
        return out + shift

    np.testing.assert_allclose(p.predict_batch(move(flights), 60, state=state), move(fc), atol=5e-3)
