"""The correction gate (predictors.learned.gate): known answers at g = 0 and g = 1, the file format
(gated files checked, version-2 files still load), invariances, and the frozen-network fit."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import predictors
from predictors.learned.features import STATE_FEATURES, constant_turn_base, corrected_forecast
from predictors.learned.fileio import FORMAT, checksum, read_payload, write_payload
from predictors.learned.gate import STATE_GATE_FEATURES, TRACK_FEATURES, CorrectionGate, gate_features
from predictors.learned.gkae import GKAEConfig, GKAEPredictor, KAEPredictor
from predictors.learned.seq_gru import GRUConfig, GRUPredictor
from predictors.tracking.limits import PhysicalLimits
from predictors.training.gate_fit import GateCandidate, GateTerms, fit_gate, gate_value, member_ratios, selection_key

MODELS = {
    "gkae": (GKAEPredictor, GKAEConfig(koopman_dim=4, hidden=8, encoder_hidden=8)),
    "kae": (KAEPredictor, GKAEConfig(model="kae", koopman_dim=4, hidden=8, encoder_hidden=8, state_features=STATE_FEATURES)),
    "gru": (GRUPredictor, GRUConfig(hidden=8, state_features=STATE_FEATURES)),
}


def constant_gate(bias: float, with_state: bool, weight: float = 0.0) -> CorrectionGate:
    names = TRACK_FEATURES + (STATE_GATE_FEATURES if with_state else ())
    n = len(names)
    return CorrectionGate(names, np.zeros(n, np.float32), np.ones(n, np.float32),
                          ((np.full((n, 1), weight, np.float32), np.array([bias], np.float32)),), {"test": True})


def model(kind: str, seed: int = 3):
    cls, cfg = MODELS[kind]
    p = cls.untrained(cfg, seed=seed)
    p.limits = PhysicalLimits(1e9, 1e9)  # an untrained net breaks the bounds; these tests are about the gate
    return p


@pytest.fixture(scope="module")
def flights() -> np.ndarray:
    from predictors.training.families import simulate_flight

    rng = np.random.default_rng(11)
    return np.stack([simulate_flight("flock", 5, 12, rng) for _ in range(3)])  # (3, 12, 5, 3)


def state_for(tracks: np.ndarray, seed: int = 0) -> np.ndarray:
    s = (0.4 * np.random.default_rng(seed).standard_normal((len(tracks), tracks.shape[2], STATE_FEATURES))).astype(np.float32)
    s[..., 4] = 0.0
    return s


@pytest.mark.parametrize("kind", sorted(MODELS))
def test_a_closed_gate_forecasts_constant_turn_exactly_and_an_open_one_the_ungated_model(flights, kind):
    p = model(kind)
    state = state_for(flights) if p.config.state_features else None
    ungated = p.predict_batch(flights, 50, state=state)
    zero = corrected_forecast(flights, np.zeros((3, 50, 5, 2), np.float32), p.config.residual_scale_m)
    assert np.abs(ungated - zero).max() > 0.1  # the untrained net does correct
    closed = p.set_gate(constant_gate(-200.0, state is not None)).predict_batch(flights, 50, state=state)
    np.testing.assert_array_equal(closed, zero)
    np.testing.assert_allclose(closed, constant_turn_base(flights, 50)[0], atol=1e-3)  # and that is constant turn
    opened = p.set_gate(constant_gate(200.0, state is not None)).predict_batch(flights, 50, state=state)
    np.testing.assert_array_equal(opened, ungated)
    half = p.set_gate(constant_gate(0.0, state is not None)).predict_batch(flights, 50, state=state)
    np.testing.assert_allclose(half, 0.5 * (ungated + zero), atol=1e-3)


def test_a_gate_must_fit_its_model():
    p = model("gkae")
    with pytest.raises(ValueError, match="reads tracker features.*state_features=0"):
        p.set_gate(constant_gate(0.0, True))
    with pytest.raises(ValueError, match="features must be"):
        CorrectionGate(("turn",), np.zeros(1), np.ones(1), ((np.zeros((1, 1)), np.zeros(1)),), {})
    with pytest.raises(ValueError, match="one output"):
        n = len(TRACK_FEATURES)
        CorrectionGate(TRACK_FEATURES, np.zeros(n), np.ones(n), ((np.zeros((n, 2)), np.zeros(2)),), {})
    with pytest.raises(ValueError, match="NaN"):
        constant_gate(float("nan"), False)


def test_the_gate_features_are_invariant_to_rotation_translation_and_follow_a_permutation(flights):
    f, names = gate_features(flights, state_for(flights))
    assert f.shape == (3, 5, len(names)) and np.isfinite(f).all()
    c, s = np.cos(0.7), np.sin(0.7)
    moved = flights.copy()
    moved[..., 0], moved[..., 1] = c * flights[..., 0] - s * flights[..., 1] + 500.0, s * flights[..., 0] + c * flights[..., 1] - 80.0
    np.testing.assert_allclose(gate_features(moved, state_for(flights))[0], f, atol=2e-3)
    perm = np.array([4, 2, 0, 1, 3])
    np.testing.assert_allclose(gate_features(flights[:, :, perm], state_for(flights)[:, perm])[0], f[:, perm], atol=1e-6)
    # a UAV flying an exact constant turn has no spread of its heading increments (the floor, 1e-5 -> -2)
    k = np.arange(12)
    arc = np.stack([100 * np.cos(0.02 * k), 100 * np.sin(0.02 * k), np.full(12, 100.0)], -1)[None, :, None]
    ct, _ = gate_features(arc)
    assert ct[0, 0, names.index("turn_spread")] == pytest.approx(-2.0, abs=1e-3)
    assert ct[0, 0, names.index("nearest")] == 2.0  # alone: no neighbour


@pytest.mark.parametrize("kind", ["gkae", "gru"])
def test_a_gated_file_loads_and_forecasts_two_to_twelve_uavs_deterministically(tmp_path, kind):
    from predictors.training.families import simulate_flight

    p = model(kind)
    gate = constant_gate(0.3, bool(p.config.state_features), weight=0.2)
    p.set_gate(gate).save(tmp_path / "m.pt")
    for L in (2, 7, 12):
        rng = np.random.default_rng(L)
        tracks = np.stack([simulate_flight("consensus", L, 12, rng) for _ in range(2)])
        state = state_for(tracks, L) if p.config.state_features else None
        q = type(p).load(tmp_path / "m.pt")
        q.limits = p.limits
        a = q.predict_batch(tracks, 40, state=state)
        assert a.shape == (2, 40, L, 3) and np.isfinite(a).all()
        np.testing.assert_array_equal(a, p.predict_batch(tracks, 40, state=state))
        np.testing.assert_array_equal(a, q.predict_batch(tracks, 40, state=state))  # same input, same forecast
    assert type(p).load(tmp_path / "m.pt").gate.to_dict() == gate.to_dict()


def test_a_version_2_file_without_a_gate_still_loads_and_an_edited_gate_is_refused(tmp_path, flights):
    p = model("gkae")
    p.save(tmp_path / "new.pt")
    payload = read_payload(tmp_path / "new.pt")
    old = {k: v for k, v in payload.items() if k != "gate"} | {"format_version": 2}
    write_payload(old, tmp_path / "v2.pt")  # a file as version 2 wrote it: no gate key, the same checksum
    q = GKAEPredictor.load(tmp_path / "v2.pt")
    q.limits = p.limits
    assert q.gate is None
    np.testing.assert_array_equal(q.predict_batch(flights, 30), p.predict_batch(flights, 30))
    p.set_gate(constant_gate(0.0, False)).save(tmp_path / "gated.pt")
    payload = read_payload(tmp_path / "gated.pt")
    assert payload["format"] == FORMAT and payload["gate"]["features"] == list(TRACK_FEATURES)
    edited = {**payload, "gate": {**payload["gate"], "mean": [1.0] * len(TRACK_FEATURES)}}
    with pytest.raises(ValueError, match="edited.pt.*checksum"):
        GKAEPredictor.load(write_payload(edited, tmp_path / "edited.pt"))
    wrong = {**payload, "gate": constant_gate(0.0, True).to_dict()}
    wrong["checksum"] = checksum(wrong["kind"], wrong["config"], wrong["state_dict"], wrong["info"], wrong["gate"])
    with pytest.raises(ValueError, match="wrong.pt.*reads tracker features"):
        GKAEPredictor.load(write_payload(wrong, tmp_path / "wrong.pt"))


def test_the_fit_finds_a_known_gate_and_the_selection_rule_keeps_the_tolerance():
    """Rows whose first feature is positive are best uncorrected (B = 0: g* = 0), the others best fully
    corrected (B = A: g* = 1); the fitted linear gate must learn that split."""
    rng = np.random.default_rng(0)
    n = 4000
    feats = rng.standard_normal((n, len(TRACK_FEATURES))).astype(np.float32)
    A = rng.uniform(0.5, 2.0, n)
    B = np.where(feats[:, 0] > 0, 0.0, A)
    member = np.where(feats[:, 0] > 0, "exact", "other")
    terms = GateTerms(feats, TRACK_FEATURES, A, B, A, B, A + 0.1, member)
    gate = fit_gate(terms, GateCandidate(hidden=0, l2=1e-6))
    g = gate_value(gate, terms)
    assert g[feats[:, 0] > 0.5].max() < 0.1 and g[feats[:, 0] < -0.5].min() > 0.9
    r = member_ratios(terms, g)
    assert r["exact"] < member_ratios(terms, None)["exact"]
    # (RMSE, constant turn's RMSE) per member: within the tolerance first; 1 m passes where constant turn is exact
    assert selection_key({"a": (90.0, 100.0), "b": (101.0, 100.0)}) < selection_key({"a": (80.0, 100.0), "b": (103.0, 100.0)})
    assert selection_key({"a": (80.0, 100.0), "b": (0.9, 0.01)})[0] == 0
    assert selection_key({"a": (80.0, 100.0), "b": (1.1, 0.01)})[0] == 1
    assert selection_key({"a": (80.0, 100.0), "b": (0.5, 0.01)}) < selection_key({"a": (90.0, 100.0), "b": (0.5, 0.01)})
    # a member no option brings within the tolerance does not decide
    assert selection_key({"a": (80.0, 100.0), "b": (1.5, 1.0)}, decide={"a"}) < selection_key({"a": (90.0, 100.0), "b": (1.4, 1.0)}, decide={"a"})
    assert fit_gate(terms, GateCandidate(hidden=0, l2=1e-6)).to_dict() == gate.to_dict()  # deterministic
    torch.manual_seed(123)  # the fit does not read torch's global generator
    assert fit_gate(terms, GateCandidate(hidden=0, l2=1e-6)).to_dict() == gate.to_dict()


@pytest.mark.parametrize("name", ["gkae", "gkae+tracker", "kae+tracker"])
def test_the_shipped_gated_models_say_how_their_gate_was_fitted(name):
    p = predictors.get(name)
    inner = getattr(p, "inner", p)
    assert inner.gate is not None and "fit-gate" in inner.gate.info["command"]
    assert inner.gate.reads_state == name.endswith("+tracker")


def test_fit_gate_for_runs_end_to_end_on_a_tiny_data_set_and_its_gate_round_trips(tmp_path):
    from predictors.training.datasets import DatasetConfig, Split, fly_split
    from predictors.training.gate_fit import CANDIDATES, fit_gate_for
    from predictors.training.trainer import TrainConfig

    cfg = DatasetConfig(members=("circles", "leader"), train_flights=2, val_flights=1, test_flights=1,
                        flight_steps=120, min_uavs=3, max_uavs=3, stride=30)
    splits = {s: Split(fly_split(cfg, s), 10, 20, 30, {m: {"constant_turn_exact": m == "circles"} for m in cfg.members})
              for s in ("train", "val")}
    p = model("gkae")
    lines = []
    gate, report = fit_gate_for(p, splits, TrainConfig(pred_steps=20), candidates=CANDIDATES[:3], progress=lines.append)
    assert len(report["candidates"]) == 3 and len(lines) == 4 and report["exact_members"] == ["circles"]
    assert set(report["ungated"]["ratios"]) == {"circles", "leader"}
    if gate is not None:  # an untrained net's correction only costs: a gate must lower circles' error
        assert report["ungated"]["rmse_m"]["circles"][0] > gate.info["val_ratios_80"]["circles"] * report["ungated"]["rmse_m"]["circles"][1]
        p.set_gate(gate).save(tmp_path / "g.pt")
        assert GKAEPredictor.load(tmp_path / "g.pt").gate.to_dict() == gate.to_dict()
    again, _ = fit_gate_for(model("gkae"), splits, TrainConfig(pred_steps=20), candidates=CANDIDATES[:3], progress=lines.append)
    assert (gate is None) == (again is None) and (gate is None or again.to_dict() == gate.to_dict())  # deterministic


def test_the_compiled_gate_features_equal_the_numpy_reference(flights):
    from predictors.learned.gate import gate_features_numpy

    rng = np.random.default_rng(2)
    noisy = flights + rng.normal(0.0, 0.5, flights.shape)
    for tracks, state in ((flights, None), (noisy, state_for(flights)), (flights[:, :, :1], None)):
        a, na = gate_features(tracks, state, backend="numba")
        b, nb = gate_features_numpy(tracks, state)
        assert na == nb
        np.testing.assert_allclose(a, b, atol=2e-5)
