"""README tables are generated from the commands' JSON: rendering, markers, and the README in sync."""

from __future__ import annotations

import json

import pytest

from tools import readme_tables
from covert_uav.benchmark import RESULT_KEYS


def bench_row(label: str, detection: float) -> dict:
    row = {k: 0.5 for k in RESULT_KEYS}
    row.update(controller=label, preset="paper", predictor="oracle", detector="aggregate", episodes=3,
               steps_per_episode=400, seed=0, detection_rate=detection, detected_when_feasible=None,
               mean_power_mw=0.299, decision_ms_median=0.1234)
    return row


def test_marked_sections_are_rebuilt_from_json_and_others_left_alone(tmp_path):
    (tmp_path / "benchmark.json").write_text(json.dumps([bench_row("per_node+oracle", 0.0), bench_row("silence", 0.25)]))
    text = ("intro 1.23\n<!-- table:benchmark -->\nold numbers\n<!-- /table:benchmark -->\n"
            "<!-- table:eval_rl -->\nkept\n<!-- /table:eval_rl -->\nend\n")
    notes = []
    out = readme_tables.render(text, tmp_path, note=notes.append)
    assert "old numbers" not in out and out.startswith("intro 1.23\n") and out.endswith("end\n")
    assert "| per_node+oracle | paper | 0.0% | - |" in out and "| silence | paper | 25.0% |" in out
    assert "| 0.299 | 0.12 |" in out
    assert "2 rows; 3 episodes x 400 steps per row and preset, seeds 0..2, detector aggregate" in out
    assert "kept" in out and "eval_rl.json is missing" in notes[0]
    assert readme_tables.render(out, tmp_path, note=notes.append) == out  # idempotent


def test_an_unknown_marker_is_an_error():
    with pytest.raises(ValueError, match="table:nope has no renderer"):
        readme_tables.render("<!-- table:nope -->\n<!-- /table:nope -->\n")


def test_the_readme_is_in_sync_with_docs_results():
    assert readme_tables.main(["--check"]) == 0


def test_tables_live_in_any_page_and_check_covers_every_page(tmp_path, monkeypatch):
    (tmp_path / "benchmark.json").write_text(json.dumps([bench_row("per_node+oracle", 0.0)]))
    readme, page = tmp_path / "README.md", tmp_path / "benchmark.md"
    readme.write_text("front page\n")
    page.write_text("# Benchmark\n<!-- table:benchmark -->\nold\n<!-- /table:benchmark -->\n")
    monkeypatch.setattr(readme_tables, "pages", lambda: [readme, page])
    monkeypatch.setattr(readme_tables, "SOURCES", {"benchmark": readme_tables.SOURCES["benchmark"]})
    results = ["--results", str(tmp_path)]
    assert readme_tables.main(["--check", *results]) == 1          # the docs page is stale
    assert readme_tables.main(results) == 0
    assert "| per_node+oracle | paper |" in page.read_text() and readme.read_text() == "front page\n"
    assert readme_tables.main(["--check", *results]) == 0
    page.write_text("# Benchmark\n")                                  # the table is in no page
    assert readme_tables.main(["--check", *results]) == 1
    readme.write_text("<!-- table:benchmark -->\n<!-- /table:benchmark -->\n")
    page.write_text("<!-- table:benchmark -->\n<!-- /table:benchmark -->\n")
    with pytest.raises(ValueError, match="table:benchmark is marked in .*README.md and in .*benchmark.md"):
        readme_tables.main(["--check", *results])


def test_the_presets_table_by_hand():
    """One preset, by hand: an interval that is one value shows the value alone, two keys share a
    cell, and a row without a shipped policy says so."""
    from tools.suite_tables import PRESET_COLUMNS, presets_table

    def row(controller, links, det, links_ci=(0.9, 0.99), det_ci=(0.0, 0.0)):
        return {"task": "preset_hard", "controller": controller, "link_satisfaction": links, "detection_rate": det,
                "ci": {"link_satisfaction": list(links_ci), "detection_rate": list(det_ci)}}

    rows = [row(name, 0.95, 0.0) for _, name, _ in PRESET_COLUMNS if name != "rl_gate+gkae"]
    rows[0] = row("uniform+oracle", 1.0, 0.8331, (1.0, 1.0), (0.6869, 0.9589))
    payload = {"tasks": [{"task": {"name": "preset_hard", "preset": "hard", "episodes": 16, "steps": 400}}],
               "rows": rows}
    out = presets_table(payload)
    line = next(x for x in out.splitlines() if x.startswith("| hard |"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[1] == "83.3 [68.7, 95.9]"  # uniform: detection with its interval
    assert cells[3] == "95.0 [90.0, 99.0]"  # the bound's links
    assert cells[5] == "95.0 [90.0, 99.0] / 0.0"  # links, then a detection interval of one value
    assert cells[7] == "(no file)"
    assert "16 episodes x 400 steps per row" in out
