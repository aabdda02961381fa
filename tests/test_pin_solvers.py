"""The solvers pinned against independent answers: the MILP wrapper against dynamic
programming on knapsacks whose second best is within 5%, a node-limit stop reported as not
optimal, covert_first's margin radius by hand, its Pmax test at exactly Pmax and its
tie-break, and two_way's stated objective and max_partners rule against exhaustive search
on hand-made observations."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import baselines
from baselines.milp import Rows, solve
from covert_env import power_to_action
from covert_env.config import make_config
from covert_env.gym_env import CovertCommEnv


def make_obs(config, node_xy, uav, thr_dbm, age: float = 0.0) -> dict[str, np.ndarray]:
    """A central observation built by hand: link thresholds (N, N) dBm, nodes (N, 2) and UAVs
    (L, 3) m relative to the cluster centre; tau_i(C) and the gains derived as the env does."""
    C = config.ground.required_links
    thr = np.array(thr_dbm, dtype=float)
    np.fill_diagonal(thr, 60.0)
    req = np.sort(thr, axis=1)[:, C - 1]
    d2 = ((uav[:, None, :2] - node_xy[None]) ** 2).sum(-1) + uav[:, None, 2] ** 2
    need = np.minimum(10 ** ((req - 30) / 10) * (1 + 1e-5), config.ground.max_power_w)
    f32 = np.float32
    return {"required_power_dbm": req.astype(f32), "required_action": power_to_action(need, config).astype(f32),
            "link_threshold_dbm": thr.astype(f32), "node_xy": node_xy.astype(f32), "uav_forecast": uav.astype(f32),
            "uav_gain_db": np.clip(-10 * np.log10(d2), -200, 0).astype(f32),
            "forecast_age": np.array([age], f32), "last_rx_ratio_log10": np.array([-6.0], f32)}


def random_obs(seed: int, config, spread_m: float) -> dict[str, np.ndarray]:
    """Nodes in a 250 m square, UAVs within ``spread_m`` of the centre, symmetric thresholds."""
    rng = np.random.default_rng(seed)
    N, L = config.ground.num_nodes, config.uav.num_uavs
    xy = rng.uniform(-125, 125, (N, 2))
    uav = np.concatenate([rng.uniform(-spread_m, spread_m, (L, 2)), rng.uniform(100, 3000, (L, 1))], axis=1)
    t = np.triu(rng.uniform(-10, 19, (N, N)), 1)
    return make_obs(config, xy, uav, t + t.T)


# ------------------------------------------------------------------ the MILP wrapper (M18 M19 F50-F52)

def knapsack_dp(values: np.ndarray, weights: np.ndarray, capacity: int) -> float:
    """The 0/1 knapsack optimum by dynamic programming over integer capacities."""
    best = np.zeros(capacity + 1)
    for v, w in zip(values, weights):
        best[w:] = np.maximum(best[w:], best[: capacity + 1 - w] + v)
    return float(best[capacity])


def test_the_milp_is_solved_to_optimality_when_the_second_best_is_within_5_percent():
    rng = np.random.default_rng(0)
    near = 0
    for _ in range(10):
        w = rng.integers(20, 100, 30)
        v = w * rng.uniform(0.9, 1.1, 30)  # value ~ weight: many solutions within a few per cent
        cap = int(w.sum() * 0.5)
        best = knapsack_dp(v, w, cap)
        args = (-v, [(dict(enumerate(w.astype(float))), -np.inf, float(cap))], np.zeros(30), np.ones(30),
                np.ones(30, dtype=bool))
        loose = solve(*args, mip_rel_gap=0.05).x > 0.5
        near += 0.95 * best <= v[loose].sum() < best * (1 - 1e-9)  # a point within 5%, not optimal
        sol = solve(*args)
        chosen = sol.x > 0.5
        assert sol.optimal and w[chosen].sum() <= cap
        assert v[chosen].sum() == pytest.approx(best, rel=1e-12)
    assert near >= 5  # the instances tell an answer 5% from optimal from the optimum


def test_a_node_limit_stop_is_reported_as_not_optimal():
    rng = np.random.default_rng(2)
    n, m = 40, 5
    W = rng.integers(10, 100, (m, n)).astype(float)
    v = rng.integers(10, 100, n).astype(float)
    r, c = np.nonzero(np.ones((m, n)))
    rows = Rows(r, c, W.ravel(), np.full(m, -np.inf), W.sum(axis=1) * 0.4)
    stopped = solve(-v, rows, np.zeros(n), np.ones(n), np.ones(n, dtype=bool), node_limit=1)
    full = solve(-v, rows, np.zeros(n), np.ones(n), np.ones(n, dtype=bool), node_limit=None)
    assert full.optimal and stopped.x is not None
    assert stopped.optimal is False
    assert (W @ (stopped.x > 0.5) <= rows.hi + 1e-9).all()


def test_rows_blocks_are_stacked_in_order():
    a = Rows(np.array([0, 1]), np.array([0, 1]), np.array([1.0, 2.0]), np.zeros(2), np.ones(2))
    b = Rows(np.array([0, 0]), np.array([0, 1]), np.array([3.0, 4.0]), np.zeros(1), np.ones(1))
    both = Rows.concatenate([a, b, a])
    np.testing.assert_array_equal(both.row, [0, 1, 2, 2, 3, 4])
    np.testing.assert_array_equal(both.val, [1.0, 2.0, 3.0, 4.0, 1.0, 2.0])


# -------------------------------------------------------------------- covert_first (M13-M15 F42-F45)

@pytest.mark.parametrize("age", [0.0, 0.25, 0.9875])
def test_the_margin_radius_grows_with_the_forecast_age_by_hand(age):
    config = make_config("hard", sensing_interval=40, dt_s=0.05)
    ctrl = baselines.get("covert_first", config, margin_m=7.0, margin_rate_mps=3.5)
    r = ctrl.margin_radius_m({"forecast_age": np.array([age], np.float32)})
    assert r == pytest.approx(7.0 + 3.5 * (float(np.float32(age)) * 40) * 0.05, rel=1e-12)


def test_a_node_needing_exactly_pmax_is_kept():
    env = CovertCommEnv(preset="paper", predictor="oracle")
    obs, _ = env.reset(seed=0)
    probe = baselines.get("covert_first", env.config)
    need = probe.required_power_w(probe.check_observation(obs))
    k = int(np.argsort(need)[len(need) // 2])
    config = make_config("paper", max_power_w=float(need[k]), detection_threshold_w=1.0)  # nothing is detected
    obs, _ = CovertCommEnv(config=config, predictor="oracle").reset(seed=0)
    ctrl = baselines.get("covert_first", config)
    assert ctrl.required_power_w(ctrl.check_observation(obs))[k] == need[k] == ctrl.max_power_w
    power = ctrl.powers(ctrl.check_observation(obs))
    assert power[k] == need[k]  # sends exactly Pmax: kept
    assert ctrl.last_silenced == 0  # and nobody that fits Pmax was silenced
    assert (power[need > need[k]] == 0).all() and (power[need <= need[k]] > 0).all()


def covert_first_obs(loads: np.ndarray, config) -> dict[str, np.ndarray]:
    """One UAV 300 m above the centre; node n's required power set so that its load at the
    UAV (received / P_det) is ``loads[:, n]`` (one row per UAV)."""
    L, N = loads.shape
    rng = np.random.default_rng(1)
    xy = rng.uniform(-100, 100, (N, 2))
    uav = np.array([[0.0, 0.0, 300.0], [5000.0, 0.0, 300.0]])[:L]
    d2 = ((uav[:, None, :2] - xy[None]) ** 2).sum(-1) + uav[:, None, 2] ** 2
    need = loads[0] * config.detection.detection_threshold_w * d2[0] / (1 + 1e-3)  # the controller adds 1e-3
    thr = np.full((N, N), 30 + 10 * np.log10(need))[:, :] + np.arange(N)[None, :] * 1e-3
    obs = make_obs(config, xy, uav, np.where(np.eye(N, dtype=bool), 60.0, thr))
    obs["required_power_dbm"] = (30 + 10 * np.log10(need)).astype(np.float32)
    return obs


def test_covert_first_keeps_the_most_nodes_and_among_equal_sets_the_quietest():
    config = make_config("paper", num_nodes=6, required_links=1, num_uavs=1)
    loads = np.array([[0.2, 0.21, 0.45, 0.55, 0.58, 0.9]])
    obs = covert_first_obs(loads, config)
    ctrl = baselines.get("covert_first", config, margin_m=0.0, margin_rate_mps=0.0)
    o = ctrl.check_observation(obs)
    load = ctrl.worst_case_gain(o, 0.0) * ctrl.required_power_w(o) / ctrl.uav_limit_w
    np.testing.assert_allclose(load, loads, rtol=1e-4)
    best = None  # exhaustive: most nodes, then least load
    for s in itertools.product((0, 1), repeat=6):
        s = np.array(s, dtype=bool)
        if load[:, s].sum(axis=1).max() <= 1 - 1e-5:
            key = (-s.sum(), load[:, s].sum())
            best = min(best, (key, tuple(s))) if best else (key, tuple(s))
    on = ctrl.powers(o) > 0
    assert tuple(on) == best[1] == (True, True, True, False, False, False)
    assert ctrl.last_status == "reduced" and ctrl.last_silenced == 3


def test_per_node_covert_first_silences_a_node_any_uav_would_detect():
    config = make_config("paper", num_nodes=6, required_links=1, num_uavs=2, detector="per_node")
    ctrl = baselines.get("covert_first", config, margin_m=0.0, margin_rate_mps=0.0)
    o = ctrl.check_observation(covert_first_obs(np.array([[0.5, 0.5, 0.5, 0.5, 0.5, 2.0]] * 2), config))
    load = ctrl.worst_case_gain(o, 0.0) * ctrl.required_power_w(o) / ctrl.uav_limit_w
    assert (load[0] < 1).sum() == 5 and (load[1] < 1).all()  # node 5 too loud at UAV 0 only
    np.testing.assert_array_equal(ctrl.powers(o) > 0, [True] * 5 + [False])


# ------------------------------------------------------------------------- two_way (M16 M17 F46-F49)

def exhaustive_two_way(ctrl, obs, weight: float, allowed=None) -> tuple[np.ndarray, np.ndarray]:
    """Every per-node power from {0} and the node's thresholds to allowed partners: the feasible
    ones (each node with min(C, degree) two-way links) and their objectives
    ``max_l R_l / P_det + weight * sum P / Pmax`` (weight None: total power)."""
    o = ctrl.check_observation(obs)
    thr, pmax = ctrl.link_thresholds_w(o), ctrl.max_power_w
    ok = np.maximum(thr, thr.T) <= pmax
    if allowed is not None:
        ok &= allowed
    need = np.minimum(ctrl.required_links, ok.sum(axis=1))
    levels = [np.concatenate([[0.0], np.sort(row[ok[n]])]) for n, row in enumerate(thr)]
    grid = np.array(list(itertools.product(*levels)))
    reach = grid[:, :, None] >= thr[None]
    feasible = grid[((reach & reach.transpose(0, 2, 1) & ok[None]).sum(axis=2) >= need).all(axis=1)]
    if weight is None:
        return feasible, feasible.sum(axis=1)
    t = (feasible @ ctrl.air_gain(o).T).max(axis=1) / ctrl.detection_threshold_w
    return feasible, t + weight * feasible.sum(axis=1) / pmax


def objective_of(ctrl, obs, power, weight):
    o = ctrl.check_observation(obs)
    return (ctrl.air_gain(o) @ power).max() / ctrl.detection_threshold_w + weight * power.sum() / ctrl.max_power_w


@pytest.mark.parametrize("seed", [251, 1239])
def test_two_way_minimises_its_stated_objective(seed):
    """min t + 1e-4 sum(P) / Pmax: on these observations (UAVs near the nodes, a large P_det so
    that t and the power term are comparable) another weight picks another link set."""
    config = make_config("paper", num_nodes=5, required_links=2, num_uavs=2, detection_threshold_w=1e-3)
    obs = random_obs(seed, config, spread_m=200.0)
    ctrl = baselines.get("two_way", config)
    feasible, objective = exhaustive_two_way(ctrl, obs, 1e-4)
    _, other = exhaustive_two_way(ctrl, obs, 1e-3)
    assert objective[np.argmin(other)] > objective.min() * (1 + 1e-3)  # the instance tells the weights apart
    power = ctrl.powers(ctrl.check_observation(obs))
    assert objective_of(ctrl, obs, power, 1e-4) == pytest.approx(objective.min(), rel=1e-9)
    total = baselines.get("two_way", config, objective="total_power")
    _, sums = exhaustive_two_way(total, obs, None)
    assert total.powers(total.check_observation(obs)).sum() == pytest.approx(sums.min(), rel=1e-9)


@pytest.mark.parametrize("seed", [4, 5])
def test_max_partners_keeps_pairs_among_the_cheapest_of_either_end(seed):
    config = make_config("paper", num_nodes=6, required_links=2, num_uavs=2)
    obs = random_obs(seed, config, spread_m=300.0)
    ctrl = baselines.get("two_way", config, max_partners=3)
    thr = ctrl.link_thresholds_w(ctrl.check_observation(obs))
    rank = np.argsort(np.argsort(np.maximum(thr, thr.T), axis=1), axis=1)
    either, both = (rank < 3) | (rank.T < 3), (rank < 3) & (rank.T < 3)
    _, objective = exhaustive_two_way(ctrl, obs, 1e-4, either)
    _, narrow = exhaustive_two_way(ctrl, obs, 1e-4, both)
    assert len(narrow) == 0 or narrow.min() > objective.min() * (1 + 1e-4)  # the rule matters here
    power = ctrl.powers(ctrl.check_observation(obs))
    assert objective_of(ctrl, obs, power, 1e-4) == pytest.approx(objective.min(), rel=1e-9)


def test_two_way_links_need_both_directions_when_thresholds_differ():
    """Non-reciprocal thresholds (the controller does not assume reciprocity): a pair one end
    cannot reach within Pmax is no link, whatever the other end can do."""
    config = make_config("paper", num_nodes=6, required_links=2, num_uavs=1)
    obs = random_obs(3, config, spread_m=200.0)
    thr = obs["link_threshold_dbm"].astype(float)
    thr[0, 1:5] = 25.0  # node 0 reaches only node 5 within Pmax = 20 dBm; 1..4 can reach node 0
    obs = make_obs(config, obs["node_xy"].astype(float), obs["uav_forecast"].astype(float), thr)
    ctrl = baselines.get("two_way", config)
    power = ctrl.powers(ctrl.check_observation(obs))
    t = ctrl.link_thresholds_w(ctrl.check_observation(obs))
    reach = power[:, None] >= t
    two = (reach & reach.T).sum(axis=1)
    assert (power <= ctrl.max_power_w).all()
    assert two[0] == 1 and (two[1:] >= 2).all()  # node 0 has the one partner it can have
    assert ctrl.last_status == "over_pmax"
