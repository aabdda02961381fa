"""Seeded fuzzing (a few hundred cases): random configurations, controller
options and malformed controller observations. Every invalid input must be
refused with a ValueError or TypeError naming the parameter, every valid one
accepted with finite outputs. ``python -m tools.fuzz`` runs thousands, with a table."""

from __future__ import annotations

import numpy as np
import pytest

from scripts import load_script
from tools import fuzzing, fuzzing_arrays


def failures(results):
    return [(case.kind, case.label[:200], outcome, detail) for case, outcome, detail in results if outcome in fuzzing.FAILURES]


def test_the_judge_tells_each_outcome_apart():
    def raises(exc):
        def run():
            raise exc
        return run
    C, V, I = fuzzing.Case, fuzzing.VALID, fuzzing.INVALID
    cases = [
        (C("t", "", V, ("x",), lambda: np.ones(3)), "accepted"),
        (C("t", "", I, ("x",), raises(ValueError("x must be > 0, got -1"))), "refused"),
        (C("t", "", I, ("x",), lambda: np.ones(3)), "silent"),
        (C("t", "", I, ("x",), raises(ValueError("could not convert string to float"))), "unclear"),
        (C("t", "", I, ("x",), raises(OverflowError("x too large"))), "unclear"),
        (C("t", "", V, ("x",), lambda: {"obs": np.array([1.0, np.nan])}), "nonfinite"),
        (C("t", "", V, ("x",), lambda: "outside: observation_space"), "nonfinite"),
        (C("t", "", V, ("x",), raises(TypeError("x must be an integer"))), "rejected"),
        (C("t", "", V, ("x",), lambda: np.exp(np.array([1000.0]))), "unclear"),  # overflow warning
    ]
    assert [fuzzing.judge(case)[0] for case, _ in cases] == [expected for _, expected in cases]


def test_fuzz_cases_are_seeded():
    labels = [[c.label for c in fuzzing.config_cases(np.random.default_rng(3), 50, run_env=False)] for _ in range(2)]
    assert labels[0] == labels[1] and len(set(labels[0])) > 40


def test_fuzzed_configurations_are_accepted_with_finite_outputs_or_refused_by_name():
    results = fuzzing.run_cases(fuzzing.config_cases(np.random.default_rng(0), 300))
    counts = fuzzing.table(results)[0]
    assert failures(results) == []
    assert counts["accepted"] >= 50 and counts["refused"] >= 150  # both sides exercised


@pytest.mark.parametrize("value", [np.float32(300.0), np.float64(300.0), np.int64(300), 300])
def test_numpy_scalars_are_numbers(value):
    from covert_env import make_config

    config = make_config("paper", uav_altitude_m=value)
    assert config.uav.uav_altitude_m == 300.0 and type(config.uav.uav_altitude_m) is float


@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"target_snr_db": 4000.0}, "target_snr_db"),
        ({"area_m": 1e39}, "area_m"),
        ({"power_decades": 1e308}, "power_decades"),
        ({"detection_threshold_w": 5e-324}, "detection_threshold_w"),
        ({"num_nodes": 2**63}, "num_nodes"),
        ({"num_uavs": 5000}, "num_uavs"),
        ({"num_nodes": 5000}, "num_nodes"),
        ({"num_nodes": 1000, "sensing_interval": 400, "prediction_horizon": 400}, "num_nodes=1000"),  # within the bounds, but the window would not fit in memory
    ],
)
def test_the_issues_configurations_are_refused_at_once_by_name(overrides, field):
    import time

    from covert_env import make_config

    start = time.perf_counter()
    with pytest.raises(ValueError, match=field):
        make_config("paper", **overrides)
    assert time.perf_counter() - start < 0.5


def test_negative_zero_spread_is_zero_and_runs():
    from covert_env import make_config

    config = make_config("flocking", turn_rate_spread_radps=-0.0)
    assert str(config.uav.turn_rate_spread_radps) == "0.0"
    assert fuzzing.run_scenario(config, seed=0, steps=2)["step1"]["reward"] is not None


