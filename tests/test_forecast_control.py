"""benchmarks/forecast_control.py on a tiny budget: the sweep's scales reach the frontier, bad scales are refused."""

from __future__ import annotations

import pytest

from tests.scripts import load_script

fc = load_script("benchmarks/forecast_control.py")


def test_the_sweep_runs_the_given_scales_and_reports_links_at_one_percent(tmp_path):
    out = tmp_path / "fc.json"
    results = fc.main(["--task", "sparse_sensing", "--forecasters", "constant_turn", "--episodes", "1", "--steps", "6",
                       "--scales", "0.5,3", "--json", str(out)])
    (r,) = results
    rows = [p["row"] for p in r["frontiers"]["constant_turn"]["points"]]
    assert rows == ["covert_first+constant_turn:calibrated*0.5", "covert_first+constant_turn:calibrated*3", "silence"]
    assert 0.0 <= r["links_at_1pct"]["constant_turn"]["value"] <= 1.0 and out.is_file()


@pytest.mark.parametrize("scales", ["1,x", "-1,2"])
def test_bad_scales_are_refused_naming_the_option(scales, capsys):
    with pytest.raises(SystemExit):
        fc.parse(["--scales", scales])
    assert "--scales" in capsys.readouterr().err


@pytest.mark.parametrize("flag, shown", [([], True), (["--no-progress"], False)])
def test_progress_bar_goes_to_stderr_unless_turned_off(flag, shown, capsys):
    assert fc.parse(flag).progress is shown
    fc.main(["--task", "sparse_sensing", "--forecasters", "constant_turn", "--episodes", "1", "--steps", "3",
             "--scales", "1", *flag])
    captured = capsys.readouterr()
    assert ("step" in captured.err) is shown  # tqdm's unit
    assert "| sparse_sensing | constant_turn |" in captured.out  # the table is printed either way
