"""The forecast floor (predictors.evaluation.forecast_floor, benchmarks/forecast_floor.py): a known
variance by hand, zero where the future is fixed, branches that share the flight's past bit for bit,
and refusals of behaviours that cannot be branched."""

from __future__ import annotations

import json
import zlib

import numpy as np
import pytest

from covert_env.config import make_config
import predictors
from predictors.evaluation.family_sensed import evaluate_behaviour, family_fly, family_members, fly_flights
from predictors.evaluation.forecast_floor import branch_futures, floor_mse, floor_rows
from predictors.training.families import fly_controlled, start_state
from tests.scripts import load_script

CFG = make_config("paper")
SIGMA = 0.05  # rad/s: the toy's white turn rate
_OWN = np.random.default_rng(0)  # a generator of the toy's own, for the refusal


def white_turns(member: str, num_uavs: int, steps: int, rng) -> np.ndarray:
    """A toy behaviour: each step's turn rate drawn afresh, N(0, SIGMA^2), no warm-up."""
    state = start_state(CFG, num_uavs, rng)
    own = member == "own_generator"

    def control(state, t):
        return (_OWN if own else rng).normal(0.0, SIGMA, num_uavs)

    return fly_controlled(CFG, state, steps, control)


def not_controlled(member: str, num_uavs: int, steps: int, rng) -> np.ndarray:
    return np.zeros((steps, num_uavs, 3)) + rng.uniform(0.0, 1.0, (1, num_uavs, 3))


def test_the_floor_of_white_turns_is_the_variance_computed_by_hand():
    # A branch's first fresh turn is the one the call before the instant's row makes, so the heading of
    # step j > k carries j - k fresh turns and row k + h's lateral offset (small angles) is
    # v dt^2 sum_{m=1..h} m w_m: variance (v dt^2)^2 SIGMA^2 h (h + 1) (2h + 1) / 6. A switch one call
    # later would give h - 1 in place of h: 16% less at h = 20, and nothing at h = 1.
    horizon = 20
    got = floor_mse(white_turns, "white", 8, flights=8, steps=240, branches=16, config=CFG, horizon=horizon).mean(axis=0)
    h = np.arange(1, horizon + 1)
    expected = (CFG.uav.uav_speed_mps * CFG.dt_s ** 2) ** 2 * SIGMA ** 2 * h * (h + 1) * (2 * h + 1) / 6
    assert got[0] > 0  # the row after the instant already differs
    np.testing.assert_allclose(got.sum(), expected.sum(), rtol=0.06)
    np.testing.assert_allclose(got[[0, 4, 9, 19]], expected[[0, 4, 9, 19]], rtol=0.15)


def test_branches_share_the_flight_up_to_the_instant_bit_for_bit_and_differ_after_it():
    length, row = 300, 120
    truth = fly_flights(white_turns, "white", 3, 1, length, 5)[0]
    futures = branch_futures(white_turns, "white", 3, length, [5, zlib.crc32(b"white"), 3, 0], row, 30, 4, [1], truth)
    assert futures.shape == (4, 31, 3, 3)
    assert (futures[:, 0] == truth[row]).all()
    assert (np.abs(futures[:, 1:] - truth[None, row + 1 : row + 31]).max(axis=(1, 2, 3)) > 0).all()
    assert np.abs(futures[0] - futures[1]).max() > 0  # each branch a future of its own
    again = branch_futures(white_turns, "white", 3, length, [5, zlib.crc32(b"white"), 3, 0], row, 30, 4, [1], truth)
    np.testing.assert_array_equal(futures, again)  # same seeds, same futures


def test_the_floor_is_zero_where_the_future_is_fixed_by_the_past():
    heldout = load_script("benchmarks/heldout_swarms.py")  # tight orbits: constant turn is exact
    per = floor_mse(heldout.simulate_flight, "tight_orbits", 4, flights=2, steps=160, branches=3, horizon=80)
    assert per.shape == (2, 80) and (per == 0).all()
    circles = floor_mse(family_fly, "circles", 3, flights=2, steps=160, branches=3, horizon=40)
    assert (circles == 0).all()


def test_a_random_family_member_has_a_floor_that_grows_with_the_horizon():
    per = floor_mse(family_fly, "drift", 4, flights=3, steps=160, branches=4, horizon=80).mean(axis=0)
    assert per[0] >= 0 and per[79] > per[39] > per[19] > 0