def test_fuzzed_controller_options_and_observations():
    results = fuzzing.run_cases(fuzzing_arrays.controller_cases(np.random.default_rng(0), 200))
    assert failures(results) == []
    by_kind = {row["kind"]: row for row in fuzzing.table(results)}
    assert by_kind["controller observation"]["refused"] >= 50 and by_kind["controller option"]["accepted"] >= 30


@pytest.mark.parametrize("vector", [False, True])
def test_fuzzed_actions_are_accepted_exactly_when_valid(vector):
    """Shape (N,) or (B, N), real numbers, finite: accepted (and clipped); anything
    else (other shapes, bool, complex, strings, objects, masked, datetimes, NaN) refused."""
    results = fuzzing.run_cases(fuzzing_arrays.action_cases(np.random.default_rng(1), 300, vector=vector))
    assert failures(results) == []
    row = fuzzing.table(results)[0]
    assert row["accepted"] >= 50 and row["refused"] >= 150


def test_fuzz_example_runs_with_a_tiny_budget(capsys, tmp_path):
    module = load_script("tools/fuzz.py")
    args = module.Args(configs=20, corners=5, actions=20, vector_actions=10, controllers=10, predictors=10,
                       memory_gib=0.0, json=str(tmp_path / "fuzz.json"))
    summary = module.main(args)
    kinds = {row["kind"] for row in summary["rows"]}
    assert {"config", "corner", "action", "vector action", "predictor"} <= kinds
    assert sum(row["cases"] for row in summary["rows"]) == 20 + 5 + 20 + 10 + 10 + 10
    assert "| kind | cases |" in capsys.readouterr().out and (tmp_path / "fuzz.json").exists()


def test_solver_repeatability_example_runs_with_a_tiny_budget(capsys):
    module = load_script("benchmarks/solver_repeatability.py")
    rows = module.main(module.Args(steps=3, burners=1))
    assert [row["identical"] for row in rows[:2]] == [True, True]  # the node-budget rows
    assert "| controller |" in capsys.readouterr().out


@pytest.mark.parametrize(
    "preset, overrides",
    [
        ("paper", {"dt_s": 1.0, "initial_turn_rate_radps": 4.0}),
        ("flocking", {"dt_s": 1.0, "turn_rate_spread_radps": 3.0}),
        ("patrol", {"dt_s": 1.0, "max_turn_rate_radps": 3.5}),
    ],
)
def test_a_heading_change_above_pi_per_step_is_refused(preset, overrides):
    """Found by the corner fuzz: 10 rad/s at dt = 10 s reached the tracker as a turn bank
    outside its own bound. More than pi per step aliases the heading: refused by name."""
    from covert_env import make_config

    with pytest.raises(ValueError, match="more than pi") as err:
        make_config(preset, **overrides)
    assert "dt_s=1.0" in str(err.value) and next(iter(overrides)) in str(err.value)
    make_config("paper", turn_consensus="heading", dt_s=10.0)  # the literal reading uses no turn rates


def test_fuzzed_tracks_and_horizons_for_the_classical_predictors():
    names = ("constant_velocity", "constant_turn", "last_seen", "dmd")
    results = fuzzing.run_cases(fuzzing_arrays.predictor_cases(np.random.default_rng(2), 200, names))
    assert failures(results) == []
    row = fuzzing.table(results)[0]
    assert row["accepted"] >= 30 and row["refused"] >= 100


def test_scenarios_at_the_ends_of_every_range_run_with_finite_outputs():
    """Every real field at an end of its range at once (sizes small): where an overflow
    or an underflow to -inf dBm showed before the core clipped its float32 casts."""
    results = fuzzing.run_cases(fuzzing.corner_cases(np.random.default_rng(4), 60))
    assert failures(results) == []
    assert fuzzing.table(results)[0]["accepted"] >= 15
