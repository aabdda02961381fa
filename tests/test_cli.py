"""The command-line tool: help texts, errors for unknown names, output folders, tables
that fit 100 columns, and the commands that wrap the evaluation library."""

from __future__ import annotations

import argparse
import io
import json

import pytest

from covert_uav import benchmark, cli
from covert_uav.outputs import run_folder


def subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = cli.build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_every_subcommand_and_option_has_help_and_shows_its_default():
    for name, sub in subcommands().items():
        assert sub.description, f"{name} has no description"
        assert sub.formatter_class is argparse.ArgumentDefaultsHelpFormatter, name
        for action in sub._actions:
            if action.dest == "help":
                continue
            assert action.help, f"{name} {action.option_strings} has no help"
        assert "(default: " in sub.format_help(), name


def test_unknown_predictor_or_controller_is_an_error_naming_the_valid_ones(capsys):
    assert cli.main(["benchmark", "--controllers", "covert_first+gkea", "--quick"]) == 2
    err = capsys.readouterr().err
    assert "unknown predictor 'gkea'" in err and "'constant_turn'" in err and "'oracle'" in err
    assert cli.main(["benchmark", "--controllers", "per_nod", "--quick"]) == 2
    err = capsys.readouterr().err
    assert "unknown controller 'per_nod'" in err and "'per_node'" in err
    assert cli.main(["benchmark", "--model", "gkea=x.pt", "--quick"]) == 2
    assert "unknown predictor 'gkea'" in capsys.readouterr().err
    assert cli.main(["simulate", "--predictor", "nope", "--steps", "2"]) == 2
    assert "unknown predictor 'nope'" in capsys.readouterr().err


def test_run_folders_are_never_reused(tmp_path):
    first = run_folder("benchmark", root=tmp_path)
    second = run_folder("benchmark", root=tmp_path)
    quick = run_folder("benchmark", root=tmp_path, tag="quick")
    assert len({first, second, quick}) == 3 and all(p.is_dir() for p in (first, second, quick))
    assert first.parent == second.parent == tmp_path / "benchmark" and quick.name.startswith("quick-")
    assert run_folder("benchmark", out=tmp_path / "mine", root=tmp_path) == tmp_path / "mine"


def test_two_benchmark_runs_write_two_folders_and_json_alone_writes_only_json(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    args = ["benchmark", "--quick", "--preset", "paper", "--controllers", "silence", "--no-progress", "--no-plots"]
    assert cli.main(args) == 0 and cli.main(args) == 0
    runs = sorted((tmp_path / "outputs" / "benchmark").iterdir())
    assert len(runs) == 2 and all((r / "results.json").is_file() and (r / "results.csv").is_file() for r in runs)
    assert cli.main([*args, "--json", "only.json"]) == 0
    assert len(list((tmp_path / "outputs" / "benchmark").iterdir())) == 2
    rows = json.loads((tmp_path / "only.json").read_text())["rows"]
    assert [r["controller"] for r in rows] == ["silence"] and rows[0]["detection_rate"] == 0.0
    assert set(benchmark.RESULT_KEYS) <= set(rows[0]) and set(rows[0]["ci"]) == set(benchmark.METRIC_NAMES)


def test_benchmark_detector_option_reaches_the_config(tmp_path, capsys):
    path = tmp_path / "rows.json"
    rc = cli.main(["benchmark", "--quick", "--preset", "hard", "--controllers", "per_node+oracle",
                   "--detector", "per_node", "--no-progress", "--json", str(path)])
    assert rc == 0
    (row,) = json.loads(path.read_text())["rows"]
    assert row["detector"] == "per_node"
    # every covertness metric is in the row (0 or 1 per step under a threshold detector)
    for key in ("detection_probability_mean", "covertness_violation_rate", "excess_detection_probability"):
        assert 0.0 <= row[key] <= 1.0
    assert "detector per_node" in capsys.readouterr().out


def test_eval_rl_compares_the_policy_with_the_references(tmp_path, capsys):
    path = tmp_path / "rl.json"
    assert cli.main(["eval-rl", "--preset", "hard_flocking", "--seeds", "1", "--steps", "20", "--json", str(path)]) == 0
    results = json.loads(path.read_text())["results"]
    policy = next(iter(results))
    assert policy.startswith("rl") and {"silence", "full_power"} <= set(results)
    assert results["silence"]["mean_reward"] == 0.0 and results["silence"]["link_satisfaction"] == 0.0
    assert results["full_power"]["detection_rate"] == 1.0 and results["full_power"]["mean_power_mw"] == pytest.approx(100.0)
    for row in results.values():  # the metrics of covert_uav.evaluation, one name each
        assert {"detection_rate", "detection_probability_mean", "mean_reward", "decision_ms_median"} <= set(row)
    out = capsys.readouterr().out
    assert "silence" in out and policy in out


def test_simulate_writes_its_own_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["simulate", "--steps", "30", "--controller", "silence"]) == 0
    (run,) = (tmp_path / "outputs" / "simulate").iterdir()
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["detection_rate"] == 0.0 and metrics["steps"] == 30
    assert (run / "episode.png").stat().st_size > 0


def test_eval_predictors_tables_fit_100_columns():
    from rich.console import Console

    from predictors.evaluation import windows as pe

    rows = [{"preset": preset, "role": "robustness" if preset == "patrol" else "main", "predictor": name,
             "windows": 560, "status": "ok", "rmse_m": {str(h): 123.456 for h in pe.HORIZONS}, "eps_pred": 1.2345e-10}
            for preset in pe.PRESETS for name in ("constant_velocity", "gkae")]
    screen = Console(width=100, file=io.StringIO(), record=True)
    for item in pe.tables(rows, 10):
        screen.print(item)
    text = screen.export_text()
    assert max(len(line) for line in text.splitlines()) <= 100 and "…" not in text
    assert text.count("constant_velocity") == 3 and "patrol (robustness)" in text


def test_benchmark_with_the_radiometer_reports_graded_detection(tmp_path, capsys):
    path = tmp_path / "rows.json"
    rc = cli.main(["benchmark", "--quick", "--preset", "hard", "--controllers", "per_node+oracle,silence",
                   "--detector", "radiometer", "--no-progress", "--json", str(path)])
    assert rc == 0
    rows = {r["controller"]: r for r in json.loads(path.read_text())["rows"]}
    graded = rows["per_node+oracle"]
    assert graded["detector"] == "radiometer"
    assert 0.0 < graded["detection_probability_mean"] < 1.0  # neither 0 nor 1 on every step
    assert graded["excess_detection_probability"] <= graded["detection_probability_mean"]
    assert rows["silence"]["detection_probability_mean"] == 0.0
    assert "detector radiometer" in capsys.readouterr().out


def test_benchmark_variants_calibrated_and_network_and_tracked_predictors():
    from covert_uav.benchmark import parse_pairings, run_benchmark

    pairings = parse_pairings("covert_first+constant_turn:calibrated,covert_first+last_seen+tracker,covert_first+gkae:network")
    assert [p.label for p in pairings] == ["covert_first+constant_turn:calibrated", "covert_first+last_seen+tracker",
                                           "covert_first+gkae:network"]
    rows, _ = run_benchmark(pairings, ["hard_flocking_noisy"], episodes=1, steps=30, seed=0, note=lambda s: None,
                            progress=False, overrides={"detector": "radiometer"})
    assert len(rows) == 3 and all(0.0 <= r["detection_probability_mean"] <= 1.0 for r in rows)
    with pytest.raises(ValueError, match="unknown variant"):
        parse_pairings("per_node+gkae:calibrated")