def test_the_env_presets_branch_through_their_own_steps():
    # flocking draws nothing after its start: a zero floor; patrol draws waypoints: a floor, and a past
    # shared bit for bit (branch_futures checks it against the flight on every branch)
    assert (floor_mse(family_fly, "flocking", 3, flights=2, steps=160, branches=2, horizon=80) == 0).all()
    per = floor_mse(family_fly, "patrol", 3, flights=2, steps=400, branches=3, horizon=80).mean(axis=0)
    assert per[79] > per[19] >= 0 and per[79] > 0


def test_behaviours_that_cannot_be_branched_are_refused_by_name():
    with pytest.raises(ValueError, match="'own' is not flown"):
        floor_mse(not_controlled, "own", 2, flights=1, steps=80, branches=1)
    with pytest.raises(ValueError, match="'own_generator': a branch's row .* differs"):
        floor_mse(white_turns, "own_generator", 2, flights=1, steps=80, branches=1)
    with pytest.raises(ValueError, match="branches"):
        floor_mse(white_turns, "white", 2, flights=1, steps=80, branches=0)
    with pytest.raises(ValueError, match="row must be"):
        branch_futures(white_turns, "white", 2, 100, [0], 90, 20, 1, [0])
    with pytest.raises(ValueError, match="horizon"):
        branch_futures(white_turns, "white", 2, 100, [0], 10, 0, 1, [0])


def test_floor_rows_pair_the_floor_with_constant_turn_on_the_same_flights():
    rows = floor_rows(white_turns, "white", 3, (0.0, 1.0), CFG.uav.max_turn_rate_radps, flights=3, steps=160,
                      branches=3, info={"coupled": False})
    assert [r["noise_m"] for r in rows] == [0.0, 1.0]
    for r in rows:
        assert r["floor_m"]["80"] == rows[0]["floor_m"]["80"]  # the floor does not depend on the noise
        lo, hi = r["floor_ratio_ci95"]["80"]
        assert lo <= r["floor_ratio"]["80"] <= hi
        np.testing.assert_allclose(r["floor_ratio"]["80"], r["floor_m"]["80"] / r["reference_m"]["80"])
    assert rows[1]["reference_m"]["80"] > rows[0]["reference_m"]["80"]  # noise costs constant turn, not the floor


def test_the_script_writes_rows_that_render_and_checks_its_comparison(tmp_path):
    script = load_script("benchmarks/forecast_floor.py")
    out = tmp_path / "floor.json"
    args = ["--members", "drift", "--sizes", "2", "--flights", "2", "--branches", "2", "--noise-levels", "0,1",
            "--no-progress", "--json", str(out)]
    assert script.main(args) == 0
    payload = json.loads(out.read_text())
    assert [(r["member"], r["noise_m"]) for r in payload["rows"]] == [("drift", 0.0), ("drift", 1.0)]
    assert payload["skipped"] == {}
    own = tmp_path / "own.py"  # a behaviours file whose flights cannot be branched: skipped, named
    own.write_text("import numpy as np\nfrom types import SimpleNamespace\n"
                   "MEMBERS = {'still': SimpleNamespace(coupled=False, constant_turn_exact=False)}\n"
                   "def simulate_flight(member, L, steps, rng):\n"
                   "    return np.zeros((steps, L, 3)) + rng.uniform(0.0, 1.0, (1, L, 3))\n")
    assert script.main(["--behaviours", str(own), *args[2:-2], "--json", str(tmp_path / "own.json")]) == 0
    assert "cannot be branched" in json.loads((tmp_path / "own.json").read_text())["skipped"]["still"]
    table = script.table(payload["rows"])
    assert "| drift | uncoupled | 2 |" in table and "floor / CT 1 m" in table
    # a comparison file of other flights is refused by name, the floors still written
    other = {"meta": {"flights": 2}, "rows": [{"member": "drift", "num_uavs": 2, "noise_m": 0.0, "predictor": "constant_turn",
                                               "rmse_m": {"80": 1e3}, "ratio": {"80": 1.0}, "ratio_ci95": {"80": [1, 1]}}]}
    (tmp_path / "other.json").write_text(json.dumps(other))
    out.unlink()
    assert script.main([*args, "--compare", str(tmp_path / "other.json")]) == 1
    assert out.is_file()
    with pytest.raises(ValueError, match="scored 20 flights"):
        script.attach(payload["rows"], {**other, "meta": {"flights": 20}})
    # --refresh: new ratios beside the stored floors, nothing branched again, the old ratios gone
    stored = json.loads(out.read_text())

    def compare_file(name: str, ratio: float) -> str:
        rows = []
        for r in stored["rows"]:
            key = {"member": r["member"], "num_uavs": r["num_uavs"], "noise_m": r["noise_m"]}
            rows += [{**key, "predictor": "constant_turn", "rmse_m": {"80": r["reference_m"]["80"]}},
                     {**key, "predictor": "gkae", "ratio": {"80": ratio}, "ratio_ci95": {"80": [ratio - 0.1, ratio + 0.1]}}]
        (tmp_path / name).write_text(json.dumps({"meta": {"flights": 2}, "rows": rows}))
        return str(tmp_path / name)

    assert script.main(["--refresh", str(out), "--compare", compare_file("a.json", 0.5), "--no-progress"]) == 0
    first = json.loads(out.read_text())
    assert [r["compared"] for r in first["rows"]] == [{"gkae": {"ratio": 0.5, "ratio_ci95": [0.4, 0.6]}}] * 2
    assert [r["floor_m"] for r in first["rows"]] == [r["floor_m"] for r in stored["rows"]]
    assert script.main(["--refresh", str(out), "--compare", compare_file("b.json", 0.7), "--no-progress"]) == 0
    assert {r["compared"]["gkae"]["ratio"] for r in json.loads(out.read_text())["rows"]} == {0.7}
    before = out.read_bytes()
    assert script.main(["--refresh", str(out), "--compare", str(tmp_path / "other.json"), "--no-progress"]) == 1
    assert out.read_bytes() == before  # a refused comparison leaves the stored table as it was
    with pytest.raises(SystemExit):
        script.main(["--refresh", str(out)])  # nothing to compare with


