"""benchmarks/instant_errors.py: per-instant errors that pool to eval-family's RMSE, and its variants."""

from __future__ import annotations

import numpy as np
import pytest

from tests.scripts import ROOT, load_script

script = load_script("benchmarks/instant_errors.py")
second = load_script("benchmarks/heldout_swarms_2.py")


def test_the_instants_pool_to_the_family_evaluations_rmse_and_round8_is_the_mixture_at_first():
    import predictors
    from predictors.evaluation.family_sensed import evaluate_behaviour

    names = ["constant_turn", "gkae+tracker:round8", "gkae+tracker:learned"]
    rows = script.instant_rmse(names, second.simulate_flight, "boids", 3, 1.0, flights=3, steps=240)
    ref = evaluate_behaviour({"constant_turn": lambda: predictors.get("constant_turn")}, second.simulate_flight,
                             "boids", 3, (1.0,), 0.3, flights=3, steps=240, resamples=10)[0]
    assert rows["constant_turn"].shape == (4,)  # 3 instants and the pooled column
    np.testing.assert_allclose(rows["constant_turn"][-1], ref["rmse_m"]["80"], rtol=1e-9)
    np.testing.assert_allclose(np.sqrt((rows["constant_turn"][:-1] ** 2).mean()), rows["constant_turn"][-1], rtol=1e-9)
    # the first instant at 1 m is broad for every UAV: the round-4 rule forecasts constant turn's mixture there
    np.testing.assert_allclose(rows["gkae+tracker:round8"][0], rows["constant_turn"][0], rtol=1e-9)
    assert abs(rows["gkae+tracker:learned"][0] - rows["constant_turn"][0]) > 1.0


def test_bad_variants_are_refused_naming_the_forecaster(capsys):
    with pytest.raises(ValueError, match="round8 or learned"):
        script.make("gkae+tracker:best")
    with pytest.raises(ValueError, match="only a tracked learned"):
        script.make("constant_turn:round8")
    assert script.main(["--behaviours", str(ROOT / "benchmarks/heldout_swarms_2.py"), "--member", "zigzag", "--uavs", "2",
                        "--flights", "1", "--forecasters", "constant_turn"]) == 0
    assert "| constant_turn |" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="--member must be one of"):
        script.main(["--member", "boids"])
