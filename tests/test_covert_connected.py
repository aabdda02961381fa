"""covert_connected: the MILP against exhaustive search, a chain and a star by hand,
covertness at the forecast for every plan, the reductions to covert_first and two_way,
determinism under CPU load; the sink metric."""

from __future__ import annotations

import itertools
import multiprocessing

import numpy as np
import pytest

import baselines
from baselines.base import OK, OVER_PMAX
from baselines.connectivity import LinkProblem, greedy
from baselines.covert_first import REDUCED
from covert_env import channel
from covert_env.config import make_config
from covert_env.gym_env import CovertCommEnv

CONNECTIVITY = ("largest_component", "connected_pairs", "sink_reach")
#: a small network where detection binds: eight UAVs low over it, a high SNR target
BINDING = dict(num_nodes=6, required_links=2, num_uavs=8, uav_altitude_m=50.0, target_snr_db=20.0, sink_nodes=(0,))


def observations(preset: str, seeds, steps: int, every: int, **overrides) -> tuple[list[dict], object]:
    env = CovertCommEnv(preset=preset, predictor="oracle", **overrides)
    silent = -np.ones(env.config.ground.num_nodes, dtype=np.float32)
    out = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        for t in range(steps):
            if t % every == 0:
                out.append({k: v.copy() for k, v in obs.items()})
            obs, *_ = env.step(silent)
    return out, env.config


@pytest.fixture(scope="module")
def small():
    """N = 6 observations, two thirds of them from a scenario where detection binds."""
    binding, config = observations("hard", (0, 1, 2), 48, 8, **BINDING)
    loose, loose_config = observations("paper", (0,), 48, 8, num_nodes=6, required_links=2, sink_nodes=(0,))
    return [(config, o) for o in binding] + [(loose_config, o) for o in loose]


