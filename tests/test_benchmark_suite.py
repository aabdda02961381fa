"""The task suite end to end: tasks and their errors, --set, the same JSON with 1 and 2
workers, tables within 100 columns, and the on-demand calibration and its cache."""

from __future__ import annotations

import copy
import io
import json

import numpy as np
import pytest

from covert_env.config import make_config
from covert_uav import cli, results, stats, suite, tables
from covert_uav.benchmark import RESULT_KEYS, parse_token
from covert_uav.evaluation import METRIC_NAMES, TIMING_METRICS


@pytest.fixture(autouse=True)
def own_cache(tmp_path_factory, monkeypatch):
    """Calibrations on demand go to a folder of the test session, never to the user's cache."""
    monkeypatch.setenv("COVERT_UAV_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))


def test_every_suite_task_builds_and_bad_tasks_are_errors_naming_them():
    for name, tasks in suite.SUITES.items():
        assert tasks, name
        for task in tasks:
            assert task.config() is not None and len(task.seeds()) == task.episodes
            assert task.seed + task.episodes <= suite.MAX_SEED and task.hard_because and task.why_care
            for token in task.row_tokens():
                parse_token(token)
    with pytest.raises(ValueError, match="task 'x': unknown configuration key"):
        suite.Task("x", "h", "w", "hard", {"num_uav": 3})
    with pytest.raises(ValueError, match="task 'x': uav_altitude_m must be"):
        suite.Task("x", "h", "w", "hard", {"uav_altitude_m": -1.0})
    with pytest.raises(ValueError, match="reach the validation flights"):
        suite.Task("x", "h", "w", seed=suite.MAX_SEED - 2, episodes=4)
    with pytest.raises(ValueError, match="unknown suite 'nope'"):
        suite.get_suite("nope")
    assert suite.get_task("preset_patrol").config() == make_config("patrol")


def test_the_main_job_runs_the_default_suite_short_and_full_runs_every_task():
    from covert_uav.cmd_benchmark import select_tasks

    parser = cli.build_parser()
    tasks, rows = select_tasks(parser.parse_args(["benchmark"]))
    assert [t.name for t in tasks] == list(suite.DEFAULT_TASKS) and rows is None
    for task in tasks:  # 16 episodes of 300 steps, no margin sweep; the task itself keeps its length
        assert (task.episodes, task.steps, task.frontier_forecasters()) == (16, suite.DEFAULT_STEPS, ())
        assert {suite.BOUND, suite.BASELINE} <= set(task.row_tokens())
        assert suite.get_task(task.name).steps == 450 and suite.get_task(task.name).frontier_forecasters()
    full, _ = select_tasks(parser.parse_args(["benchmark", "--full"]))
    assert [t.name for t in full] == [t.name for t in suite.SUITES["full"]]
    assert {t.steps for t in select_tasks(parser.parse_args(["benchmark", "--full", "--steps", "7"]))[0]} == {7}


def test_row_tokens_with_a_margin_scale():
    assert parse_token("covert_first+gkae+tracker:calibrated*0.5").label == "covert_first+gkae+tracker:calibrated*0.5"
    assert parse_token("covert_first+last_seen:speedmargin*0").label == "covert_first+last_seen:nomargin"
    assert parse_token("covert_first+gkae:calibrated*1").label == "covert_first+gkae:calibrated"
    for bad in ("per_node+gkae*2", "covert_first+gkae:network*2", "covert_first+gkae*x", "covert_first+gkae*-1"):
        with pytest.raises(ValueError, match="bad margin scale"):
            parse_token(bad)


@pytest.mark.parametrize("command", [["benchmark", "--quick", "--no-progress", "--json", "x.json"],
                                     ["simulate", "--steps", "2", "--no-plot", "--json", "x.json"],
                                     ["eval-rl", "--seeds", "1", "--steps", "2"]])
def test_set_errors_exit_2_naming_the_field(command, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for value, message in (("num_uav=4", "unknown configuration field 'num_uav'; did you mean 'num_uavs'?"),
                           ("num_uavs=four", "num_uavs takes an integer"),
                           ("uav_altitude_m=0.5", "uav_altitude_m must be"),
                           ("sensing_interval=300", "must be at least sensing_interval=300")):
        assert cli.main([*command, "--set", value]) == 2, value
        assert message in capsys.readouterr().err, value
    assert not (tmp_path / "x.json").exists()


def test_bad_scales_and_references_exit_2_naming_them(capsys):
    assert cli.main(["benchmark", "--quick", "--scales", "0,x"]) == 2
    assert "--scales takes a comma list of numbers in [0, 1000], got 'x'" in capsys.readouterr().err
    assert cli.main(["benchmark", "--quick", "--reference", "covert_frist+oracle"]) == 2
    assert "unknown controller 'covert_frist'" in capsys.readouterr().err


def test_set_reaches_the_config_and_the_output(tmp_path, capsys):
    path = tmp_path / "b.json"
    assert cli.main(["benchmark", "--quick", "--preset", "hard", "--controllers", "per_node+oracle",
                     "--set", "num_nodes=12", "--set", "required_links=3", "--no-progress", "--json", str(path)]) == 0
    payload = json.loads(path.read_text())
    assert payload["set"] == {"num_nodes": 12, "required_links": 3}
    assert payload["command"] == ["covert-uav", "benchmark", "--quick", "--preset", "hard", "--controllers", "per_node+oracle",
                                  "--set", "num_nodes=12", "--set", "required_links=3", "--no-progress", "--json", str(path)]
    assert payload["tasks"][0]["config"]["num_nodes"] == 12
    assert "task preset_hard: hard + --set num_nodes=12, --set required_links=3, detector" in capsys.readouterr().out
    sim = tmp_path / "s.json"
    assert cli.main(["simulate", "--steps", "3", "--set", "num_uavs=2", "--no-plot", "--json", str(sim)]) == 0
    assert json.loads(sim.read_text())["set"] == {"num_uavs": 2}


def _strip_timing(payload):
    payload = copy.deepcopy(payload)
    payload.pop("run"), payload.pop("command")
    for row in payload["rows"]:
        for key in TIMING_METRICS:
            row.pop(key), row["ci"].pop(key), row.get("difference", {}).pop(key, None)
    return payload


def test_the_same_json_with_one_and_two_workers(tmp_path, capsys):
    args = ["benchmark", "--task", "preset_paper", "--controllers",
            "per_node+oracle,covert_first+oracle:nomargin,covert_first+last_seen:speedmargin",
            "--frontiers", "constant_turn", "--scales", "0.5", "--episodes", "3", "--steps", "400",
            "--no-progress", "--no-plots"]
    runs = {}
    for workers in (1, 2):
        path = tmp_path / f"w{workers}.json"
        assert cli.main([*args, "--workers", str(workers), "--json", str(path)]) == 0
        runs[workers] = json.loads(path.read_text())
    assert runs[2]["run"]["workers"] == 2
    assert _strip_timing(runs[1]) == _strip_timing(runs[2])
    rows = {r["controller"]: r for r in runs[1]["rows"]}
    assert set(rows) == {"per_node+oracle", "covert_first+oracle:nomargin", "covert_first+last_seen:speedmargin",
                         "covert_first+constant_turn:calibrated*0.5"}
    assert rows["covert_first+oracle:nomargin"]["role"] == "bound"
    for row in rows.values():  # every metric has its interval, every difference is against the bound
        assert set(RESULT_KEYS) <= set(row) and set(row["ci"]) == set(METRIC_NAMES)
        assert row["difference"]["against"] == "covert_first+oracle:nomargin"
    assert rows["covert_first+oracle:nomargin"]["difference"]["link_satisfaction"]["value"] == 0.0
    assert set(runs[1]["tasks"][0]["value_of_prediction"]) == {"constant_turn", "last_seen"}


def _extreme(result):
    """Every interval of every row at its widest printable values."""
    for label, row in result.rows.items():
        wide = {k: stats.Estimate(-0.999 if k != "steps" else 12800.0, -0.999, 0.999, "bootstrap",
                                  draws=np.linspace(-0.999, 0.999, len(result.indices))) for k in METRIC_NAMES}
        for k in ("mean_power_mw", "rx_ratio_max", "rx_ratio_p95", "rx_ratio_median", "decision_ms_median"):
            wide[k] = stats.Estimate(-123.456, -999.999, 999.999, "bootstrap", draws=np.linspace(-999, 999, len(result.indices)))
        result.rows[label] = results.RowResult(label, row.plan, row.evaluation, wide, row.role)
    return result


def test_tables_fit_100_columns_with_no_cut_cell():
    from rich.console import Console

    rows = ["covert_first+oracle:nomargin", "covert_first+last_seen:speedmargin", "covert_first+oracle",
            "covert_first+gkae+tracker:calibrated*0.25", "covert_first+constant_velocity:calibrated*1.5",
            "per_node+constant_velocity", "two_way+oracle", "silence", "rl"]
    task = suite.get_task("preset_hard").replace(episodes=2, steps=3)
    result = _extreme(results.run_task(task, rows=rows, frontiers=(), progress=False, note=lambda s: None))
    screen = Console(width=100, file=io.StringIO(), record=True)
    for item in tables.render([result], wide=True):
        screen.print(item)
    text = screen.export_text()
    assert max(len(line) for line in text.splitlines()) <= 100
    assert "…" not in text
    for label, row in result.rows.items():
        if "+" in label and row.plan.pairing.predictor:
            assert tables.readable(label, row.role) in text, label
    for needed in ("-99.9 [-99.9,99.9]", "-123 [-1000,1000]", "(bound)", "(baseline)",
                   "oracle, default margin", "gkae+tracker, calibrated x0.25", "rl_gate (gkae, its own)"):
        assert needed in text, needed
    assert "best covert row" in text and "value of prediction" in text


def test_the_headline_sets_the_gkae_row_against_constant_turn_then_the_bound():
    rows = [suite.BOUND, suite.BASELINE, "covert_first+gkae:calibrated", "covert_first+constant_turn:calibrated"]
    task = suite.get_task("preset_hard").replace(episodes=2, steps=5)
    result = results.run_task(task, rows=rows, frontiers=(), progress=False, note=lambda s: None)
    line = tables.headline(result)[2]
    versus_ct = result.difference("covert_first+gkae:calibrated", "link_satisfaction", tables.CONSTANT_TURN_ROW)
    versus_bound = result.difference("covert_first+gkae:calibrated", "link_satisfaction", suite.BOUND)
    assert line.startswith(f"covert_first+gkae:calibrated vs {tables.CONSTANT_TURN_ROW}: {tables._pts(versus_ct)} pts links, ")
    assert line.index(tables.CONSTANT_TURN_ROW) < line.index(f"vs bound: {tables._pts(versus_bound)} pts links")
    without = results.run_task(task, rows=rows[:3], frontiers=(), progress=False, note=lambda s: None)
    assert tables.CONSTANT_TURN_ROW not in tables.headline(without)[2]  # only a row the task has


def test_calibration_cache_miss_hit_and_a_damaged_file(tmp_path, monkeypatch):
    from predictors.evaluation import radius_cache as rc
    from predictors.tracking.radii import error_radius

    monkeypatch.setenv("COVERT_UAV_CACHE", str(tmp_path))  # a fresh cache for this test
    config = make_config("flocking", sensing_interval=20, prediction_horizon=20)
    calls = []
    real = rc.calibrate_scenario
    monkeypatch.setattr(rc, "calibrate_scenario", lambda *a, **k: calls.append(a) or real(*a, **k))
    first = rc.radius_for("constant_turn", config, 0.95, flights=6, steps=100, progress=None)  # a miss: calibrates
    assert first.shape == (20,) and np.all(np.diff(first) >= -1e-9) and len(calls) == 1
    (path,) = (tmp_path / "radii").iterdir()
    again = rc.radius_for("constant_turn", config, 0.95, flights=6, steps=100, progress=None)  # a hit: read back
    np.testing.assert_array_equal(first, again)
    assert len(calls) == 1
    rc.radius_for("constant_turn", config.replace(sensing_noise_m=1.0), 0.95, flights=6, steps=100, progress=None)
    assert len(calls) == 2 and len(list((tmp_path / "radii").iterdir())) == 2  # another signature, another file
    path.write_text(path.read_text()[:-20])
    with pytest.raises(ValueError, match=f"calibration cache file {path} is damaged"):
        rc.radius_for("constant_turn", config, 0.95, flights=6, steps=100, progress=None)
    body = json.loads((tmp_path / "radii" / next(p.name for p in (tmp_path / "radii").iterdir() if p != path)).read_text())
    assert body["signature"]["noise_m"] == 1.0 and body["signature"]["model_sha256"] is None
    shipped = make_config("hard")  # the shipped table covers the presets: no calibration
    np.testing.assert_array_equal(rc.radius_for("constant_turn", shipped, progress=None), error_radius("constant_turn", shipped))
    assert len(calls) == 2
    learned = rc.signature("gkae+tracker", config)
    assert learned["model_sha256"] is not None and len(learned["model_sha256"]) == 64


def test_calibrated_rows_run_on_a_scenario_no_table_covers(tmp_path, monkeypatch, capsys):
    import functools

    from predictors.evaluation import radius_cache as rc
    from predictors.tracking.radii import error_radius

    sets = ["num_uavs=12", "uav_altitude_m=80", "sensing_interval=250", "prediction_horizon=250"]
    config = suite.get_task("sparse_sensing").config(num_uavs=12, uav_altitude_m=80.0, sensing_interval=250,
                                                      prediction_horizon=250)
    with pytest.raises(ValueError, match="no calibrated motion matches"):
        error_radius("constant_turn", config)  # the shipped table does not cover it
    monkeypatch.setenv("COVERT_UAV_CACHE", str(tmp_path))
    monkeypatch.setattr(rc, "radius_for", functools.partial(rc.radius_for, flights=8, steps=300))  # a small calibration
    path = tmp_path / "b.json"
    argv = ["benchmark", "--task", "sparse_sensing", *[w for s in sets for w in ("--set", s)], "--controllers",
            "covert_first+constant_turn:calibrated,covert_first+gkae+tracker:calibrated", "--episodes", "1",
            "--steps", "20", "--frontiers", "none", "--workers", "1", "--no-progress", "--json", str(path)]
    assert cli.main(argv) == 0
    rows = json.loads(path.read_text())["rows"]
    assert [r["controller"] for r in rows] == ["covert_first+constant_turn:calibrated",
                                               "covert_first+gkae+tracker:calibrated"]
    assert len(list((tmp_path / "radii").iterdir())) == 2  # one calibration per predictor, cached
    assert cli.main(argv) == 0  # the second run reads the cache


def test_the_suite_selection_script_measures_the_gap():
    from scripts import load_script

    module = load_script("benchmarks/suite_selection.py")
    (row,) = module.measure([suite.get_task("preset_hard")], episodes=2, steps=5, workers=1, progress=False)
    assert set(row) >= {"bound", "baseline", "gap", "apart", "rows"}
    assert row["gap"]["value"] == pytest.approx(row["bound"]["value"] - row["baseline"]["value"])


def test_run_frontier_gives_each_forecaster_its_curve():
    from covert_uav import frontier

    task = suite.get_task("sparse_sensing").replace(episodes=2, steps=12)
    result = frontier.run_frontier(task, ["last_seen"], scales=(0, 0.5, 1), progress=False)
    curve = result.curves["last_seen"]
    assert [p.label for p in curve.points][-1] == "silence"
    assert {p.label for p in curve.points[:-1]} == {"covert_first+last_seen:nomargin", "covert_first+last_seen:speedmargin*0.5",
                                                    "covert_first+last_seen:speedmargin"}
    reach = frontier.value_at_detection(curve, 0.01)
    assert reach.low <= reach.value <= reach.high
    assert reach.value >= result.estimate(suite.BASELINE, "link_satisfaction").value  # the baseline is on the curve
    vop = result.value_of_prediction("last_seen")
    assert vop is not None and (vop.value is None or vop.value >= 0.0)
