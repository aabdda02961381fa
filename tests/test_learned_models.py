"""Every learned forecaster (GKAE, KAE, GRU, Transformer): files that cannot be corrupted unnoticed,
save/load and resume, equivariances of the sequence baselines."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

import predictors
from predictors.training.datasets import DatasetConfig, Split, fly_split
from predictors.learned.fileio import FORMAT_VERSION, checksum, read_payload, write_payload
from predictors.learned.gkae import GKAEConfig, GKAEPredictor, KAEPredictor
from predictors.learned.seq_gru import GRUConfig, GRUPredictor
from predictors.learned.seq_transformer import TransformerConfig, TransformerPredictor
from predictors.training.trainer import TrainConfig, train

MODELS = {
    "gkae": (GKAEPredictor, GKAEConfig(koopman_dim=4, hidden=8, encoder_hidden=8, koopman="auxiliary")),
    "kae": (KAEPredictor, GKAEConfig(model="kae", koopman_dim=4, hidden=8, encoder_hidden=8)),
    "gru": (GRUPredictor, GRUConfig(hidden=8)),
    "transformer": (TransformerPredictor, TransformerConfig(d_model=8, heads=2, feedforward=8, horizon=20)),
}


@pytest.fixture(scope="module")
def tracks() -> np.ndarray:
    from predictors.training.windows import make_windows

    return make_windows("flocking", "test", 1, flight_steps=300).tracks[:4]


@pytest.fixture(scope="module")
def tiny_data() -> dict[str, Split]:
    cfg = DatasetConfig(members=("drift", "leader"), train_flights=2, val_flights=1, test_flights=1,
                        flight_steps=120, min_uavs=3, max_uavs=3, stride=30)
    return {s: Split(fly_split(cfg, s), 10, 20, 30) for s in ("train", "val", "test")}


def _model(kind, seed=7):
    """An untrained network, without the physical bounds every forecast is held to (an
    untrained one breaks them; these tests are about the network itself)."""
    from predictors.tracking.limits import PhysicalLimits

    cls, cfg = MODELS[kind]
    p = cls.untrained(cfg, seed=seed)
    p.limits = PhysicalLimits(1e9, 1e9)
    return p


@pytest.mark.parametrize("kind", sorted(MODELS))
def test_save_load_gives_identical_forecasts(tmp_path, tracks, kind):
    p = _model(kind)
    p.save(tmp_path / "m.pt")
    q = type(p).load(tmp_path / "m.pt")
    q.limits = p.limits
    assert q.config == p.config
    np.testing.assert_array_equal(p.predict_batch(tracks, 30), q.predict_batch(tracks, 30))
    assert predictors.get(kind, path=tmp_path / "m.pt").config == p.config


@pytest.mark.parametrize("kind", sorted(MODELS))
def test_resume_equals_uninterrupted_training(tmp_path, tiny_data, kind):
    cfg = MODELS[kind][1]
    tc = TrainConfig(epochs=2, batch_uavs=12, seed=1, pred_steps=20)
    a = train(tiny_data, tmp_path / "a.pt", cfg, tc, progress=False)
    train(tiny_data, tmp_path / "b.pt", cfg, tc, progress=False, stop_after_epochs=1)
    b = train(tiny_data, tmp_path / "b.pt", cfg, tc, progress=False, resume=True)
    for k, v in a.net.state_dict().items():
        torch.testing.assert_close(v, b.net.state_dict()[k], rtol=0, atol=0)
    np.testing.assert_array_equal(type(a).load(tmp_path / "a.pt").predict_batch(tiny_batch(tiny_data), 20),
                                  b.predict_batch(tiny_batch(tiny_data), 20))


def tiny_batch(data):
    return next(data["test"].windows())[1][:3]


def _resave(payload, path, recompute=False):
    """Write an edited payload with a valid trailer (as a careless editor would); ``recompute``
    also refreshes the contents' checksum, so only the content checks can catch it."""
    if recompute:
        payload["checksum"] = checksum(payload["kind"], payload["config"], payload["state_dict"], payload["info"])
    return write_payload(payload, path)


