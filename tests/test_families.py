"""The swarm-behaviour family and its data sets: physical limits, determinism, what a data set records."""

from __future__ import annotations

import numpy as np
import pytest

from covert_env.config import make_config
from predictors.classical.constant_turn import ConstantTurn
from predictors.training.windows import cut_windows
from predictors.training.datasets import DatasetConfig, dataset_meta, load_dataset, make_dataset
from predictors.training.families import (_CONTROLLERS, MEMBERS, PRESET_MEMBERS, fly_controlled, simulate_flight,
                                          start_state, turn_rate_bound)
from predictors.evaluation.metrics import rmse_by_horizon


@pytest.mark.parametrize("member", sorted(MEMBERS))
def test_every_member_flies_at_the_configured_speed_altitude_and_turn_rate_bound(member):
    cfg = make_config("paper")
    for L, seed in ((2, 0), (7, 1)):
        pos = simulate_flight(member, L, 400, np.random.default_rng(seed), cfg)
        assert pos.shape == (400, L, 3) and np.isfinite(pos).all()
        step = np.diff(pos, axis=0)
        np.testing.assert_allclose(np.hypot(step[..., 0], step[..., 1]), cfg.uav.uav_speed_mps * cfg.dt_s, rtol=1e-3)
        np.testing.assert_allclose(pos[..., 2], cfg.uav.uav_altitude_m)
        heading = np.unwrap(np.arctan2(step[..., 1], step[..., 0]), axis=0)
        rate = np.abs(np.diff(heading, axis=0)).max() / cfg.dt_s
        # + 1e-3 rad/s: the presets' 1 mm/s wind bends the ground track by up to 5e-4 rad/s
        assert rate <= turn_rate_bound(member, cfg) + 1e-3, (member, rate)


def test_constant_turn_is_exact_exactly_on_the_members_that_say_so():
    ct = ConstantTurn()
    for name, member in MEMBERS.items():
        pos = simulate_flight(name, 5, 400, np.random.default_rng(3))
        tracks, futures = cut_windows(pos, 10, 80, 40)
        err = rmse_by_horizon(ct.predict_batch(tracks, 80), futures)[-1]
        assert (err < 1e-3) == member.constant_turn_exact, (name, err)



@pytest.mark.parametrize("member", sorted(set(MEMBERS) - set(PRESET_MEMBERS) - {"mixed"}))
def test_the_coupled_flag_says_whether_moving_one_uav_moves_the_others(member):
    """Fly the same controller (same draws) twice, the second time with UAV 0 started 300 m
    away: the other UAVs' paths change exactly on the coupled members ("mixed" is partly
    coupled: its UAV 0 may fly alone)."""
    cfg = make_config("paper")
    others_moved = []
    for seed in range(3):
        paths = []
        for shift in (0.0, 300.0):
            rng = np.random.default_rng(seed)
            state = start_state(cfg, 5, rng, 0.4)
            control = _CONTROLLERS[member](cfg, 5, rng, state)
            state.x = state.x + np.array([shift, 0, 0, 0, 0])
            paths.append(fly_controlled(cfg, state, 300, control))
        others_moved.append(np.abs(paths[0][:, 1:] - paths[1][:, 1:]).max() > 1e-6)
    assert any(others_moved) == MEMBERS[member].coupled, (member, others_moved)


def test_flights_are_deterministic_under_a_seed_and_differ_across_seeds():
    a = simulate_flight("flock", 6, 200, np.random.default_rng(5))
    np.testing.assert_array_equal(a, simulate_flight("flock", 6, 200, np.random.default_rng(5)))
    assert np.abs(a - simulate_flight("flock", 6, 200, np.random.default_rng(6))).max() > 1.0
    with pytest.raises(ValueError, match="member must be one of"):
        simulate_flight("boids", 3, 10, np.random.default_rng(0))


def test_dataset_is_deterministic_records_what_it_holds_and_adds_noise_to_tracks_only(tmp_path):
    cfg = DatasetConfig(members=("circles", "leader"), weights=(1.0, 2.0), train_flights=2, val_flights=1,
                        test_flights=1, flight_steps=120, min_uavs=2, max_uavs=5, sensing_noise_m=1.5, seed=4)
    counts = make_dataset(tmp_path / "a.npz", cfg, progress=False)
    make_dataset(tmp_path / "b.npz", cfg, progress=False)
    a, b = load_dataset(tmp_path / "a.npz"), load_dataset(tmp_path / "b.npz")
    for split in a:
        assert a[split].groups.keys() == b[split].groups.keys()
        for L in a[split].groups:
            np.testing.assert_array_equal(a[split].groups[L].sensed, b[split].groups[L].sensed)
    assert {k: v.num_windows() for k, v in a.items()} == counts
    meta = dataset_meta(tmp_path / "a.npz")
    assert meta["config"]["sensing_noise_m"] == 1.5 and set(meta["members"]) == {"circles", "leader"}
    held = {}
    for row in meta["holds"]:
        if row["split"] == "train":
            held[row["member"]] = held.get(row["member"], 0) + row["flights"]
    assert held == {"circles": 2, "leader": 4}  # weights double the leader's flights
    g = next(iter(a["train"].groups.values()))
    noise = g.sensed - g.positions
    assert 1.2 < noise.std() < 1.8
    _, tracks, futures, _, _ = next(a["train"].windows())
    assert np.abs(tracks[..., 2] - 300.0).max() > 0.1  # the sensed tracks carry noise
    np.testing.assert_array_equal(futures[..., 2], 300.0)  # the futures are true
    # flights do not depend on which other members are selected
    only = DatasetConfig(members=("circles",), train_flights=2, val_flights=1, test_flights=1, flight_steps=120,
                         min_uavs=2, max_uavs=5, sensing_noise_m=1.5, seed=4)
    make_dataset(tmp_path / "c.npz", only, progress=False)
    c = load_dataset(tmp_path / "c.npz")["train"]
    for L, grp in c.groups.items():
        mine = a["train"].groups[L]
        np.testing.assert_array_equal(grp.positions, mine.positions[mine.member == "circles"])
    # splits never share a flight
    first = {s: {tuple(np.round(g.positions[:, 0, 0, :2].ravel(), 6)) for g in a[s].groups.values()} for s in a}
    assert not first["train"] & first["test"]


def test_bad_dataset_settings_and_files_are_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown member 'boids'"):
        DatasetConfig(members=("boids",)).validate()
    with pytest.raises(ValueError, match="weights"):
        DatasetConfig(members=("circles",), weights=(1.0, 2.0)).validate()
    with pytest.raises(ValueError, match="max_uavs"):
        DatasetConfig(min_uavs=5, max_uavs=3).validate()
    (tmp_path / "bad.npz").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="bad.npz"):
        load_dataset(tmp_path / "bad.npz")
