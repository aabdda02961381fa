"""The held-out swarm models (benchmarks/heldout_swarms.py and heldout_swarms_2.py to _4.py):
lawful flights, honest flags, determinism, and the behaviours-file interface ``eval-family
--behaviours`` reads."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from covert_env.config import make_config
from predictors.classical.constant_turn import ConstantTurn
from predictors.evaluation.metrics import rmse_by_horizon
from predictors.training.families import MEMBERS as FAMILY
from predictors.training.windows import cut_windows
from tests.scripts import ROOT, load_script

FILES = ("benchmarks/heldout_swarms.py", "benchmarks/heldout_swarms_2.py", "benchmarks/heldout_swarms_3.py",
         "benchmarks/heldout_swarms_4.py")
SETS = {file: load_script(file) for file in FILES}
heldout = SETS[FILES[0]]
EVERY_MEMBER = [(file, member) for file, module in SETS.items() for member in sorted(module.MEMBERS)]


def test_the_sets_share_no_model():
    names = [name for module in SETS.values() for name in module.MEMBERS]
    assert len(names) == len(set(names))


@pytest.mark.parametrize("file, member", EVERY_MEMBER)
def test_every_heldout_model_flies_at_the_paper_speed_altitude_and_turn_rate_bound(file, member):
    cfg = make_config("paper")
    models = SETS[file]
    for L, seed in ((1, 0), (2, 1), (8, 2)):
        pos = models.simulate_flight(member, L, 400, np.random.default_rng(seed))
        assert pos.shape == (400, L, 3) and np.isfinite(pos).all()
        step = np.diff(pos, axis=0)
        np.testing.assert_allclose(np.hypot(step[..., 0], step[..., 1]), cfg.uav.uav_speed_mps * cfg.dt_s, rtol=1e-9)
        np.testing.assert_allclose(pos[..., 2], cfg.uav.uav_altitude_m)
        heading = np.unwrap(np.arctan2(step[..., 1], step[..., 0]), axis=0)
        assert np.abs(np.diff(heading, axis=0)).max() / cfg.dt_s <= cfg.uav.max_turn_rate_radps + 1e-9


@pytest.mark.parametrize("file", FILES)
def test_constant_turn_is_exact_exactly_on_the_heldout_models_that_say_so_and_none_is_a_family_member(file):
    ct = ConstantTurn()
    models = SETS[file]
    for name, model in models.MEMBERS.items():
        assert name not in FAMILY
        pos = models.simulate_flight(name, 5, 400, np.random.default_rng(3))
        tracks, futures = cut_windows(pos, 10, 80, 40)
        err = rmse_by_horizon(ct.predict_batch(tracks, 80), futures)[-1]
        assert (err < 1e-3) == model.constant_turn_exact, (name, err)


@pytest.mark.parametrize("file", FILES)
def test_heldout_flights_are_deterministic_under_a_seed_and_bad_names_are_refused(file):
    models = SETS[file]
    for name in models.MEMBERS:
        a = models.simulate_flight(name, 4, 300, np.random.default_rng(5))
        np.testing.assert_array_equal(a, models.simulate_flight(name, 4, 300, np.random.default_rng(5)))
        assert np.abs(a - models.simulate_flight(name, 4, 300, np.random.default_rng(6))).max() > 1.0
    with pytest.raises(ValueError, match="member must be one of"):
        models.simulate_flight("circles", 3, 10, np.random.default_rng(0))


@pytest.mark.parametrize("file", FILES)
def test_the_cli_reads_the_heldout_file_as_behaviours_of_ones_own(file):
    from predictors.evaluation.behaviours import load_behaviours as _behaviours

    models = SETS[file]
    members, fly = _behaviours(ROOT / file)
    assert set(members) == set(models.MEMBERS)
    for name, info in members.items():
        assert info["coupled"] == models.MEMBERS[name].coupled
        assert info["max_turn_rate_radps"] == pytest.approx(0.3)
    assert fly(sorted(members)[0], 3, 20, np.random.default_rng(0)).shape == (20, 3, 3)


@pytest.mark.parametrize("file", FILES)
def test_eval_family_runs_the_heldout_file_on_a_tiny_budget(tmp_path, file):
    import json

    from covert_uav import cli

    models = SETS[file]
    out = tmp_path / "heldout.json"
    assert cli.main(["eval-family", "--behaviours", str(ROOT / file), "--noise-levels", "1",
                     "--swarm-sizes", "2", "--sensed-flights", "2", "--predictors", "constant_turn,gkae+tracker",
                     "--out", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert {r["member"] for r in rows} == set(models.MEMBERS) and len(rows) == 2 * len(models.MEMBERS)
    for r in rows:
        assert r["num_uavs"] == 2 and r["noise_m"] == 1.0 and r["rmse_m"]["80"] > 0
        if r["predictor"] == "constant_turn":
            assert r["ratio"]["80"] == 1.0


def test_dropout_is_recorded_and_missed_fixes_cost_constant_turn_accuracy():
    import predictors
    from predictors.evaluation.family_sensed import evaluate_behaviour

    factories = {"constant_turn": lambda: predictors.get("constant_turn")}
    kw = dict(noise_levels=(1.0,), max_turn_rate_radps=0.3, flights=6, steps=480, resamples=100)
    kept = evaluate_behaviour(factories, heldout.simulate_flight, "weave", 3, **kw)
    missed = evaluate_behaviour(factories, heldout.simulate_flight, "weave", 3, dropout=0.6, **kw)
    assert kept[0]["dropout"] == 0.0 and missed[0]["dropout"] == 0.6
    assert missed[0]["rmse_m"]["80"] > 1.2 * kept[0]["rmse_m"]["80"]  # coasting through missed fixes
    with pytest.raises(ValueError, match="dropout"):
        evaluate_behaviour(factories, heldout.simulate_flight, "weave", 3, dropout=1.5, **kw)
