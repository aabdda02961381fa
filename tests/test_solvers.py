"""The MILP wrapper: node budgets, wall-clock budgets, and repeatable answers."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import pytest

import baselines
from baselines.milp import solve


def knapsack():
    """max 5a + 4b + 3c s.t. 2a + 3b + c <= 5, binary. By hand: a + b weighs 5 and
    is worth 9, a + c 8, b + c 7, all three weigh 6: the answer is a = b = 1."""
    cost = -np.array([5.0, 4.0, 3.0])
    rows = [({0: 2.0, 1: 3.0, 2: 1.0}, -np.inf, 5.0)]
    return cost, rows, np.zeros(3), np.ones(3), np.ones(3, dtype=bool)


def test_knapsack_known_answer_in_process_and_in_a_forked_solve():
    in_process = solve(*knapsack())
    forked = solve(*knapsack(), deadline=time.perf_counter() + 30.0)
    assert in_process.optimal and forked.optimal
    np.testing.assert_array_equal(np.round(in_process.x), [1.0, 1.0, 0.0])
    np.testing.assert_array_equal(forked.x, in_process.x)


def test_a_spent_wall_clock_budget_gives_no_solution_and_says_so():
    sol = solve(*knapsack(), deadline=time.perf_counter() - 1.0)
    assert sol.x is None and not sol.optimal and "wall-clock" in sol.message


@pytest.mark.parametrize("name", ["two_way", "covert_first"])
@pytest.mark.parametrize(
    "option, value, message",
    [
        ("node_limit", 0, "node_limit must be at least 1, got 0"),
        ("node_limit", 2.5, "node_limit must be an integer, got 2.5"),
        ("time_limit_s", 0.0, "time_limit_s must be > 0.0 s, got 0.0"),
        ("time_limit_s", float("nan"), "time_limit_s must be finite, got nan"),
        ("time_limit_s", "1", "time_limit_s must be a finite real number, got '1'"),
    ],
)
def test_solver_limits_are_checked(name, option, value, message):
    with pytest.raises(ValueError, match=message):
        baselines.get(name, "hard", **{option: value})


def episode_actions(name: str, steps: int, **options) -> list[bytes]:
    env = gym.make("covert_env:CovertComm-v0", preset="hard", predictor="constant_velocity")
    ctrl = baselines.get(name, env.unwrapped.config, **options)
    obs, _ = env.reset(seed=3)
    actions = []
    for _ in range(steps):
        action, _ = ctrl.predict(obs)
        actions.append(action.tobytes())
        obs, *_ = env.step(action)
    return actions


@pytest.mark.parametrize("name", ["two_way", "covert_first"])
def test_default_limits_repeat_bit_for_bit(name):
    """Node budgets do not look at the clock: two runs of a seeded episode agree
    (benchmarks/solver_repeatability.py checks the same under load)."""
    assert episode_actions(name, 30) == episode_actions(name, 30)


def test_without_time_to_solve_two_way_still_gives_every_node_c_links():
    """A budget spent before the solve starts: two_way falls back to each node's
    C cheapest two-way partners, so every node still gets its C links."""
    env = gym.make("covert_env:CovertComm-v0", preset="hard", predictor="constant_velocity", fading="none")
    config = env.unwrapped.config
    ctrl = baselines.get("two_way", config, time_limit_s=1e-6)
    obs, _ = env.reset(seed=0)
    action, _ = ctrl.predict(obs)
    _, _, _, _, info = env.step(action)
    assert ctrl.last_optimal is False
    assert ctrl.last_status in ("ok", "detected_at_forecast", "over_pmax")
    if ctrl.last_status != "over_pmax":
        assert info["link_satisfaction"] == 1.0


def test_a_solver_error_in_the_forked_process_is_raised_in_the_caller():
    cost, rows, lower, upper, integer = knapsack()
    with pytest.raises(ValueError, match="integrality") as forked:  # checked by milp itself, in the child
        solve(cost, rows, lower, upper, integer[:2], deadline=time.perf_counter() + 30.0)
    with pytest.raises(ValueError, match="integrality") as in_process:
        solve(cost, rows, lower, upper, integer[:2])
    assert str(forked.value) == str(in_process.value)


def test_a_solve_silences_standard_output_at_the_descriptor_and_restores_it():
    """HiGHS's stray debug line goes to descriptor 1 from C: the block silences C and Python writes
    to it, and what is written after the block (and before it) still arrives."""
    import subprocess
    import sys

    code = (
        "import ctypes, os, sys\n"
        "from baselines import milp\n"
        "print('before', flush=False)\n"
        "with milp.quiet_stdout():\n"
        "    os.write(1, b'hidden fd\\n'); print('hidden print'); ctypes.CDLL(None).printf(b'hidden C\\n')\n"
        "print('after')\n"
        "milp.QUIET = False\n"
        "with milp.quiet_stdout():\n"
        "    print('shown when not quiet')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.splitlines() == ["before", "after", "shown when not quiet"]
