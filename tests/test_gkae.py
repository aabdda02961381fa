"""GKAE / KAE: shapes, stable Koopman rollout, equivariances, the gate, variable swarm size, training."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

import predictors
from covert_env.validation import MAX_HORIZON_STEPS
from predictors.classical.constant_turn import ConstantTurn
from predictors.training.datasets import DatasetConfig, Split, fly_split
from predictors.learned.features import constant_turn_base
from predictors.learned.gkae import GKAEConfig, GKAENoGraph, GKAEPredictor, KAEPredictor, KoopmanNet
from predictors.learned.base import tensors
from predictors.evaluation.metrics import rmse_by_horizon
from predictors.training.trainer import TrainConfig, train

TINY = GKAEConfig(koopman_dim=4, hidden=8, encoder_hidden=8)
TINY_TRAIN = TrainConfig(epochs=3, batch_uavs=64, threads=1, seed=3)
TINY_DATA = DatasetConfig(members=("circles", "flock"), train_flights=3, val_flights=1, test_flights=1,
                          flight_steps=150, min_uavs=4, max_uavs=4, stride=30)


@pytest.fixture(scope="module")
def tracks() -> np.ndarray:
    from predictors.training.windows import make_windows

    return make_windows("flocking", "test", 1, flight_steps=300).tracks[:6]


@pytest.fixture(scope="module")
def tiny_data() -> dict[str, Split]:
    return {s: Split(fly_split(TINY_DATA, s), 10, 80, 30) for s in ("train", "val", "test")}


def _untrained(model="gkae", koopman="fixed", seed=5, **options):
    cls = GKAEPredictor if model == "gkae" else KAEPredictor
    return cls.untrained(dataclasses.replace(TINY, model=model, koopman=koopman), seed=seed, **options)


@pytest.mark.parametrize("model", ["gkae", "kae"])
@pytest.mark.parametrize("koopman", ["fixed", "auxiliary"])
def test_forecast_shapes_and_long_horizons_stay_finite(tracks, model, koopman):
    p = _untrained(model, koopman)
    assert p.predict(tracks[0], 80).shape == (80, 4, 3)
    assert p.predict_batch(tracks, 7).shape == (len(tracks), 7, 4, 3)
    far = p.predict_batch(tracks[:2], MAX_HORIZON_STEPS)
    assert np.isfinite(far).all()
    # the correction stays bounded: at most |C| |g0| (1 + 1) from the base, whatever the horizon
    base, _ = constant_turn_base(tracks[:2], MAX_HORIZON_STEPS)
    assert np.abs(far - base).max() < 1e3


@pytest.mark.parametrize("koopman", ["fixed", "auxiliary"])
def test_closed_form_rollout_equals_repeated_koopman_steps_and_is_stable(koopman):
    net = KoopmanNet(dataclasses.replace(TINY, koopman=koopman))
    net.reset_parameters(torch.Generator().manual_seed(1))
    with torch.no_grad():
        for p in net.koopman.parameters():  # move away from the initial values
            p.add_(0.3 * torch.randn(p.shape, generator=torch.Generator().manual_seed(2)))
        g0 = torch.randn(5, 4, generator=torch.Generator().manual_seed(0))
        C = net.decoder.weight
        closed = net.koopman.corrections(g0, C, 30)
        K = net.koopman_matrix(g0)
        K = K.expand(5, 4, 4) if K.dim() == 2 else K
        g, steps = g0, []
        for _ in range(30):
            g = torch.einsum("nij,nj->ni", K, g)
            steps.append(g @ C.T - g0 @ C.T)
        assert torch.linalg.eigvals(K).abs().max() <= 1.0 + 1e-6
    torch.testing.assert_close(closed, torch.stack(steps, 1), rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("model", ["gkae", "kae"])
@pytest.mark.parametrize("koopman", ["fixed", "auxiliary"])
def test_numpy_inference_equals_torch_forward(tracks, model, koopman):
    net = _untrained(model, koopman).net
    base, theta = constant_turn_base(tracks, 20)
    feats = net.features(tracks, theta)
    if model == "gkae":
        assert 0 < feats["adj"].sum() < feats["adj"].size  # some edges and some non-edges
    with torch.no_grad():
        ref, _ = net(tensors(feats), 20)
    np.testing.assert_allclose(net.forecast(feats, 20), ref.numpy(), rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("model", ["gkae", "kae"])
def test_a_swarm_of_one_uav_has_no_pairs_and_numpy_still_equals_torch(tracks, model):
    net = _untrained(model).net
    one = tracks[:, :, :1]  # each swarm's first UAV alone: the graph encoder has no pair to read
    base, theta = constant_turn_base(one, 20)
    feats = net.features(one, theta)
    with torch.no_grad():
        ref, _ = net(tensors(feats), 20)
    out = net.forecast(feats, 20)
    assert out.shape[:3] == (len(tracks), 20, 1) and np.isfinite(out).all()
    np.testing.assert_allclose(out, ref.numpy(), rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("name", ["gkae", "gkae_nograph", "kae", "gru", "transformer", "gkae+tracker"])
def test_every_shipped_learned_model_forecasts_a_lone_uav(tracks, name):
    out = predictors.get(name).predict(tracks[0][:, :1], 30)
    assert out.shape == (30, 1, 3) and np.isfinite(out).all()


def test_base_equals_constant_turn_with_two_steps(tracks):
    base, _ = constant_turn_base(tracks, 80)
    np.testing.assert_allclose(base, ConstantTurn(fit_steps=2).predict_batch(tracks, 80), atol=2e-3)
    # and flies an exact circle exactly
    omega, v, k = 0.025, 2.0, np.arange(100)
    heading = 0.3 + omega * k
    xy = np.cumsum(np.stack([v * np.cos(heading), v * np.sin(heading), 0 * k], -1), 0)
    np.testing.assert_allclose(constant_turn_base(xy[None, 10:20, None], 80)[0], xy[None, 20:100, None], atol=1e-3)


def test_permuting_uavs_permutes_forecast(tracks):
    p = _untrained()
    perm = np.array([2, 0, 3, 1])
    np.testing.assert_allclose(p.predict_batch(tracks[:, :, perm], 40), p.predict_batch(tracks, 40)[:, :, perm], atol=1e-4)


def _rotate(x: np.ndarray, angle: float, centre=(300.0, -200.0)) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = x.copy()
    dx, dy = x[..., 0] - centre[0], x[..., 1] - centre[1]
    out[..., 0], out[..., 1] = centre[0] + c * dx - s * dy, centre[1] + s * dx + c * dy
    return out


@pytest.mark.parametrize("model", ["gkae", "kae"])
def test_forecast_rotates_with_the_track_and_ignores_translation(tracks, model):
    """Rotating a track about the vertical axis rotates the forecast; this fails if the
    heading-frame correction is not rotated back (the correction here is metres large)."""
    p = _untrained(model, seed=8)
    fc = p.predict_batch(tracks, 60)
    base, _ = constant_turn_base(tracks, 60)
    assert np.abs(fc - base).max() > 0.1  # a correction large enough to show a missing rotation
    for angle in (0.7, 2.5, -1.9):
        np.testing.assert_allclose(p.predict_batch(_rotate(tracks, angle), 60), _rotate(fc, angle), atol=2e-3)
    shift = np.array([1234.5, -987.6, 0.0])
    np.testing.assert_allclose(p.predict_batch(tracks + shift, 60), fc + shift, atol=2e-3)


def test_graph_changes_the_forecast_and_graph_off_is_the_ablation(tracks):
    g = _untrained(neighbour_distance_m=1e4)
    off = GKAEPredictor(g.net, neighbour_distance_m=0.0)
    assert np.abs(g.predict_batch(tracks, 40) - off.predict_batch(tracks, 40)).max() > 1e-3
    np.testing.assert_array_equal(GKAENoGraph(g.net).predict_batch(tracks, 40), off.predict_batch(tracks, 40))
    assert g.neighbour_distance_m == 1e4  # the ablation did not change the original
    k = _untrained("kae", neighbour_distance_m=1e4)
    np.testing.assert_array_equal(k.predict_batch(tracks, 40), KAEPredictor(k.net, neighbour_distance_m=0.0).predict_batch(tracks, 40))


def test_shut_gates_remove_the_neighbours(tracks):
    """With every gate closed, the GKAE forecasts as if it had no neighbours: coupling is learned, not imposed."""
    g = _untrained(neighbour_distance_m=1e4)
    with torch.no_grad():
        for message in g.net.phi.message:
            message[2].weight[-1] = 0.0
            message[2].bias[-1] = -60.0
    g.net.train(False)  # drop the cached numpy weights
    g.net._cache = {}
    off = GKAEPredictor(g.net, neighbour_distance_m=0.0)
    np.testing.assert_allclose(g.predict_batch(tracks, 40), off.predict_batch(tracks, 40), atol=1e-5)


def test_model_trained_on_four_uavs_runs_on_two_and_twelve(tmp_path, tiny_data):
    p = train(tiny_data, tmp_path / "m.pt", TINY, dataclasses.replace(TINY_TRAIN, epochs=1), progress=False)
    assert set(tiny_data["train"].groups) == {4}
    for L in (2, 12):
        track = np.random.default_rng(L).normal(0, 1, (10, L, 3)).cumsum(0) + np.array([2.0, 0.0, 0.0]) * np.arange(10)[:, None, None]
        fc = p.predict(track, 80)
        assert fc.shape == (80, L, 3) and np.isfinite(fc).all()


def test_short_training_lowers_loss(tmp_path, tiny_data):
    cfg = dataclasses.replace(TINY_TRAIN, epochs=6, learning_rate=1e-2)
    p = train(tiny_data, tmp_path / "m.pt", TINY, cfg, progress=False)
    losses = [float(r.split(",")[1]) for r in (tmp_path / "m_log.csv").read_text().splitlines()[1:]]
    assert len(losses) == 6 and losses[-1] < 0.9 * losses[0]
    assert GKAEPredictor.load(tmp_path / "m.pt").config == TINY
    assert p.info["epochs_done"] == 6


def test_same_seed_same_weights_and_resume_equals_uninterrupted(tmp_path, tiny_data):
    a = train(tiny_data, tmp_path / "a" / "m.pt", TINY, TINY_TRAIN, progress=False)
    b = train(tiny_data, tmp_path / "b" / "m.pt", TINY, TINY_TRAIN, progress=False)
    for k, v in a.net.state_dict().items():
        torch.testing.assert_close(v, b.net.state_dict()[k], rtol=0, atol=0)
    train(tiny_data, tmp_path / "c" / "m.pt", TINY, TINY_TRAIN, progress=False, stop_after_epochs=1)
    assert not (tmp_path / "c" / "m.pt").exists()  # interrupted: no model yet, only the checkpoint
    c = train(tiny_data, tmp_path / "c" / "m.pt", TINY, TINY_TRAIN, progress=False, resume=True)
    for k, v in a.net.state_dict().items():
        torch.testing.assert_close(v, c.net.state_dict()[k], rtol=0, atol=0)
    d = train(tiny_data, tmp_path / "d" / "m.pt", TINY, dataclasses.replace(TINY_TRAIN, seed=4), progress=False)
    assert any((v != d.net.state_dict()[k]).any() for k, v in a.net.state_dict().items())


def test_resume_rejects_other_settings(tmp_path, tiny_data):
    train(tiny_data, tmp_path / "m.pt", TINY, TINY_TRAIN, progress=False, stop_after_epochs=1)
    with pytest.raises(ValueError, match="other settings"):
        train(tiny_data, tmp_path / "m.pt", TINY, dataclasses.replace(TINY_TRAIN, seed=9), progress=False, resume=True)


@pytest.mark.parametrize("name", ["gkae", "kae", "gkae_nograph", "gru", "transformer"])
def test_shipped_model_loads_via_registry_and_beats_constant_velocity(tracks, name):
    p = predictors.get(name)
    assert p.name == name and p.info.get("command", "").startswith("covert-uav train-gkae")
    from predictors.training.windows import make_windows

    w = make_windows("flocking", "test", 2, flight_steps=400, stride=40)
    cv = predictors.get("constant_velocity").predict_batch(w.tracks, 80)
    assert rmse_by_horizon(p.predict_batch(w.tracks, 80), w.futures)[-1] < rmse_by_horizon(cv, w.futures)[-1]


def test_env_with_eight_uavs_forecasts_with_the_shipped_gkae():
    from covert_env.gym_env import CovertCommEnv

    env = CovertCommEnv(preset="flocking", predictor="gkae", num_uavs=8)
    used = getattr(env.sim.predictor, "predictor", env.sim.predictor)  # the env may wrap it in a sensing adapter
    assert isinstance(used, GKAEPredictor)
    obs, info = env.reset(seed=0)
    for _ in range(90):  # past the second sensing instant
        obs, *_ , info = env.step(env.action_space.sample())
    for key, value in obs.items():
        assert np.isfinite(np.asarray(value, dtype=float)).all(), key
    assert np.asarray(info["uav_positions"]).shape == (8, 3)


def test_an_unfinished_training_exports_its_best_epoch_and_says_so(tmp_path, tiny_data):
    from predictors.training.trainer import export_unfinished

    with pytest.raises(ValueError, match="no checkpoint"):
        export_unfinished(tmp_path / "m.pt")
    train(tiny_data, tmp_path / "m.pt", TINY, TINY_TRAIN, progress=False, stop_after_epochs=2)
    p = export_unfinished(tmp_path / "m.pt", command="x")
    assert p.info["epochs_done"] == 2 and p.info["unfinished"].startswith("2 of 3 epochs")
    best = torch.load(tmp_path / "m.pt.ckpt", weights_only=True)["best_state"]
    loaded = GKAEPredictor.load(tmp_path / "m.pt")
    assert loaded.config == TINY and loaded.info["unfinished"] == p.info["unfinished"]
    for k, v in best.items():
        torch.testing.assert_close(loaded.net.state_dict()[k], v, rtol=0, atol=0)
    c = train(tiny_data, tmp_path / "m.pt", TINY, TINY_TRAIN, progress=False, resume=True)  # it still resumes
    assert c.info["epochs_done"] == 3 and "unfinished" not in GKAEPredictor.load(tmp_path / "m.pt").info
