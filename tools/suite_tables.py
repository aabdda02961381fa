"""The task suite's frontier table of the docs (rendered by :mod:`tools.readme_tables`)."""

from __future__ import annotations

from typing import Any


def _est(e: dict[str, Any] | None, scale: float = 100.0, digits: int = 1, signed: bool = False) -> str:
    if not e or e.get("value") is None:
        return "-"
    sign = "+" if signed else ""
    low = "" if e.get("low") is None else f" [{scale * e['low']:.{digits}f}, {scale * e['high']:.{digits}f}]"
    return f"{scale * e['value']:{sign}.{digits}f}{low}"


def frontier_table(payload: dict[str, Any]) -> str:
    """``covert-uav benchmark --frontiers ... --json``: per task the bound, the baseline and the gap
    between them (paired), then per forecaster the node-steps at C links its margin frontier reaches
    at <= 1% of steps detected and its value of prediction, each with its interval."""
    from tools.readme_tables import _markdown

    rows = {(r["task"], r["controller"]): r for r in payload["rows"]}
    body = []
    for summary in payload["tasks"]:
        task = summary["task"]
        name, ref = task["name"], summary.get("reference")
        bound, baseline = rows.get((name, ref)), rows.get((name, "covert_first+last_seen:speedmargin"))
        gap = None if baseline is None else (baseline.get("difference") or {}).get("link_satisfaction")
        gap = None if gap is None else {"value": -gap["value"], "low": -gap["high"], "high": -gap["low"]}
        first = True
        for forecaster, reach in summary.get("links_at_1pct_detection", {}).items():
            vop = summary.get("value_of_prediction", {}).get(forecaster)
            head = [f"`{name}`", _est(bound and {"value": bound["link_satisfaction"],
                                                  "low": bound["ci"]["link_satisfaction"][0],
                                                  "high": bound["ci"]["link_satisfaction"][1]}),
                    _est(baseline and {"value": baseline["link_satisfaction"],
                                       "low": baseline["ci"]["link_satisfaction"][0],
                                       "high": baseline["ci"]["link_satisfaction"][1]}),
                    _est(gap, signed=True)] if first else ["", "", "", ""]
            points = len(summary.get("frontiers", {}).get(forecaster, {}).get("points", [])) - 1
            body.append(head + [f"{forecaster} ({points} margins)", _est(reach), _est(vop, 1.0, 2)])
            first = False
    first = payload["tasks"][0]["task"] if payload["tasks"] else {"episodes": 0, "steps": 0}
    note = (f"{first['episodes']} episodes x {first['steps']} steps per row, every row on the task's seeds. "
            "Links: node-steps at C links, %. Gap: bound minus baseline, paired, points. Reach: the most "
            "links the forecaster's covert_first frontier (its margin scaled, with silence) reaches at <= 1% "
            "of steps detected. VoP: the share of the gap it closes there (1: the bound; 0: the baseline). "
            "[95% interval]: episode bootstrap, paired.")
    return _markdown(["task", "bound links", "baseline links", "gap, pts", "forecaster", "reach at <= 1% detected",
                      "VoP"], body) + "\n\n" + note


#: the shipped-preset table's columns: (header, row name, what the cell shows)
PRESET_COLUMNS = (
    ("uniform + oracle, detected", "uniform+oracle", ("detection_rate",)),
    ("per_node + oracle, detected", "per_node+oracle", ("detection_rate",)),
    ("bound, links", "covert_first+oracle:nomargin", ("link_satisfaction",)),
    ("last_seen + speed margin, links", "covert_first+last_seen:speedmargin", ("link_satisfaction",)),
    ("covert_first + gkae, links / detected", "covert_first+gkae", ("link_satisfaction", "detection_rate")),
    ("+ tracker, calibrated, links / detected", "covert_first+gkae+tracker:calibrated",
     ("link_satisfaction", "detection_rate")),
    ("rl_gate, links / detected", "rl_gate+gkae", ("link_satisfaction", "detection_rate")),
)


def presets_table(payload: dict[str, Any]) -> str:
    """``covert-uav benchmark --suite paper --json``: per preset the closed forms' detection with
    the true future, the bound's and the baseline's links, and the covertness-first and RL rows
    (a cell with an interval that is one value shows the value alone; "no file": no shipped policy)."""
    from tools.readme_tables import _markdown

    def cell(r: dict[str, Any] | None, keys: tuple[str, ...]) -> str:
        if r is None:
            return "(no file)"
        parts = []
        for key in keys:
            low, high = r["ci"][key]
            parts.append(f"{100 * r[key]:.1f}" + ("" if f"{100 * low:.1f}" == f"{100 * high:.1f}"
                                                    else f" [{100 * low:.1f}, {100 * high:.1f}]"))
        return " / ".join(parts)

    rows = {(r["task"], r["controller"]): r for r in payload["rows"]}
    body = [[task["preset"] if task.get("preset") else task["name"]]
            + [cell(rows.get((task["name"], name)), keys) for _, name, keys in PRESET_COLUMNS]
            for task in (t["task"] for t in payload["tasks"])]
    first = payload["tasks"][0]["task"] if payload["tasks"] else {"episodes": 0, "steps": 0}
    note = (f"{first['episodes']} episodes x {first['steps']} steps per row, every row on the preset's seeds. "
            "Node-steps at C links and steps detected, % [95% interval over episodes]; the bound is "
            "covert_first with the true future and no margin, the baseline last-seen positions with the "
            "guaranteed speed margin.")
    return _markdown(["preset"] + [h for h, _, _ in PRESET_COLUMNS], body) + "\n\n" + note
