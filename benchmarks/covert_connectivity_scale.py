"""covert_connected at scale: decision time at N = 25 and N = 100, and the heuristics' optimality
gaps against the MILPs on small networks where detection binds.

Decision time is CPU time (``time.process_time``) of one ``predict``, median over the steps of
one episode per seed, with covert_first's on the same observations as the reference measured
in the same run; the load average is recorded. Rows: the default (``then="links"``: the
connectivity objective, then the most nodes at C out-links, then least power), the greedy
solver, and ``then="power"`` (round 1's plan: the connectivity objective, then least power).
The gaps are measured on networks small enough for the MILPs to finish (eight UAVs at 100 m,
a 20 dB target: the covertness budget binds): the connectivity value, ``(MILP - greedy) / N``
per step and how often the greedy is below the MILP; and the C-link stage, the default's nodes
at C out-links against the lexicographic MILP's (``solve_milp(then="links")`` at the default's
connectivity value). At every size, ``value / bound`` compares a plan with the upper bound
(every individually covert link at once), a certificate that needs no MILP.

    python benchmarks/covert_connectivity_scale.py --json docs/results/covert_connectivity_scale.json
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

import baselines
from baselines.connectivity import greedy
from baselines.connectivity_milp import solve_milp
from covert_env.gym_env import CovertCommEnv

BINDING = {"num_uavs": 8, "uav_altitude_m": 100.0, "target_snr_db": 20.0}


def observations(preset: str, nodes: int, seeds: list[int], steps: int, **overrides) -> tuple[list[dict], object]:
    """Observations along episodes driven by covert_connected itself (oracle forecasts)."""
    env = CovertCommEnv(preset=preset, predictor="oracle", num_nodes=nodes, **overrides)
    ctrl = baselines.get("covert_connected", env.config, margin_m=0.0, margin_rate_mps=0.0, solver="greedy")
    out = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        for _ in range(steps):
            out.append({k: v.copy() for k, v in obs.items()})
            obs, *_ = env.step(ctrl.predict(obs)[0])
    return out, env.config


ROWS = (("covert_connected (milp)", "covert_connected", {}),
        ("covert_connected (greedy)", "covert_connected", {"solver": "greedy"}),
        ("covert_connected (then=power)", "covert_connected", {"then": "power"}),
        ("covert_first (reference)", "covert_first", {}))


def timing(preset: str, nodes: int, seeds: list[int], steps: int, **overrides) -> dict:
    obs_list, config = observations(preset, nodes, seeds, steps, **overrides)
    rows = {}
    for label, name, options in ROWS:
        ctrl = baselines.get(name, config, margin_m=0.0, margin_rate_mps=0.0, **options)
        seconds, ratio, proven, c_links = [], [], [], []
        for obs in obs_list:
            t0 = time.process_time()
            ctrl.predict(obs)
            seconds.append(time.process_time() - t0)
            if name == "covert_connected":
                ratio.append(ctrl.last_value / ctrl.last_bound)
                proven.append(ctrl.last_optimal)
                c_links.append(ctrl.last_c_links / nodes)
        s = 1e3 * np.asarray(seconds)
        rows[label] = {"median_ms": float(np.median(s)), "p90_ms": float(np.percentile(s, 90)), "max_ms": float(s.max()),
                       **({"value_over_bound": float(np.mean(ratio)), "proven_optimal": float(np.mean(proven)),
                           "c_link_share": float(np.mean(c_links))} if ratio else {})}
        print(f"N={nodes} {preset} {overrides or ''} {label}: {rows[label]}", flush=True)
    return {"preset": preset, "num_nodes": nodes, "overrides": overrides, "steps": len(obs_list), "rows": rows}


def gap(nodes: int, seeds: list[int], steps: int, every: int, node_limit: int) -> dict:
    obs_list, config = observations("hard_flocking", nodes, seeds, steps, **BINDING)
    ctrl = baselines.get("covert_connected", config, margin_m=0.0, margin_rate_mps=0.0)
    rows = []
    for obs in obs_list[::every]:
        o = ctrl.check_observation(obs)
        p = ctrl.problem(o)
        t0 = time.process_time()
        plan = greedy(p, "largest_component", ctrl.greedy_roots)
        t_greedy = time.process_time() - t0
        g = p.value(plan, "largest_component")
        t0 = time.process_time()
        milp, proven = solve_milp(p, "largest_component", node_limit=node_limit, deadline=None)
        t_milp = time.process_time() - t0
        m = p.value(milp, "largest_component") if milp is not None else g
        ctrl.powers(o)  # the default plan: its C-link count against the lexicographic MILP's at its value
        t0 = time.process_time()
        lex, lex_proven = solve_milp(p, "largest_component", at_least=ctrl.last_value, then="links",
                                     node_limit=node_limit, deadline=None)
        t_lex = time.process_time() - t0
        best_c = max(p.value(lex, "out_links") if lex is not None else 0, ctrl.last_c_links)
        rows.append((g, max(m, g), p.bound("largest_component"), proven, t_greedy, t_milp,
                     ctrl.last_c_links, best_c, lex_proven, t_lex))
    r = np.array(rows, dtype=float)
    out = {"num_nodes": nodes, "overrides": BINDING, "instances": len(r), "node_limit": node_limit,
           "milp_proven": float(r[:, 3].mean()),
           "gap_mean_share_of_nodes": float(((r[:, 1] - r[:, 0]) / nodes).mean()),
           "gap_max_nodes": int((r[:, 1] - r[:, 0]).max()),
           "greedy_below_milp": float((r[:, 0] < r[:, 1]).mean()),
           "milp_below_bound": float((r[:, 1] < r[:, 2]).mean()),
           "greedy_median_ms": 1e3 * float(np.median(r[:, 4])), "milp_median_ms": 1e3 * float(np.median(r[:, 5])),
           "milp_max_ms": 1e3 * float(r[:, 5].max()),
           "c_link_share": float((r[:, 6] / nodes).mean()), "lex_c_link_share": float((r[:, 7] / nodes).mean()),
           "c_gap_mean_share_of_nodes": float(((r[:, 7] - r[:, 6]) / nodes).mean()),
           "c_gap_max_nodes": int((r[:, 7] - r[:, 6]).max()), "c_below_lex": float((r[:, 6] < r[:, 7]).mean()),
           "lex_proven": float(r[:, 8].mean()), "lex_median_ms": 1e3 * float(np.median(r[:, 9]))}
    print(f"gap N={nodes}: {out}", flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", default=None, help="write the results here")
    parser.add_argument("--quick", action="store_true", help="a few steps only")
    args = parser.parse_args()
    steps = 30 if args.quick else 200
    load = os.getloadavg()[0]
    result = {"load_average_start": load, "timing": [], "gap": []}
    result["timing"].append(timing("hard_flocking", 25, [0, 1], steps))
    result["timing"].append(timing("hard_flocking", 25, [0, 1], steps, **BINDING))
    result["timing"].append(timing("hard_flocking", 100, [0], steps // 4))
    result["timing"].append(timing("hard_flocking", 100, [0], steps // 4, **BINDING))
    for nodes, every in ((8, 5), (12, 5), (16, 8), (25, 10)):
        result["gap"].append(gap(nodes, [0, 1], steps, every, node_limit=2000))
    result["load_average_end"] = os.getloadavg()[0]
    if args.json:
        path = Path(args.json)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(result, indent=1))
        tmp.replace(path)


if __name__ == "__main__":
    main()
