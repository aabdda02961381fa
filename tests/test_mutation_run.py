"""The mutation run (tools/mutate.py) on a tiny budget: every listed mutation still applies to
exactly one line, a killed and a surviving mutation are told apart, and the checkout is
never written. The full run is ``python -m tools.mutate`` (docs/testing.md)."""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

from tools import mutate
from tools.mutations import MUTATIONS

ROOT = Path(__file__).resolve().parent.parent


def test_every_mutation_applies_to_exactly_one_line_and_names_existing_tests():
    ids = [m.id for m in MUTATIONS]
    assert len(ids) == len(set(ids)) and len(ids) >= 49
    problems = {m.id: mutate.check_applies(m, ROOT) for m in MUTATIONS}
    assert {k: v for k, v in problems.items() if v} == {}
    missing = sorted({t.split("::")[0] for m in MUTATIONS for t in m.tests if not (ROOT / t.split("::")[0]).is_file()})
    assert missing == []


def test_a_tiny_run_kills_one_mutation_reports_a_survivor_and_leaves_the_checkout_alone():
    m13 = next(m for m in MUTATIONS if m.id == "M13")
    fast = "tests/test_pin_solvers.py::test_the_margin_radius_grows_with_the_forecast_age_by_hand"
    unrelated = "tests/test_pin_solvers.py::test_rows_blocks_are_stacked_in_order"
    killed = dataclasses.replace(m13, tests=(fast,))
    survivor = dataclasses.replace(m13, id="M13-unpinned", tests=(unrelated,))
    target = ROOT / m13.path
    before = hashlib.sha256(target.read_bytes()).hexdigest()
    results = mutate.run([killed, survivor], budget_s=120.0, timeout_s=120.0, out=lambda line: None)
    assert hashlib.sha256(target.read_bytes()).hexdigest() == before
    assert [r.status for r in results] == ["killed", "survived"]
    assert "test_the_margin_radius" in results[0].detail
    table = mutate.markdown(results)
    assert "| M13 |" in table and "1 unexplained survivors" in table
