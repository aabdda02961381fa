"""tools.replace_rows: one controller's rows from a later run, the shared rows checked equal."""

from __future__ import annotations

import copy
import json

import pytest

from tools.replace_rows import main, replace_rows


def payload(cc_links: float, bound_links: float = 0.99, *, episodes: int = 16) -> dict:
    task = {"name": "connectivity", "preset": "hard_flocking", "overrides": {"sink_nodes": [0]}, "episodes": episodes,
            "steps": 400, "seed": 0}

    def row(controller: str, links: float, ms: float) -> dict:
        return {"task": "connectivity", "controller": controller, "role": "", "link_satisfaction": links,
                "decision_ms_median": ms, "ci": {"link_satisfaction": [links - 0.01, links + 0.01],
                                                 "decision_ms_median": [ms, ms]},
                "difference": {"against": "covert_first+oracle:nomargin", "decision_ms_median": {"value": ms}}}

    return {"command": ["covert-uav", "benchmark"], "intervals": {"timing_metrics": ["decision_ms_median"]},
            "tasks": [{"task": task}], "headline": {"connectivity": ["best covert row: covert_first+gkae"]},
            "rows": [row("covert_connected+oracle:nomargin", cc_links, 50.0),
                     row("covert_first+oracle:nomargin", bound_links, 0.2 + cc_links),  # timing: may differ
                     row("two_way+oracle", 1.0, 300.0)],
            "run": {"wall_s": 1.0}}


def test_the_controller_rows_are_taken_and_the_others_kept():
    base, new = payload(0.08), payload(0.9)
    new["rows"] = new["rows"][:2]  # the later run: the controller and the reference only
    out, checked = replace_rows(base, new, "covert_connected")
    assert [r["link_satisfaction"] for r in out["rows"]] == [0.9, 0.99, 1.0]
    assert checked == ["connectivity/covert_first+oracle:nomargin"]
    assert out["replaced"]["rows"] == 1 and out["replaced"]["command"] == new["command"]
    assert base["rows"][0]["link_satisfaction"] == 0.08  # the input is not changed


def test_shared_rows_that_differ_and_other_tasks_are_refused():
    base = payload(0.08)
    with pytest.raises(ValueError, match="covert_first.*differs between the runs in \\['ci', 'link_satisfaction'\\]"):
        replace_rows(base, payload(0.9, bound_links=0.98), "covert_connected")
    with pytest.raises(ValueError, match="task 'connectivity' of the new run differs"):
        replace_rows(base, payload(0.9, episodes=8), "covert_connected")
    named = copy.deepcopy(base)
    named["headline"]["connectivity"] = ["best covert row: covert_connected+gkae"]
    with pytest.raises(ValueError, match="headline"):
        replace_rows(named, payload(0.9), "covert_connected")
    with pytest.raises(ValueError, match="no row of the base"):
        replace_rows(base, payload(0.08), "silence")


def test_the_command_rewrites_the_file(tmp_path):
    base, new = tmp_path / "base.json", tmp_path / "new.json"
    base.write_text(json.dumps(payload(0.08)))
    new.write_text(json.dumps(payload(0.9)))
    assert main([str(base), str(new), "--controller", "covert_connected"]) == 0
    assert json.loads(base.read_text())["rows"][0]["link_satisfaction"] == 0.9
