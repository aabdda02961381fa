"""A behaviours file of one's own: a file without the names, with a malformed member, or whose
flights have another shape or a non-finite position is refused naming the file and what is wrong;
a well-formed one (dict records included) loads and flies."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from predictors.evaluation.behaviours import CheckedFlight, load_behaviours

GOOD = """
import numpy as np
MEMBERS = {"line": {"coupled": False, "constant_turn_exact": True},
           "drifty": {"coupled": True, "constant_turn_exact": False, "drift": True}}
MAX_TURN_RATE_RADPS = 0.2

def simulate_flight(member, L, steps, rng):
    start = rng.uniform(0.0, 1000.0, (1, L, 3))
    return start + 20.0 * 0.1 * np.arange(steps)[:, None, None] * np.array([1.0, 0.0, 0.0])
"""


def _file(tmp_path, text, name="mine.py"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_a_well_formed_file_loads_and_flies(tmp_path):
    members, fly = load_behaviours(_file(tmp_path, GOOD))
    assert members == {
        "line": {"max_turn_rate_radps": 0.2, "coupled": False, "constant_turn_exact": True, "drift": False},
        "drifty": {"max_turn_rate_radps": 0.2, "coupled": True, "constant_turn_exact": False, "drift": True}}
    a = fly("line", 3, 7, np.random.default_rng(1))
    assert a.shape == (7, 3, 3) and a.dtype == float
    np.testing.assert_array_equal(a, fly("line", 3, 7, np.random.default_rng(1)))
    np.testing.assert_allclose(np.diff(a[:, :, 0], axis=0), 2.0)


@pytest.mark.parametrize("text, expected", [
    ("def simulate_flight(m, L, s, rng): pass", "must define MEMBERS, a non-empty dict"),
    ("MEMBERS = {}\ndef simulate_flight(m, L, s, rng): pass", "must define MEMBERS, a non-empty dict"),
    ("MEMBERS = {'a': {'coupled': True, 'constant_turn_exact': False}}", "must define simulate_flight(member, L, steps, rng)"),
    ("MEMBERS = {'a': {'coupled': True}}\ndef simulate_flight(m, L, s, rng): pass",
     r"MEMBERS['a'] must be a record with ['coupled', 'constant_turn_exact'] under a str name; it lacks ['constant_turn_exact']"),
    ("MEMBERS = {'a': object()}\ndef simulate_flight(m, L, s, rng): pass", "it lacks ['coupled', 'constant_turn_exact']"),
    ("MEMBERS = {'a': {'coupled': 1, 'constant_turn_exact': 0}}\nMAX_TURN_RATE_RADPS = -1\n"
     "def simulate_flight(m, L, s, rng): pass", "MAX_TURN_RATE_RADPS must be a positive number, got -1.0"),
])
def test_a_malformed_file_is_refused_naming_it(tmp_path, text, expected):
    path = _file(tmp_path, text)
    with pytest.raises(ValueError) as err:
        load_behaviours(path)
    assert str(err.value).startswith(f"--behaviours: {path}") and expected in str(err.value), str(err.value)


def test_a_missing_file_is_refused(tmp_path):
    with pytest.raises(ValueError, match="is not a Python file"):
        load_behaviours(tmp_path / "nope.py")


@pytest.mark.parametrize("returned, expected", [
    (lambda s, L: None, "must return positions (steps, L, 3) in metres, got NoneType"),
    (lambda s, L: np.zeros((s, L)), "must return positions of shape (6, 2, 3) in metres, got shape (6, 2)"),
    (lambda s, L: np.zeros((s, L + 1, 3)), "got shape (6, 3, 3)"),
    (lambda s, L: np.where(np.arange(s * L * 3).reshape(s, L, 3) == 10, np.inf, 0.0),
     "returned a non-finite position (inf at step 1, UAV 1)"),
])
def test_a_flight_of_another_shape_or_with_a_non_finite_position_is_refused(tmp_path, returned, expected):
    fly = CheckedFlight(lambda member, L, steps, rng: returned(steps, L), tmp_path / "mine.py")
    with pytest.raises(ValueError) as err:
        fly("a", 2, 6, np.random.default_rng(0))
    assert str(err.value).startswith(f"{tmp_path / 'mine.py'}: simulate_flight('a', 2, 6, rng)") and expected in str(err.value)


def test_eval_family_reports_a_bad_file_as_an_error_not_a_traceback(tmp_path, capsys):
    from covert_uav import cli

    path = _file(tmp_path, "MEMBERS = {'a': {'coupled': True}}\ndef simulate_flight(m, L, s, rng): pass")
    rc = cli.main(["eval-family", "--behaviours", str(path), "--noise-levels", "1", "--swarm-sizes", "2",
                   "--sensed-flights", "1", "--predictors", "constant_turn", "--out", str(tmp_path / "o.json")])
    assert rc == 2 and "it lacks ['constant_turn_exact']" in capsys.readouterr().err
    assert not (tmp_path / "o.json").exists()
