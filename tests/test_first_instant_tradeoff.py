"""benchmarks/first_instant_tradeoff.py: the fitted weight's known answer, which UAVs it moves,
the ratio at w = 0 is the shipped forecasts', and bad settings are refused by name."""

from __future__ import annotations

import numpy as np
import pytest

from tests.scripts import load_script

script = load_script("benchmarks/first_instant_tradeoff.py")


def _run(weight_in_truth: float, seed: int = 0) -> dict[str, np.ndarray]:
    """Hand-made forecasts (F = 3 flights, I = 4 instants, L = 2 UAVs): UAV 0 takes the mixture at
    the first instant (its learned forecast is constant turn's), UAV 1 is aligned (its differs);
    the truth at the first instant lies ``weight_in_truth`` of the way from the mixture to the line."""
    rng = np.random.default_rng(seed)
    ct = rng.normal(0, 50, (3, 4, 2, 3))
    cv = ct + rng.normal(0, 20, ct.shape)
    learned = ct + rng.normal(0, 5, ct.shape)
    learned[:, 0, 0] = ct[:, 0, 0]  # UAV 0: the mixture, bit for bit
    future = ct + rng.normal(0, 10, ct.shape)
    future[:, 0, 0] = ct[:, 0, 0] + weight_in_truth * (cv[:, 0, 0] - ct[:, 0, 0])
    return {"constant_turn": ct, "constant_velocity+tracker": cv, "gkae+tracker": learned, "future": future}


def test_the_fit_recovers_the_weight_in_the_truth_from_the_mixture_uavs_only():
    run = _run(0.3)
    np.testing.assert_array_equal(script.mixture_mask(run), np.tile([True, False], (3, 1)))
    assert script.fit_weight([run]) == pytest.approx(0.3, abs=1e-12)
    assert script.fit_weight([_run(0.3, 1), _run(0.3, 2)]) == pytest.approx(0.3, abs=1e-12)


def test_weight_zero_is_the_shipped_forecasts_and_the_weight_moves_only_the_mixture_uavs_first_forecast():
    run = _run(0.3)

    def rmse(x):
        return np.sqrt(((x - run["future"]) ** 2).sum(-1).mean())

    assert script.ratio(run, 0.0) == pytest.approx(rmse(run["gkae+tracker"]) / rmse(run["constant_turn"]), rel=1e-12)
    moved = run["gkae+tracker"].copy()
    moved[:, 0, 0] = run["future"][:, 0, 0]  # w = 0.3 puts UAV 0's first forecast on the truth
    assert script.ratio(run, 0.3) == pytest.approx(rmse(moved) / rmse(run["constant_turn"]), rel=1e-12)
    assert script.ratio(run, 0.3) < script.ratio(run, 0.0)


def test_no_mixture_uav_is_a_clear_error():
    run = _run(0.3)
    run["gkae+tracker"][:, 0] += 1.0  # every UAV aligned
    with pytest.raises(ValueError, match="no first fix forecast by the mixture"):
        script.fit_weight([run])


def test_the_script_runs_on_a_tiny_budget_and_refuses_bad_settings(capsys):
    assert script.main(["--uavs", "2", "--flights", "1", "--steps", "240", "--members", "scatter", "--weights", "0,0.5"]) == 0
    out = capsys.readouterr().out
    assert "fitted on the family: w = " in out
    assert out.count("| heldout_swarms_3 | scatter | coupled | 2 |") == 1
    with pytest.raises(SystemExit):
        script.main(["--weights", "0,2"])
    assert "--weights must be numbers in [0, 1]" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        script.main(["--members", "nosuch"])
    assert "--members: unknown ['nosuch']" in capsys.readouterr().err


def test_nearest_neighbour_distances_by_hand_and_the_near_mask_keeps_only_close_mixture_uavs():
    positions = np.array([[[0.0, 0.0, 100.0], [30.0, 40.0, 150.0], [300.0, 0.0, 100.0]]])  # (F=1, L=3, 3)
    np.testing.assert_allclose(script.nearest_neighbour(positions), [[50.0, 50.0, np.hypot(270.0, 40.0)]])
    assert np.isinf(script.nearest_neighbour(positions[:, :1])).all()  # a swarm of one
    run = _run(0.3)
    run["nearest"] = np.array([[10.0, 10.0], [500.0, 10.0], [99.0, 500.0]])
    np.testing.assert_array_equal(script.mixture_mask(run, near=100.0), [[True, False], [False, False], [True, False]])
    np.testing.assert_array_equal(script.mixture_mask(run), script.mixture_mask(run, near=np.inf))
    # the fit and the ratio read only the UAVs the mask keeps: flights 0 and 2 carry the planted weight
    run["future"][1, 0, 0] = run["constant_turn"][1, 0, 0] + 0.9 * (run["constant_velocity+tracker"][1, 0, 0]
                                                                    - run["constant_turn"][1, 0, 0])
    assert script.fit_weight([run], near=100.0) == pytest.approx(0.3, abs=1e-12)
    assert script.fit_weight([run]) > 0.3
    moved = run["gkae+tracker"].copy()
    moved[[0, 2], 0, 0] = run["future"][[0, 2], 0, 0]

    def rmse(x):
        return np.sqrt(((x - run["future"]) ** 2).sum(-1).mean())

    assert script.ratio(run, 0.3, near=100.0) == pytest.approx(rmse(moved) / rmse(run["constant_turn"]), rel=1e-12)


def test_no_family_uav_near_enough_is_said_and_leaves_the_fitted_column_empty(capsys):
    run = _run(0.3)
    run["nearest"] = np.full((3, 2), 500.0)
    with pytest.raises(ValueError, match="no first fix forecast by the mixture within 100 m of another UAV"):
        script.fit_weight([run], near=100.0)
    assert script.main(["--uavs", "2", "--flights", "1", "--steps", "240", "--members", "scatter", "--near", "1e-9"]) == 0
    out = capsys.readouterr().out
    assert "nothing to fit (fit_weight: no first fix forecast by the mixture within 1e-09 m" in out
    row = next(line for line in out.splitlines() if line.startswith("| heldout_swarms_3 | scatter |"))
    assert row.endswith("| - |") and "| 0.00 |" in row  # no UAV moved, no fitted weight


def test_a_near_distance_that_is_not_positive_is_refused_by_name(capsys):
    with pytest.raises(SystemExit):
        script.main(["--near", "0"])
    assert "--near must be a positive distance in m, got 0.0" in capsys.readouterr().err
