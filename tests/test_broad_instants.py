"""Broad instants and turn history (round 4): where the tracker has no one turn rate yet, a tracked
learned model forecasts the tracker's own mixture forecast, bit for bit constant turn's; the turn
history a gate may read is the same at run time and in a tracked data set; the gate fit can leave
the broad rows out and try history candidates."""

from __future__ import annotations

import numpy as np
import pytest

import predictors
from covert_env.config import make_config
from predictors.learned.features import TURN_HISTORY, TrackerInput, history_window, turn_history_features
from predictors.learned.gate import FEATURE_SETS, HISTORY_GATE_FEATURES, CorrectionGate
from predictors.tracking.tracker import Tracker
from predictors.training.families import simulate_flight
from predictors.training.tracked_data import sense_flight, tracked_inputs, tracker_for


def sensed(noise_m: float, steps: int = 420, seed: int = 3):
    truth = np.stack([simulate_flight("flock", 4, steps, np.random.default_rng([seed, i])) for i in range(3)])
    return sense_flight(truth, 80, 10, noise_m, 0.0, np.random.default_rng(seed))


def drive(p, tracks, instants):
    p.reset(len(tracks[0]))
    return [p.sense(tracks[i], 80, elapsed_steps=0 if i == 0 else 80) for i in range(instants)]


def test_at_a_broad_instant_a_tracked_model_forecasts_constant_turn_bit_for_bit_and_its_own_once_settled():
    config = make_config("flocking", num_uavs=4, sensing_noise_m=2.0)
    _, tracks, _ = sensed(2.0)
    learned = predictors.get("gkae+tracker").for_scenario(config)
    learned.inner.broad_blend_aligned = None  # round 4's rule alone (the shipped aligned gains: the next test)
    ct = predictors.get("constant_turn").for_scenario(config)
    out, ref = drive(learned, tracks, 4), drive(ct, tracks, 4)
    broad = learned._tracker.broad  # noqa: SLF001 - the tracker's own flag at the last instant
    assert not broad.any()  # settled by the fourth instant
    np.testing.assert_array_equal(out[0], ref[0])  # first instant at 2 m: every UAV broad
    assert np.abs(out[3] - ref[3]).max() > 0.5  # settled: the learned correction
    learned.inner.mixture_where_broad = False
    own = drive(learned, tracks, 1)[0]
    assert np.abs(own - ref[0]).max() > 0.5  # the rule, not chance, made them equal
    np.testing.assert_array_equal(drive(learned, tracks, 4)[3], out[3])  # settled instants do not depend on it


def test_with_the_shipped_aligned_gains_only_uavs_flying_with_their_swarm_leave_the_mixture():
    config = make_config("flocking", num_uavs=4, sensing_noise_m=2.0)
    _, tracks, _ = sensed(2.0)
    shipped = predictors.get("gkae+tracker").for_scenario(config)
    assert shipped.inner.broad_blend_aligned is not None and not shipped.inner.broad_blend.any()
    first = np.moveaxis(drive(shipped, tracks, 1)[0], 2, 1)  # (B, L, horizon, 3)
    ref = np.moveaxis(drive(predictors.get("constant_turn").for_scenario(config), tracks, 1)[0], 2, 1)
    aligned = shipped.last_alignment >= shipped.inner.broad_alignment  # every UAV is broad at the first instant
    assert aligned.any() and (~aligned).any()
    np.testing.assert_array_equal(first[~aligned], ref[~aligned])  # the mixture, bit for bit
    assert np.abs(first[aligned] - ref[aligned]).max() > 0.5  # a share of the network's forecast


def test_clean_first_instants_are_sharp_and_keep_the_learned_forecast():
    config = make_config("flocking", num_uavs=4)
    _, tracks, _ = sensed(0.0)
    learned = predictors.get("gkae+tracker").for_scenario(config)
    out = drive(learned, tracks, 1)[0]
    assert not learned._tracker.broad.any()  # noqa: SLF001
    learned.inner.mixture_where_broad = False
    np.testing.assert_array_equal(drive(learned, tracks, 1)[0], out)


def test_turn_history_features_by_hand():
    nan = np.nan
    turns = np.array([[[nan, nan, 0.01, 0.01, 0.012, 0.012],  # changes 0, 0.002, 0: median 0 -> floor
                       [0.0, 0.001, 0.003, 0.006, 0.010, 0.015],  # changes .001 .002 .003 .004 .005: median .003
                       [nan, nan, nan, nan, nan, 0.02]]])  # a first instant: no change yet
    f = turn_history_features(turns)
    np.testing.assert_allclose(f[0, :, 0], [np.log10(1e-5) + 3, np.log10(0.003) + 3, 0.0], atol=1e-6)
    np.testing.assert_allclose(f[0, :, 1], [0.6, 1.0, 0.0], atol=1e-7)
    np.testing.assert_array_equal(history_window([np.full((1, 2), 0.5)])[0, 0], [nan] * (TURN_HISTORY - 1) + [0.5])