@pytest.mark.parametrize("preset, fixed", [("hard", True), ("hard_flocking", True), ("patrol", False)])
def test_the_env_swarms_draw_after_their_start_only_on_patrol(preset, fixed):
    # docs/predictors.md: the flocking and circling presets' floor is zero by construction
    from covert_env.mobility import UAVSwarm

    config = make_config(preset)
    centre = np.full(2, config.area_m / 2.0)
    a, b = UAVSwarm(config, centre, np.random.default_rng(3)), UAVSwarm(config, centre, np.random.default_rng(3))
    b._batch._rngs = [np.random.default_rng(99)]  # a fresh stream from here on
    assert np.array_equal(a.rollout(2000), b.rollout(2000)) == fixed


def test_an_interrupted_run_resumes_from_its_partial_file_and_gives_the_same_rows(tmp_path, monkeypatch):
    script = load_script("benchmarks/forecast_floor.py")
    args = ["--members", "drift,transit", "--sizes", "2", "--flights", "2", "--branches", "2", "--noise-levels", "0",
            "--no-progress"]
    whole = tmp_path / "whole.json"
    assert script.main([*args, "--json", str(whole)]) == 0
    assert not (tmp_path / ".whole.json.partial").exists()  # removed once the file is written
    out = tmp_path / "floor.json"
    real, calls = script._one, []

    def interrupted(behaviours, member, L, a):
        calls.append(member)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(behaviours, member, L, a)

    monkeypatch.setattr(script, "_one", interrupted)
    with pytest.raises(KeyboardInterrupt):
        script.main([*args, "--json", str(out)])
    partial = tmp_path / ".floor.json.partial"
    assert partial.is_file() and not out.exists()
    assert list(json.loads(partial.read_text())["done"]) == ["family|drift|2"]
    calls.clear()
    assert script.main([*args, "--json", str(out)]) == 0
    assert calls == ["transit"]  # drift was not flown again
    assert json.loads(out.read_text())["rows"] == json.loads(whole.read_text())["rows"]
    assert not partial.exists()
    # other settings do not reuse a partial file
    script.Partial(script.parse([*args, "--json", str(out)])).add(("x", "drift", 2), ([], ""))
    fresh = script.Partial(script.parse([*args, "--branches", "3", "--json", str(out)]))
    assert fresh.done == {}


def test_a_preset_members_reference_is_bound_to_its_scenario_as_eval_family_binds_it():
    info = dict(family_members(["flocking"])["flocking"])
    wmax = info.pop("max_turn_rate_radps")
    assert info["scenario"] == "flocking"
    rows = floor_rows(family_fly, "flocking", 2, (0.0,), wmax, flights=2, steps=160, branches=1, info=info)
    scored = evaluate_behaviour({"constant_turn": lambda: predictors.get("constant_turn")}, family_fly, "flocking", 2,
                                (0.0,), wmax, flights=2, steps=160, info=info)
    assert rows[0]["reference_m"] == scored[0]["rmse_m"] and "scenario" not in rows[0]
