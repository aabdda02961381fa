"""Error radii: the conformal quantile by hand, coverage on fresh flights, lookups and bad values."""

from __future__ import annotations

import numpy as np
import pytest

import predictors
from baselines.covert_first import CovertFirst
from covert_env.config import make_config
from predictors.evaluation.calibration import RADIUS_SLACK_M, conformal_radius
from predictors.tracking.radii import coverage_of, error_radius, load_table, motion_signature
from predictors.evaluation.sensed import run_sensed, scenario, sensed_flights


def test_conformal_radius_by_hand():
    scores = np.arange(1.0, 20.0)[:, None] * [1.0, 2.0]  # 19 scores per step
    # coverage 0.9: the ceil(20 * 0.9) = 18th smallest
    np.testing.assert_array_equal(conformal_radius(scores[::-1], 0.9), [18.0, 36.0])
    np.testing.assert_array_equal(conformal_radius(scores, 0.5), [10.0, 20.0])
    with pytest.raises(ValueError, match="too few for coverage 0.99"):
        conformal_radius(scores, 0.99)


@pytest.mark.parametrize("preset,name,noise", [("paper", "constant_turn", 1.0), ("flocking", "constant_turn", 5.0), ("patrol", "last_seen", 0.2), ("flocking", "dmd", 1.0)])
def test_the_radius_covers_its_share_on_fresh_flights(preset, name, noise):
    config = scenario(preset)
    truth = sensed_flights(config, "test", 8, 800)  # the table was calibrated on the val split
    run = run_sensed(predictors.get(name), config, truth, 800, noise, seed=3)
    radius = error_radius(name, config, noise, 0.95)
    assert radius.shape == (config.sensing.prediction_horizon,)
    assert (np.diff(radius[10:]) > -1.0).all()  # grows with the horizon, up to sampling wiggles
    assert coverage_of(run.errors, radius) == pytest.approx(0.95, abs=0.03)
    assert coverage_of(run.errors, error_radius(name, config, noise, 0.9)) == pytest.approx(0.9, abs=0.05)


def test_lookup_by_motion_and_noise_level():
    table = load_table()
    assert motion_signature("hard") == motion_signature("paper")  # the same flights at another altitude
    np.testing.assert_array_equal(error_radius("constant_turn", "hard", 1.0), error_radius("constant_turn", "paper", 1.0))
    # between calibrated levels the next larger one is used
    np.testing.assert_array_equal(error_radius("constant_turn", "paper", 0.5), error_radius("constant_turn", "paper", 1.0))
    stored = table["radii"]["constant_turn"]["paper/4"]["1.0"]["0.95"]
    np.testing.assert_array_equal(error_radius("constant_turn", "paper", 1.0), stored)
    assert min(stored) >= RADIUS_SLACK_M
    assert predictors.get("gkae+tracker").error_radius("paper", 1.0).shape == (80,)


def test_bad_values_name_the_parameter():
    with pytest.raises(ValueError, match="coverage must be < 1.0, got 1.5"):
        error_radius("constant_turn", "paper", 1.0, coverage=1.5)
    with pytest.raises(ValueError, match="coverage must be > 0.0, got 0"):
        error_radius("constant_turn", "paper", 1.0, coverage=0)
    assert error_radius("constant_turn", scenario("flocking", 8), 1.0).shape == (80,)  # 8-UAV swarms too
    with pytest.raises(ValueError, match="coverage=0.5 is not calibrated"):
        error_radius("constant_turn", "paper", 1.0, coverage=0.5)
    with pytest.raises(ValueError, match="noise_m must be >= 0.0 m, got -1"):
        error_radius("constant_turn", "paper", -1.0)
    with pytest.raises(ValueError, match="noise_m=9.0 m is above the largest calibrated level 5.0 m"):
        error_radius("constant_turn", "paper", 9.0)
    with pytest.raises(ValueError, match="predictor 'nope' is not calibrated"):
        error_radius("nope", "paper", 1.0)
    with pytest.raises(ValueError, match="no calibrated motion"):
        error_radius("constant_turn", make_config("paper", uav_speed_mps=30.0), 1.0)


def test_covert_first_calibrated_margin_is_the_radius_at_the_forecast_age():
    config = make_config("hard")
    controller = CovertFirst(config, calibrated="constant_turn")
    radius = error_radius("constant_turn", config, coverage=0.95)
    S = config.sensing.sensing_interval
    for age in (0, 1, 37, S - 1):
        obs = {"forecast_age": np.array([age / S], dtype=np.float32)}
        assert controller.margin_radius_m(obs) == pytest.approx(radius[age])
    assert "calibrated='constant_turn'" in repr(controller)
    with pytest.raises(ValueError, match="coverage must be"):
        CovertFirst(config, calibrated="constant_turn", coverage=1.0)


def test_update_replaces_only_the_named_rows_of_a_table_calibrated_alike():
    from predictors.evaluation.calibration import update_table

    old = {"format_version": 1, "split": "val", "flights": 4, "steps": 10, "coverages": [0.9], "noise_levels_m": [0.0],
           "motions": {"paper/4": {}}, "radii": {"a": {"paper/4": 1}, "b": {"paper/4": 2}}}
    new = {**old, "radii": {"b": {"paper/4": 3}}, "model_sha256": {"b": "new"}}
    assert update_table(old, new)["radii"] == {"a": {"paper/4": 1}, "b": {"paper/4": 3}}
    assert update_table({**old, "model_sha256": {"a": "x", "b": "old"}}, new)["model_sha256"] == {"a": "x", "b": "new"}
    assert old["radii"]["b"] == {"paper/4": 2}  # the old table is not changed
    with pytest.raises(ValueError, match=r"calibrated differently: \['flights'\]"):
        update_table(old, {**new, "flights": 5})


def test_the_shipped_table_was_built_with_the_shipped_model_files():
    """A learned model retrained or re-gated without recalibrating its rows would give radii of
    another model: every row of a predictor with a model file records that file's SHA-256."""
    import hashlib

    from predictors.evaluation.radius_cache import model_file
    from predictors.tracking.radii import load_table

    table = load_table()
    learned = [name for name in table["radii"] if model_file(name, None) is not None]
    assert {"gkae", "gkae+tracker", "kae+tracker", "dmd"} <= set(learned)
    for name in learned:
        digest = hashlib.sha256(model_file(name, None).read_bytes()).hexdigest()
        assert table.get("model_sha256", {}).get(name) == digest, (
            f"{name}: the shipped radii were not calibrated with {model_file(name, None).name}; run "
            f"python -m predictors.evaluation.calibration --predictors {name} --update")