def _grid(p: LinkProblem, objective: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every covert combination of power levels ({0} and each node's thresholds within its cap),
    with each plan's value and its count of nodes with C out-links."""
    levels = [np.concatenate([[0.0], np.unique(row[row <= p.cap[n]])]) for n, row in enumerate(p.thr)]
    grid = np.array(list(itertools.product(*levels)))
    if p.aggregate:  # under per_node the caps are the whole constraint
        received = grid @ p.load.T
        grid = grid[(received <= p.limit).all(axis=1) & (received.sum(axis=1) <= p.network_limit)]
    reach = grid[:, :, None] >= p.thr[None]
    adjacency = reach & reach.transpose(0, 2, 1)
    labels, sizes = channel.batch_component_sizes(adjacency)
    out_links = (reach.sum(axis=2) >= p.required_links).sum(axis=1)
    value = {
        "largest_component": sizes.max(axis=1),
        "connected_pairs": (sizes - 1).sum(axis=1) // 2,
        "sink_reach": (labels[:, :, None] == labels[:, None, list(p.sinks)]).any(axis=2).sum(axis=1),
        "two_way_links": (adjacency.sum(axis=2) >= p.required_links).sum(axis=1),
        "out_links": out_links,
    }[objective]
    return grid, value, out_links


def brute_force(p: LinkProblem, objective: str) -> tuple[int, float]:
    """The best value over every covert plan of :func:`_grid`, and the least total power among
    the plans that reach it."""
    grid, value, _ = _grid(p, objective)
    best = value.max()
    return int(best), float(grid[value == best].sum(axis=1).min())


def brute_force_lexicographic(p: LinkProblem, objective: str) -> tuple[int, int, float]:
    """The lexicographic optimum over the same plans: the best value, then the most nodes with C
    out-links among the plans of that value, then the least total power among those."""
    grid, value, links = _grid(p, objective)
    at = value == value.max()
    most = links[at].max()
    return int(value.max()), int(most), float(grid[at & (links == most)].sum(axis=1).min())


def plan(ctrl, obs) -> tuple[np.ndarray, LinkProblem]:
    o = ctrl.check_observation(obs)
    return ctrl.powers(o), ctrl.problem(o)


# --- exact answers -----------------------------------------------------------------------


@pytest.mark.parametrize("objective", [*CONNECTIVITY, "two_way_links", "out_links"])
def test_the_milp_matches_exhaustive_search_on_small_networks(small, objective):
    binding = limited = raised = 0
    for config, obs in small:
        ctrl = baselines.get("covert_connected", config, objective=objective, margin_m=0.0, margin_rate_mps=0.0,
                             exact_tie_break=True, then="power")
        power, p = plan(ctrl, obs)
        value, least_power = brute_force(p, objective)
        assert p.value(power, objective) == value == ctrl.last_value
        assert power.sum() == pytest.approx(least_power, rel=1e-9)
        assert p.covert(power) and ctrl.last_optimal
        binding += p.bound(objective) > value  # below the bound of the individually covert links
        limited += ctrl.last_status == REDUCED  # below what Pmax alone allows
        # the lexicographic plan: the same value, then the most nodes at C out-links, then the least power
        lex = baselines.get("covert_connected", config, objective=objective, margin_m=0.0, margin_rate_mps=0.0,
                            exact_tie_break=True)
        power_lex, _ = plan(lex, obs)
        value_lex, most, least_at_most = brute_force_lexicographic(p, objective)
        assert value_lex == value == p.value(power_lex, objective) == lex.last_value
        assert p.value(power_lex, "out_links") == most == lex.last_c_links
        assert power_lex.sum() == pytest.approx(least_at_most, rel=1e-9)
        assert p.covert(power_lex)
        raised += most > p.value(power, "out_links")  # the C-link stage changed the plan
    assert binding >= 2 and limited >= 5
    if objective != "out_links":
        assert raised >= 5


def test_the_default_milp_and_the_greedy_reach_the_exhaustive_value_or_below(small):
    for config, obs in small[::2]:
        for objective in CONNECTIVITY:
            ctrl = baselines.get("covert_connected", config, objective=objective, margin_m=0.0, margin_rate_mps=0.0)
            power, p = plan(ctrl, obs)
            value, most, _ = brute_force_lexicographic(p, objective)
            assert p.value(power, objective) == value and ctrl.last_optimal
            # the C-link stage from the connectivity plans: never more than the lexicographic optimum, and
            # never fewer than the connectivity plan alone (links are only added)
            alone = baselines.get("covert_connected", config, objective=objective, margin_m=0.0, margin_rate_mps=0.0,
                                  then="power")
            power_alone, _ = plan(alone, obs)
            assert p.value(power_alone, "out_links") <= ctrl.last_c_links <= most
            assert p.covert(power) and p.value(power_alone, objective) == value
            quick = greedy(p, objective, roots=6)
            assert p.covert(quick) and p.value(quick, objective) <= value


@pytest.mark.parametrize("then", ["links", "power"])
def test_the_milp_matches_exhaustive_search_at_seven_nodes(then):
    obs_list, config = observations("hard", (5,), 40, 10, **{**BINDING, "num_nodes": 7})
    for obs in obs_list:
        ctrl = baselines.get("covert_connected", config, margin_m=0.0, margin_rate_mps=0.0, exact_tie_break=True,
                             then=then)
        power, p = plan(ctrl, obs)
        if then == "power":
            value, least_power = brute_force(p, "largest_component")
        else:
            value, most, least_power = brute_force_lexicographic(p, "largest_component")
            assert p.value(power, "out_links") == most
        assert p.value(power, "largest_component") == value
        assert power.sum() == pytest.approx(least_power, rel=1e-9)


def by_hand(thr_edges: dict, load: list, limit: float, sinks=()) -> LinkProblem:
    N = len(load)
    thr = np.full((N, N), np.inf)
    for (i, j), t in thr_edges.items():
        thr[i, j] = thr[j, i] = t
    return LinkProblem(thr=thr, load=np.array([load], float), limit=limit, network_limit=np.inf,
                       cap=np.full(N, 10.0), aggregate=True, sinks=tuple(sinks), required_links=1)


def solve_exactly(p: LinkProblem, objective: str) -> np.ndarray:
    from baselines.connectivity_milp import solve_milp

    power, proven = solve_milp(p, objective, node_limit=None, deadline=None, exact_tie_break=True)
    assert proven
    return power


def test_a_chain_by_hand():
    # 0 -1W- 1 -2W- 2 -1.2W- 3; one UAV, load per W [0.1, 0.1, 0.15, 0.15], limit 0.61.
    # The whole chain [1, 2, 2, 1.2] loads 0.78; 0-1-2 at [1, 2, 2, 0] loads 0.6 (fits);
    # 1-2-3 at [0, 2, 2, 1.2] loads 0.68; the pairs 0-1 and 2-3 together load 0.56.
    p = by_hand({(0, 1): 1.0, (1, 2): 2.0, (2, 3): 1.2}, [0.1, 0.1, 0.15, 0.15], 0.61, sinks=(3,))
    for objective in ("largest_component", "connected_pairs"):  # 3 nodes (3 pairs) beat two pairs (2 pairs)
        assert solve_exactly(p, objective).tolist() == [1.0, 2.0, 2.0, 0.0]
        assert greedy(p, objective, roots=4).tolist() == [1.0, 2.0, 2.0, 0.0]
    # reaching node 3: 2-3 at [0, 0, 1.2, 1.2] (0.36); adding 1 costs 0.68
    assert solve_exactly(p, "sink_reach").tolist() == [0.0, 0.0, 1.2, 1.2]
    assert p.value(np.array([0.0, 0.0, 1.2, 1.2]), "sink_reach") == 2
    # with room for all: the whole chain at its thresholds
    roomy = by_hand({(0, 1): 1.0, (1, 2): 2.0, (2, 3): 1.2}, [0.1, 0.1, 0.15, 0.15], 1.0)
    assert solve_exactly(roomy, "largest_component").tolist() == [1.0, 2.0, 2.0, 1.2]


def test_a_star_by_hand():
    # centre 0 reaches leaf k at k W; loads per W: centre 0.05, leaves 0.1; limit 0.8.
    # Leaves 1..m cost 0.05 m (centre at m W) + 0.1 (1 + ... + m): m = 3 -> 0.75 fits, m = 4 -> 1.2.
    p = by_hand({(0, k): float(k) for k in range(1, 5)}, [0.05, 0.1, 0.1, 0.1, 0.1], 0.8, sinks=(4,))
    assert solve_exactly(p, "largest_component").tolist() == [3.0, 1.0, 2.0, 3.0, 0.0]
    assert p.value(np.array([3.0, 1.0, 2.0, 3.0, 0.0]), "connected_pairs") == 6
    assert greedy(p, "largest_component", roots=5).tolist() == [3.0, 1.0, 2.0, 3.0, 0.0]
    # the command post at leaf 4: the centre at 4 W with leaf 4 (0.6) and leaf 1 (0.7); leaf 2 would be 0.9
    assert solve_exactly(p, "sink_reach").tolist() == [4.0, 1.0, 0.0, 0.0, 4.0]
    assert p.bound("largest_component") == 5


def on_problem(p: LinkProblem, **options):
    """A controller that plans on the hand-made problem ``p`` whatever it observes."""
    ctrl = baselines.get("covert_connected", make_config("hard", num_nodes=p.num_nodes, required_links=p.required_links), **options)
    ctrl.problem = lambda obs: p
    return ctrl


def one_way(p: LinkProblem, edges: dict) -> LinkProblem:
    """``p`` with one-way out-links i -> j at the given thresholds (no link back)."""
    thr = p.thr.copy()
    for (i, j), t in edges.items():
        thr[i, j] = t
    return LinkProblem(thr=thr, load=p.load, limit=p.limit, network_limit=p.network_limit, cap=p.cap,
                       aggregate=p.aggregate, sinks=p.sinks, required_links=p.required_links)


def test_the_c_link_stage_by_hand_on_a_chain():
    # the chain 0 -1W- 1 -2W- 2 and node 3, which reaches node 2 one way at 0.5 W (node 2 cannot answer);
    # loads per W [0.1, 0.1, 0.15, 0.1], limit 0.66. The component 0-1-2 at [1, 2, 2, 0] loads 0.6; the
    # 0.06 left raises node 3 to its out-link (0.05): every node has C = 1 out-link.
    p = one_way(by_hand({(0, 1): 1.0, (1, 2): 2.0}, [0.1, 0.1, 0.15, 0.1], 0.66), {(3, 2): 0.5})
    # covert_first's plan [1, 1, 2, 0.5] (0.55) has every out-link but only the component 0-1
    assert p.value(np.array([1.0, 1.0, 2.0, 0.5]), "largest_component") == 2
    from baselines.connectivity_milp import solve_milp

    power, proven = solve_milp(p, "largest_component", at_least=3, then="links", node_limit=None, deadline=None,
                               exact_tie_break=True)
    assert proven and power.tolist() == [1.0, 2.0, 2.0, 0.5]
    for options in ({}, {"solver": "greedy"}, {"exact_tie_break": True}):
        ctrl = on_problem(p, **options)
        assert ctrl.powers({}).tolist() == [1.0, 2.0, 2.0, 0.5]
        assert (ctrl.last_value, ctrl.last_c_links) == (3, 4)
    ctrl = on_problem(p, then="power")
    assert ctrl.powers({}).tolist() == [1.0, 2.0, 2.0, 0.0] and ctrl.last_c_links == 3


def test_the_c_link_stage_can_need_other_links_than_the_least_power_ones():
    # pairs 0-1 at 1 W (loads 0.3 per W each: 0.6) and 2-3 at 1.5 W (0.1 per W: 0.3); node 4 reaches
    # node 0 one way at 0.9 W (0.33 per W: 0.297); limit 0.65: one pair only, the largest component is 2.
    # Least power: 0-1 [1, 1, 0, 0, 0], and nothing else fits. The most out-links: 2-3 and node 4 (0.597,
    # 3 nodes, 3.9 W; 2-3 and node 0 is 0.6 and 4 W), which is also covert_first's plan.
    p = one_way(by_hand({(0, 1): 1.0, (2, 3): 1.5}, [0.3, 0.3, 0.1, 0.1, 0.33], 0.65), {(4, 0): 0.9})
    assert solve_exactly(p, "largest_component").tolist() == [1.0, 1.0, 0.0, 0.0, 0.0]
    assert on_problem(p, then="power", exact_tie_break=True).powers({}).tolist() == [1.0, 1.0, 0.0, 0.0, 0.0]
    for options in ({}, {"solver": "greedy"}, {"exact_tie_break": True}):
        ctrl = on_problem(p, **options)
        assert ctrl.powers({}).tolist() == [0.0, 0.0, 1.5, 1.5, 0.9]
        assert (ctrl.last_value, ctrl.last_c_links, ctrl.last_solver) == (2, 3, "covert_first")


# --- covertness --------------------------------------------------------------------------


def brute_force_worst_gain(obs, margin_m: float) -> np.ndarray:
    """Gain (L, N) from each node to the closest point within margin_m (horizontal) of each forecast UAV."""
    uav = np.asarray(obs["uav_forecast"], float)
    nodes = np.asarray(obs["node_xy"], float)
    d = np.linalg.norm(uav[:, None, :2] - nodes[None], axis=-1)
    return 1.0 / (np.maximum(d - margin_m, 0.0) ** 2 + uav[:, 2:3] ** 2)


@pytest.mark.parametrize("options", [
    dict(margin_m=0.0, margin_rate_mps=0.0),
    dict(margin_m=30.0, margin_rate_mps=5.0, margin_db=1.0),
    dict(objective="connected_pairs", solver="greedy"),
    dict(objective="sink_reach"),
    dict(radii=np.array([5.0, 15.0, 40.0]), margin_scale=1.5, then="power"),  # a calibrated table's radii
])
def test_every_returned_plan_is_covert_at_the_forecast(options):
    env = CovertCommEnv(preset="hard_flocking", predictor="constant_turn", num_nodes=12, sink_nodes=(3,),
                        num_uavs=8, uav_altitude_m=60.0, target_snr_db=20.0)
    ctrl = baselines.get("covert_connected", env.config, **options)
    p_det = env.config.detection.detection_threshold_w
    limit = p_det * 10 ** (-options.get("margin_db", 0.0) / 10)
    obs, _ = env.reset(seed=2)
    statuses = set()
    for _ in range(60):
        action, _ = ctrl.predict(obs)
        o = ctrl.check_observation(obs)
        radius = ctrl.margin.radius_m(o)
        gain = brute_force_worst_gain(obs, radius)
        obs, _, _, _, info = env.step(action)
        assert (gain @ info["tx_power"] <= limit * (1 + 1e-6)).all()
        statuses.add(ctrl.last_status)
    assert statuses <= {OK, REDUCED, OVER_PMAX} and REDUCED in statuses


def test_with_the_oracle_it_is_never_detected_and_keeps_the_network_whole():
    env = CovertCommEnv(preset="hard_flocking", predictor="oracle")
    ctrl = baselines.get("covert_connected", env.config, margin_m=0.0, margin_rate_mps=0.0)
    obs, _ = env.reset(seed=1)
    largest = []
    for _ in range(90):
        obs, _, _, _, info = env.step(ctrl.predict(obs)[0])
        assert not info["detected"]
        largest.append(info["largest_component"])
    assert np.mean(largest) >= 0.9


@pytest.mark.parametrize("overrides, covertness", [({"detector": "per_node"}, "per_uav"),
                                                    ({"detector": "radiometer"}, "network")])
def test_the_other_detectors_and_the_network_row_are_held(overrides, covertness):
    obs_list, config = observations("hard", (0, 1), 48, 8, **{**BINDING, **overrides})
    for obs in obs_list:
        ctrl = baselines.get("covert_connected", config, margin_m=0.0, margin_rate_mps=0.0, covertness=covertness,
                             exact_tie_break=True)
        power, p = plan(ctrl, obs)
        assert not ctrl.forecast_detected(ctrl.check_observation(obs), power)
        value, most, least_power = brute_force_lexicographic(p, "largest_component")
        assert p.value(power, "largest_component") == value and p.value(power, "out_links") == most
        assert power.sum() == pytest.approx(least_power, rel=1e-9)


# --- the reductions ---------------------------------------------------------------------


def test_with_out_links_it_is_covert_first():
    obs_list, config = observations("hard", (0, 1), 120, 12)
    silenced = 0
    for obs in obs_list:
        first = baselines.get("covert_first", config, margin_m=20.0, margin_rate_mps=0.0)
        ends = baselines.get("covert_connected", config, objective="out_links", margin_m=20.0, margin_rate_mps=0.0)
        a, (b, _) = first.powers(first.check_observation(obs)), plan(ends, obs)
        assert np.count_nonzero(a) == np.count_nonzero(b) == ends.last_value
        need = first.required_power_w(first.check_observation(obs))
        assert np.allclose(b[b > 0], need[b > 0], rtol=1e-6)  # each node at tau_n(C) or silent
        silenced += first.last_silenced > 0
    assert silenced >= 3


def test_with_slack_covertness_two_way_links_is_two_way_at_least_total_power(small):
    checked = 0
    for config, obs in small[::2]:
        loose = config.replace(detection_threshold_w=1.0)  # no UAV can detect anything
        two_way = baselines.get("two_way", loose, objective="total_power")
        ends = baselines.get("covert_connected", loose, objective="two_way_links", exact_tie_break=True)
        a, (b, p) = two_way.powers(two_way.check_observation(obs)), plan(ends, obs)
        if two_way.last_status != OK:
            continue
        assert ends.last_value == loose.ground.num_nodes
        assert b.sum() == pytest.approx(a.sum(), rel=1e-9)
        checked += 1
    assert checked >= 5


def test_with_slack_covertness_it_is_the_least_power_connected_network(small):
    for config, obs in small[::3]:
        loose = config.replace(detection_threshold_w=1.0)
        ctrl = baselines.get("covert_connected", loose, exact_tie_break=True, then="power")
        power, p = plan(ctrl, obs)
        assert ctrl.last_status == OK and p.value(power, "largest_component") == loose.ground.num_nodes
        assert power.sum() == pytest.approx(brute_force(p, "largest_component")[1], rel=1e-9)
        # then the C-link stage: every node at C out-links as well, each at the least power that does both
        links = baselines.get("covert_connected", loose, exact_tie_break=True)
        both, _ = plan(links, obs)
        fits = p.c_link_power() <= p.cap
        assert p.value(both, "largest_component") == loose.ground.num_nodes
        assert links.last_c_links == fits.sum() and (both[fits] >= p.c_link_power()[fits]).all()
        assert both.sum() == pytest.approx(brute_force_lexicographic(p, "largest_component")[2], rel=1e-9)


# --- determinism ----------------------------------------------------------------------------


def _burn(stop) -> None:
    x = 0
    while not stop.is_set():
        x += 1


def test_answers_are_the_same_under_cpu_load():
    obs_list, config = observations("hard_flocking", (0,), 240, 20, num_nodes=16, num_uavs=8, uav_altitude_m=100.0,
                                    target_snr_db=20.0)
    ctrl = baselines.get("covert_connected", config, margin_m=0.0, margin_rate_mps=0.0, node_limit=200)
    idle, past_heuristic = [], 0
    for o in obs_list:
        idle.append(ctrl.predict(o)[0])
        past_heuristic += ctrl.last_value < ctrl.last_bound  # the MILP was asked for a better plan
    stop = multiprocessing.Event()
    burners = [multiprocessing.Process(target=_burn, args=(stop,), daemon=True) for _ in range(2)]
    for b in burners:
        b.start()
    try:
        loaded = [ctrl.predict(o)[0] for o in obs_list]
    finally:
        stop.set()
        for b in burners:
            b.join(timeout=5)
    assert all(np.array_equal(a, b) for a, b in zip(idle, loaded))
    assert past_heuristic >= 1


# --- options ------------------------------------------------------------------------------


def test_options_are_checked_by_name():
    config = make_config("hard")
    with pytest.raises(ValueError, match="objective must be one of"):
        baselines.get("covert_connected", config, objective="diameter")
    with pytest.raises(ValueError, match="sink_nodes"):
        baselines.get("covert_connected", config, objective="sink_reach")
    with pytest.raises(ValueError, match="solver='greedy'"):
        baselines.get("covert_connected", config, objective="out_links", solver="greedy")
    with pytest.raises(ValueError, match="exact_tie_break"):
        baselines.get("covert_connected", config, solver="greedy", exact_tie_break=True)
    with pytest.raises(ValueError, match="greedy_roots"):
        baselines.get("covert_connected", config, greedy_roots=0)


# --- the sink metric ----------------------------------------------------------------------


def test_sink_reach_by_hand():
    a = np.zeros((1, 5, 5), dtype=bool)
    for i, j in [(0, 1), (1, 2), (3, 4)]:  # a chain 0-1-2 and a pair 3-4
        a[0, i, j] = a[0, j, i] = True
    largest = channel.connectivity_metrics(a)[1]
    assert channel.sink_reach(a, (2,), largest).tolist() == [0.6]
    assert channel.sink_reach(a, (4,), largest).tolist() == [0.4]
    assert channel.sink_reach(a, (0, 3), largest).tolist() == [1.0]
    assert channel.sink_reach(a, (), largest).tolist() == [0.6]  # none named: the largest component


def test_sink_reach_in_the_info_contract():
    env = CovertCommEnv(preset="paper", predictor="oracle", sink_nodes=(0, 7))
    env.reset(seed=0)
    *_, info = env.step(np.ones(25, dtype=np.float32))  # everyone at Pmax: one component
    assert info["sink_reach"] == 1.0
    *_, info = env.step(-np.ones(25, dtype=np.float32))  # silence: each node alone
    assert info["sink_reach"] == pytest.approx(2 / 25)
    plain = CovertCommEnv(preset="paper", predictor="oracle")
    plain.reset(seed=0)
    for _ in range(3):
        *_, info = plain.step(plain.action_space.sample())
        assert info["sink_reach"] == info["largest_component"]


@pytest.mark.parametrize("value, match", [((25,), "names a node outside"), ((1, 1), "distinct"),
                                           (3, "tuple of distinct indices"), ((True,), r"sink_nodes\[0\]")])
def test_sink_nodes_are_checked_by_name(value, match):
    with pytest.raises(ValueError, match=match):
        make_config("paper", sink_nodes=value)
    assert make_config("paper", sink_nodes=[3, 1]).ground.sink_nodes == (3, 1)