def test_the_turn_history_is_the_same_at_run_time_and_in_a_tracked_data_set():
    truth = np.stack([simulate_flight("piecewise", 3, 700, np.random.default_rng([4, i])) for i in range(2)])
    *_, broad, turns = tracked_inputs(truth, "piecewise", 80, 10, 1.0, 0.2, np.random.default_rng(6), with_history=True)
    _, tracks, vis = sense_flight(truth, 80, 10, 1.0, 0.2, np.random.default_rng(6))
    tracker, source = Tracker(tracker_for("piecewise", 3)), TrackerInput(with_state=True, with_history=True)
    tracker.reset(2)
    for i in range(len(tracks)):
        tracker.update(tracks[i], vis[i], 0 if i == 0 else 80)
        _, state = source(tracker, 10)
        np.testing.assert_array_equal(state[..., 5:], turn_history_features(turns[i]))
        np.testing.assert_array_equal(broad[i], tracker.broad)
    assert broad[0].all() and not broad[-1].any()  # 1 m: broad at the first instant only
    assert np.isfinite(turns[-1]).all() and np.isfinite(turns[0]).sum() == turns[0].size // TURN_HISTORY


def history_gate(weight: float) -> CorrectionGate:
    names = FEATURE_SETS[2]
    n = len(names)
    W = np.zeros((n, 1), np.float32)
    W[names.index("turn_drift")] = weight
    return CorrectionGate(names, np.zeros(n, np.float32), np.ones(n, np.float32), ((W, np.zeros(1, np.float32)),), {})


def test_a_history_gate_reads_the_appended_history_and_sees_a_first_instant_without_it():
    gate = history_gate(5.0)
    assert gate.reads_history and gate.reads_state and gate.features[-2:] == HISTORY_GATE_FEATURES
    tracks = np.cumsum(np.random.default_rng(0).normal(0, 1, (2, 10, 3, 3)) + [2.0, 0, 0], axis=1)
    state = np.zeros((2, 3, 5), np.float32)
    with pytest.raises(ValueError, match="history"):
        gate(tracks, state)
    steady = np.full((2, 3, 2), [-2.0, 1.0], np.float32)  # drift at the floor: g = sigmoid(-10)
    np.testing.assert_allclose(gate(tracks, state, steady), 1 / (1 + np.exp(10.0)), rtol=1e-4)
    p = predictors.get("gkae+tracker").inner
    p.set_gate(gate)
    first = np.concatenate([state, turn_history_features(np.full((2, 3, 2), np.nan))], -1)
    np.testing.assert_array_equal(p.predict_batch(tracks, 40, state=state), p.predict_batch(tracks, 40, state=first))
    closed = p.predict_batch(tracks, 40, state=np.concatenate([state, steady], -1))
    p.set_gate(history_gate(0.0))  # g = 1/2 everywhere
    assert np.abs(closed - p.predict_batch(tracks, 40, state=first)).max() > 0.01


def test_the_gate_fit_can_leave_broad_rows_out_and_try_history_candidates(tmp_path):
    from predictors.learned.gkae import GKAEConfig, GKAEPredictor
    from predictors.learned.features import STATE_FEATURES
    from predictors.tracking.limits import PhysicalLimits
    from predictors.training.datasets import DatasetConfig
    from predictors.training.gate_fit import CANDIDATES, fit_gate_for, gate_terms
    from predictors.training.tracked_data import SensingDraw, load_training_data, make_tracked_dataset
    from predictors.training.trainer import TrainConfig, make_batches

    cfg = DatasetConfig(members=("circles", "leader"), train_flights=2, val_flights=1, test_flights=1,
                        flight_steps=400, min_uavs=3, max_uavs=3, stride=40, horizon=40)
    make_tracked_dataset(tmp_path / "t.npz", cfg, SensingDraw(clean_share=0.0, intervals=(40,)), progress=False)
    splits = load_training_data(tmp_path / "t.npz")
    p = GKAEPredictor.untrained(GKAEConfig(koopman_dim=4, hidden=8, encoder_hidden=8, state_features=STATE_FEATURES))
    p.limits = PhysicalLimits(1e9, 1e9)
    tc = TrainConfig(pred_steps=40)
    members = ["circles", "leader"]
    weight = make_batches(splits["train"], members, p.config.residual_scale_m, tc).weight
    every = gate_terms(p, splits["train"], weight, members, tc, 40)
    settled = gate_terms(p, splits["train"], weight, members, tc, 40, skip_broad=True, history=True)
    n_broad = sum(int(g.broad.sum()) for g in splits["train"].groups.values())
    assert n_broad > 0 and len(settled.A) == len(every.A) - n_broad
    assert settled.names == FEATURE_SETS[2] and every.names == FEATURE_SETS[1]
    gate, report = fit_gate_for(p, splits, tc, candidates=CANDIDATES[:2], progress=lambda _: None, skip_broad=True, history=True)
    assert len(report["candidates"]) == 4 and report["skip_broad"] and [c["candidate"]["history"] for c in report["candidates"]] == [False, False, True, True]
    again, _ = fit_gate_for(p, splits, tc, candidates=CANDIDATES[:2], progress=lambda _: None, skip_broad=True, history=True)
    assert (gate is None) == (again is None) and (gate is None or gate.to_dict() == again.to_dict())
