"""The sensing model of the core: noise, dropouts and delays as configured, and nothing
else changes with them (DESIGN section 5 / docs/model.md)."""

from __future__ import annotations

import numpy as np
import pytest

from covert_env import CovertCommEnv, CovertCommVectorEnv, make_config


class Recorder:
    """A predictor that keeps what the CU received and forecasts the last position."""

    def __init__(self):
        self.calls = []

    def reset(self, batch_size):
        self.calls = []

    def sense(self, tracks, horizon, *, visible=None, elapsed_steps=0):
        self.calls.append((tracks.copy(), None if visible is None else visible.copy(), elapsed_steps, horizon))
        last = np.where(np.isnan(tracks[:, -1]), 0.0, tracks[:, -1])
        return np.repeat(last[:, None], horizon, axis=1)


def _run(steps=480, **overrides):
    rec = Recorder()
    env = CovertCommVectorEnv(num_envs=4, predictor=rec, max_episode_steps=None, preset="flocking", **overrides)
    env.reset(seed=11)
    true = [env.sim.uav_positions.copy()]
    for _ in range(steps):
        _, _, _, _, info = env.step(np.zeros((4, 25)))
        true.append(info["uav_positions"])
    return rec, np.stack(true, axis=1), env  # (B, steps+1, L, 3)


def test_noise_has_the_configured_mean_and_standard_deviation():
    clean, _, _ = _run()
    noisy, _, _ = _run(sensing_noise_m=2.0)
    diff = np.concatenate([(n[0] - c[0]).ravel() for n, c in zip(noisy.calls, clean.calls)])
    assert abs(diff.mean()) < 0.1 and diff.std() == pytest.approx(2.0, rel=0.05)


def test_true_positions_fading_and_layout_do_not_depend_on_the_sensing_settings():
    _, ref, ref_env = _run()
    for overrides in ({"sensing_noise_m": 5.0}, {"sensing_dropout": 0.5}, {"sensing_delay_steps": 30}):
        _, true, env = _run(**overrides)
        np.testing.assert_array_equal(true, ref)
        np.testing.assert_array_equal(env.sim.node_positions, ref_env.sim.node_positions)
        np.testing.assert_array_equal(env.sim.window.threshold_dbm, ref_env.sim.window.threshold_dbm)


def test_dropouts_hit_the_configured_share_and_never_the_first_instant():
    rec, _, _ = _run(steps=80 * 40, sensing_dropout=0.3)
    first_tracks, first_visible, first_elapsed, _ = rec.calls[0]
    assert first_visible is None and first_elapsed == 0 and not np.isnan(first_tracks).any()
    visible = np.stack([v for _, v, _, _ in rec.calls[1:]])
    assert visible.mean() == pytest.approx(0.7, abs=0.05)
    for tracks, vis, elapsed, _ in rec.calls[1:]:
        assert elapsed == 80
        per_uav = tracks.transpose(0, 2, 1, 3)  # (B, L, H, 3)
        assert np.isnan(per_uav[~vis]).all() and not np.isnan(per_uav[vis]).any()


def test_delayed_track_ends_that_many_steps_before_the_sensing_instant():
    d = 30
    rec, true, _ = _run(sensing_delay_steps=d)
    for k, (tracks, _, _, horizon) in enumerate(rec.calls):
        t = 80 * k
        assert horizon == 80 + d
        if t - d >= 0:
            np.testing.assert_array_equal(tracks[:, -1], true[:, t - d])
        if t - d - 9 >= 0:
            np.testing.assert_array_equal(tracks[:, 0], true[:, t - d - 9])


def test_delay_forecast_is_cut_to_start_at_the_next_step():
    """With a delay d the predictor forecasts p + d steps from the track's end; the env keeps
    the rows from t+1 on, so the oracle-like 'last position' forecast is what the CU sees."""
    rec = Recorder()
    env = CovertCommEnv(predictor=rec, sensing_delay_steps=20)
    _, info = env.reset(seed=0)
    np.testing.assert_array_equal(info["forecast_next"], rec.calls[0][0][0, -1])


@pytest.mark.parametrize("field, value, match", [
    ("sensing_noise_m", -1.0, "sensing_noise_m"),
    ("sensing_noise_m", float("nan"), "sensing_noise_m"),
    ("sensing_dropout", 1.0, "sensing_dropout"),
    ("sensing_dropout", -0.1, "sensing_dropout"),
    ("sensing_delay_steps", 80, "sensing_delay_steps"),
    ("sensing_delay_steps", 1.5, "sensing_delay_steps"),
])
def test_bad_sensing_settings_name_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        make_config("paper", **{field: value})


def test_noisy_preset_is_hard_flocking_with_one_metre_of_noise():
    a, b = make_config("hard_flocking_noisy").to_dict(), make_config("hard_flocking").to_dict()
    assert a.pop("sensing_noise_m") == 1.0 and b.pop("sensing_noise_m") == 0.0
    assert a == b
