"""GKAE / KAE predictors: shapes, Koopman rollout, equivariance, files, training determinism and resume."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

import predictors
from predictors.gkae import (
    FORMAT,
    GKAEConfig,
    GKAEPredictor,
    KAEPredictor,
    KoopmanNet,
    adjacency,
    anchored,
    constant_turn,
    ego_features,
)
from predictors.metrics import eps_pred, minmax_bounds, rmse_by_horizon
from predictors.training import DatasetConfig, Split, TrainConfig, _windows, load_dataset, make_dataset, train

TINY = GKAEConfig(koopman_dim=4, graph_hidden=8, encoder_hidden=8, decoder_hidden=4)
TINY_TRAIN = TrainConfig(epochs=3, batch_size=16, threads=1, seed=3)


@pytest.fixture(scope="module")
def tracks() -> np.ndarray:
    from predictors.data import make_windows

    return make_windows("flocking", "test", 1, flight_steps=300).tracks[:6]


@pytest.fixture(scope="module")
def tiny_data() -> dict[str, Split]:
    cfg = DatasetConfig(train_flights=2, val_flights=1, test_flights=1, flight_steps=200, stride=20)
    out = {}
    for split in ("train", "val", "test"):
        parts = [(_windows(p, split, cfg), d, p) for p, d in (("paper", 1e4), ("flocking", 400.0))]
        out[split] = Split(
            np.concatenate([w[0] for w, _, _ in parts]),
            np.concatenate([w[1] for w, _, _ in parts]),
            np.concatenate([np.full(len(w[0]), d) for w, d, _ in parts]),
            np.concatenate([np.full(len(w[0]), p) for w, _, p in parts]),
        )
    return out


@pytest.mark.parametrize("cls,model", [(GKAEPredictor, "gkae"), (KAEPredictor, "kae")])
@pytest.mark.parametrize("koopman", ["fixed", "auxiliary"])
def test_forecast_shapes(tracks, cls, model, koopman):
    p = cls.untrained(dataclasses.replace(TINY, model=model, koopman=koopman))
    assert p.predict(tracks[0], 80).shape == (80, 4, 3)
    assert p.predict_batch(tracks, 7).shape == (len(tracks), 7, 4, 3)
    assert np.isfinite(p.predict_batch(tracks, 80)).all()


@pytest.mark.parametrize("koopman", ["fixed", "auxiliary"])
def test_rollout_equals_stepwise_koopman(koopman):
    net = KoopmanNet(dataclasses.replace(TINY, koopman=koopman))
    net.reset_parameters(torch.Generator().manual_seed(1))
    with torch.no_grad():
        if koopman == "fixed":
            net.K.add_(0.05 * torch.randn(4, 4, generator=torch.Generator().manual_seed(2)))
        g0 = torch.randn(5, 4, generator=torch.Generator().manual_seed(0))
        rolled = net.rollout(g0, 30)
        K = net.koopman_matrix(g0)
        g, steps = g0, [g0]
        for _ in range(30):
            g = g @ K.T if K.dim() == 2 else torch.einsum("nij,nj->ni", K, g)
            steps.append(g)
    torch.testing.assert_close(rolled, torch.stack(steps, 1), rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("model", ["gkae", "kae"])
@pytest.mark.parametrize("koopman", ["fixed", "auxiliary"])
def test_fast_inference_equals_module_forward(tracks, model, koopman):
    """The predictor's plain-tensor and numpy paths equal the module forward that uses PyG's DenseSAGEConv."""
    from predictors.gkae import _to_numpy

    net = KoopmanNet(dataclasses.replace(TINY, model=model, koopman=koopman))
    net.reset_parameters(torch.Generator().manual_seed(4))
    net.eval()
    base, theta = constant_turn(tracks, 20)
    f = torch.from_numpy(ego_features(tracks, theta, net.config))
    a = torch.from_numpy(adjacency(tracks[:, -1], 400.0))
    assert a.sum() > 0  # some edges, so the graph path is exercised
    with torch.no_grad():
        an = a / a.sum(-1, keepdim=True).clamp(min=1)
        ref = anchored(net(f, a, 20))
        torch.testing.assert_close(net.fast_forward(f, an, net.fast_weights(20)), ref, rtol=1e-5, atol=1e-6)
    np_out = net.numpy_forward(f.numpy(), an.numpy(), _to_numpy(net.fast_weights(20)))
    np.testing.assert_allclose(np_out, ref.numpy(), rtol=1e-4, atol=1e-5)


def test_small_and_large_batches_agree(tracks):
    """Batches up to SMALL_BATCH take the numpy path, larger ones torch: the same forecasts."""
    from predictors.gkae import SMALL_BATCH

    p = GKAEPredictor.untrained(TINY, seed=2)
    many = np.concatenate([tracks] * (SMALL_BATCH // len(tracks) + 2))
    assert len(many) > SMALL_BATCH
    np.testing.assert_allclose(p.predict_batch(many, 80)[: len(tracks)], p.predict_batch(tracks, 80), atol=1e-4)


def test_permuting_uavs_permutes_forecast(tracks):
    p = GKAEPredictor.untrained(TINY, seed=5, neighbour_distance_m=600.0)
    perm = np.array([2, 0, 3, 1])
    a = p.predict_batch(tracks, 40)
    b = p.predict_batch(tracks[:, :, perm], 40)
    np.testing.assert_allclose(b, a[:, :, perm], atol=1e-4)


def test_graph_changes_forecast(tracks):
    """Neighbours matter to the GKAE (not to the KAE): with no edges the forecast differs."""
    g = GKAEPredictor.untrained(TINY, seed=5, neighbour_distance_m=1e4)
    g0 = GKAEPredictor(g.net, neighbour_distance_m=0.0)
    assert np.abs(g.predict_batch(tracks, 40) - g0.predict_batch(tracks, 40)).max() > 1e-3
    k = KAEPredictor.untrained(dataclasses.replace(TINY, model="kae"), neighbour_distance_m=1e4)
    k0 = KAEPredictor(k.net, neighbour_distance_m=0.0)
    np.testing.assert_array_equal(k.predict_batch(tracks, 40), k0.predict_batch(tracks, 40))


def test_exact_circle_base_is_constant_turn():
    """The private constant-turn base reproduces a circle flown at a constant turn rate."""
    omega, v, k = 0.025, 2.0, np.arange(100)
    heading = 0.3 + omega * k
    xy = np.cumsum(np.stack([v * np.cos(heading), v * np.sin(heading), 0 * k], -1), 0)
    track, future = xy[None, 10:20, None], xy[None, 20:100, None]
    base, _ = constant_turn(track, 80)
    np.testing.assert_allclose(base, future, atol=1e-3)  # steps are summed in float32


@pytest.mark.parametrize("cls,model", [(GKAEPredictor, "gkae"), (KAEPredictor, "kae")])
def test_save_load_identical(tmp_path, tracks, cls, model):
    p = cls.untrained(dataclasses.replace(TINY, model=model, koopman="auxiliary"), seed=7)
    p.save(tmp_path / "m.pt")
    q = cls.load(tmp_path / "m.pt")
    assert q.config == p.config
    np.testing.assert_array_equal(p.predict_batch(tracks, 80), q.predict_batch(tracks, 80))


def test_bad_files_raise_naming_the_file(tmp_path):
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"not a torch file at all")
    with pytest.raises(ValueError, match="corrupt.pt"):
        GKAEPredictor.load(bad)
    p = GKAEPredictor.untrained(TINY)
    good = tmp_path / "good.pt"
    p.save(good)
    payload = torch.load(good, weights_only=True)
    payload["format_version"] = 999
    old = tmp_path / "other_version.pt"
    torch.save(payload, old)
    with pytest.raises(ValueError, match=r"other_version.pt.*format_version 999"):
        GKAEPredictor.load(old)
    with pytest.raises(ValueError, match="good.pt.*kae"):
        KAEPredictor.load(good)
    payload["format_version"], payload["format"] = 1, "something-else"
    torch.save(payload, old)
    with pytest.raises(ValueError, match=FORMAT):
        GKAEPredictor.load(old)


def test_short_training_lowers_loss(tmp_path, tiny_data):
    p = train(tiny_data, tmp_path / "m.pt", TINY, dataclasses.replace(TINY_TRAIN, epochs=6, learning_rate=1e-2), progress=False)
    rows = (tmp_path / "m_log.csv").read_text().splitlines()[1:]
    losses = [float(r.split(",")[1]) for r in rows]
    assert len(losses) == 6 and losses[-1] < 0.8 * losses[0]
    assert (tmp_path / "m.pt").is_file() and GKAEPredictor.load(tmp_path / "m.pt").config == TINY
    assert p.info["epochs_done"] == 6


def _state(path):
    return torch.load(path, weights_only=True)["net"]


def test_same_seed_same_weights_and_resume_equals_uninterrupted(tmp_path, tiny_data):
    a = train(tiny_data, tmp_path / "a" / "m.pt", TINY, TINY_TRAIN, progress=False)
    b = train(tiny_data, tmp_path / "b" / "m.pt", TINY, TINY_TRAIN, progress=False)
    for k, v in a.net.state_dict().items():
        torch.testing.assert_close(v, b.net.state_dict()[k], rtol=0, atol=0)
    # interrupted after one epoch, then resumed
    train(tiny_data, tmp_path / "c" / "m.pt", TINY, TINY_TRAIN, progress=False, stop_after_epochs=1)
    assert not (tmp_path / "c" / "m.pt").exists()
    c = train(tiny_data, tmp_path / "c" / "m.pt", TINY, TINY_TRAIN, progress=False, resume=True)
    sa, sc = _state(tmp_path / "a" / "m.pt.ckpt"), _state(tmp_path / "c" / "m.pt.ckpt")
    for k in sa:
        torch.testing.assert_close(sa[k], sc[k], rtol=0, atol=0)
    for k, v in a.net.state_dict().items():
        torch.testing.assert_close(v, c.net.state_dict()[k], rtol=0, atol=0)
    assert (tmp_path / "a" / "m_log.csv").read_text().count("\n") == (tmp_path / "c" / "m_log.csv").read_text().count("\n")
    # a different seed gives different weights
    d = train(tiny_data, tmp_path / "d" / "m.pt", TINY, dataclasses.replace(TINY_TRAIN, seed=4), progress=False)
    assert any((v != d.net.state_dict()[k]).any() for k, v in a.net.state_dict().items())


def test_resume_rejects_other_settings(tmp_path, tiny_data):
    train(tiny_data, tmp_path / "m.pt", TINY, TINY_TRAIN, progress=False, stop_after_epochs=1)
    with pytest.raises(ValueError, match="other settings"):
        train(tiny_data, tmp_path / "m.pt", TINY, dataclasses.replace(TINY_TRAIN, seed=9), progress=False, resume=True)


def test_dataset_roundtrip(tmp_path):
    cfg = DatasetConfig(train_flights=1, val_flights=1, test_flights=1, flight_steps=120)
    counts = make_dataset(tmp_path / "d.npz", cfg, progress=False)
    data = load_dataset(tmp_path / "d.npz")
    assert {k: len(v) for k, v in data.items()} == counts
    assert set(data["train"].preset.tolist()) == {"paper", "flocking"}
    assert not (tmp_path / "d.npz.tmp").exists()
    # splits come from disjoint seeds, so no window is shared
    assert not np.isin(data["train"].tracks[:, 0, 0, 0], data["test"].tracks[:, 0, 0, 0]).any()
    (tmp_path / "bad.npz").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="bad.npz"):
        load_dataset(tmp_path / "bad.npz")


def test_metrics_known_answers():
    truth = np.zeros((2, 5, 3, 3))
    fc = truth.copy()
    fc[..., 0] += 2.0
    np.testing.assert_allclose(rmse_by_horizon(fc, truth), np.full(5, 2.0))
    # x scaled by 10 m: 0.2 per step, squared 0.04, summed over steps 2..5 -> 0.16; mean over x, y (z constant) -> 0.08
    assert eps_pred(fc, truth, np.zeros(3), np.array([10.0, 10.0, 0.0])) == pytest.approx(0.16 / 2)
    lo, hi = minmax_bounds(np.array([[[0.0, 1.0, 2.0]]]), np.array([[[4.0, -1.0, 2.0]]]))
    np.testing.assert_array_equal(lo, [0.0, -1.0, 2.0])
    np.testing.assert_array_equal(hi, [4.0, 1.0, 2.0])


@pytest.mark.parametrize("name,cls", [("gkae", GKAEPredictor), ("kae", KAEPredictor)])
def test_shipped_model_loads_via_registry(tracks, name, cls):
    p = predictors.get(name)
    assert isinstance(p, cls) and p.name == name
    assert p.info.get("command", "").startswith("covert-uav train-gkae")
    fc = p.predict(tracks[0], 80)
    assert fc.shape == (80, 4, 3) and np.isfinite(fc).all()
    # a trained model must beat constant velocity on flocking tracks at 80 steps
    from predictors.data import make_windows

    w = make_windows("flocking", "test", 2, flight_steps=400, stride=40)
    cv = predictors.get("constant_velocity").predict_batch(w.tracks, 80)
    assert rmse_by_horizon(p.predict_batch(w.tracks, 80), w.futures)[-1] < rmse_by_horizon(cv, w.futures)[-1]
