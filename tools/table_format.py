"""The cell and table formatters of the docs' result tables (:mod:`tools.readme_tables`, which
holds every renderer and the registry of tables)."""

from __future__ import annotations

from typing import Any


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}%"


def _g(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}g}"


def _markdown(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _ci(r: dict[str, Any], key: str, digits: int = 1) -> str:
    low, high = r.get("ci", {}).get(key, (None, None))
    value = r[key]
    if value is None:
        return "-"
    return f"{100 * value:.{digits}f}" + ("" if low is None else f" [{100 * low:.{digits}f}, {100 * high:.{digits}f}]")


def _tasks(payload: dict[str, Any]) -> list[tuple[dict[str, Any], list[dict[str, Any]]]]:
    """Each task of a benchmark suite's JSON and its rows (frontier points aside)."""
    return [(t["task"], [r for r in payload["rows"] if r["task"] == t["task"]["name"] and r["role"] != "frontier"])
            for t in payload["tasks"]]