@pytest.mark.parametrize("kind", ["gkae", "transformer"])
def test_corrupted_files_are_refused_naming_the_file(tmp_path, kind):
    cls = MODELS[kind][0]
    good = _model(kind).save(tmp_path / "good.pt")
    raw = good.read_bytes()
    # single-byte flips anywhere, a zeroed block and a truncation: all refused
    rng = np.random.default_rng(0)
    for i, pos in enumerate(rng.integers(0, len(raw), 12).tolist() + [len(raw) // 2]):
        bad = bytearray(raw)
        bad[pos] ^= 0xFF
        (tmp_path / f"flip{i}.pt").write_bytes(bytes(bad))
        with pytest.raises(ValueError, match=f"flip{i}.pt"):
            cls.load(tmp_path / f"flip{i}.pt")
    (tmp_path / "cut.pt").write_bytes(raw[: len(raw) // 3])
    with pytest.raises(ValueError, match="cut.pt"):
        cls.load(tmp_path / "cut.pt")
    (tmp_path / "plain.pt").write_bytes(raw[: raw.rindex(b"covert-uav-sha256") - 1])  # the torch file alone
    with pytest.raises(ValueError, match="plain.pt.*no integrity trailer"):
        cls.load(tmp_path / "plain.pt")
    payload = read_payload(good)
    name = sorted(payload["state_dict"])[0]
    # NaN weights: refused with or without a matching checksum
    nan = {**payload, "state_dict": {**payload["state_dict"], name: payload["state_dict"][name] * float("nan")}}
    with pytest.raises(ValueError, match="nan.pt.*checksum"):
        cls.load(_resave(dict(nan), tmp_path / "nan.pt"))
    with pytest.raises(ValueError, match=f"nan2.pt.*{name}.*NaN"):
        cls.load(_resave(dict(nan), tmp_path / "nan2.pt", recompute=True))
    # an edited setting
    edited = {**payload, "config": {**payload["config"], "residual_scale_m": 25.0}}
    with pytest.raises(ValueError, match="edited.pt.*checksum"):
        cls.load(_resave(edited, tmp_path / "edited.pt"))
    # settings that do not fit the weights (consistent checksum): a clear ValueError, not a RuntimeError
    size_key = "hidden" if "hidden" in payload["config"] else "d_model"
    mismatch = {**payload, "config": {**payload["config"], size_key: payload["config"][size_key] * 2}}
    with pytest.raises(ValueError, match="mismatch.pt.*do not fit"):
        cls.load(_resave(mismatch, tmp_path / "mismatch.pt", recompute=True))
    with pytest.raises(ValueError, match="version.pt.*format_version 99"):
        cls.load(_resave({**payload, "format_version": 99}, tmp_path / "version.pt"))
    other = GRUPredictor if kind != "gru" else GKAEPredictor
    with pytest.raises(ValueError, match="good.pt.*holds a"):
        other.load(good)
    assert FORMAT_VERSION == payload["format_version"]


@pytest.mark.parametrize("kind", ["gru", "transformer"])
def test_sequence_baselines_are_equivariant(tracks, kind):
    p = _model(kind, seed=3)
    fc = p.predict_batch(tracks, 40)
    perm = np.array([3, 1, 0, 2])
    np.testing.assert_allclose(p.predict_batch(tracks[:, :, perm], 40), fc[:, :, perm], atol=1e-4)
    c, s = np.cos(1.1), np.sin(1.1)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    # float32 networks at kilometre coordinates: a centimetre (a missing rotation is metres off)
    np.testing.assert_allclose(p.predict_batch(tracks @ R.T + 50.0, 40), fc @ R.T + 50.0, atol=1e-2)


def test_transformer_holds_its_correction_beyond_its_horizon(tracks):
    from predictors.learned.features import constant_turn_base
    from predictors.tracking.limits import PhysicalLimits

    p = _model("transformer")
    p.limits = PhysicalLimits(1e9, 1e9)  # the untrained net's forecast is not held to flight limits here

    long = p.predict_batch(tracks, 50)
    base, _ = constant_turn_base(tracks, 50)
    np.testing.assert_allclose(long[:, :20], p.predict_batch(tracks, 20), atol=1e-4)
    np.testing.assert_allclose((long - base)[:, 20:], np.broadcast_to((long - base)[:, 19:20], (4, 30, 4, 3)), atol=1e-3)


def test_unknown_trainable_kind_is_an_error():
    from predictors.training.trainer import predictor_class

    with pytest.raises(ValueError, match="model must be one of"):
        predictor_class("lstm")
    with pytest.raises(ValueError, match="d_model"):
        dataclasses.replace(MODELS["transformer"][1], heads=3).validate()
