"""The covert-connectivity tables of the docs (rendered by :mod:`tools.readme_tables`)."""

from __future__ import annotations

from typing import Any

_CONNECTIVITY = ("detection_rate", "connected_pairs", "largest_component", "sink_reach", "link_satisfaction")


def connectivity_table(payload: dict[str, Any]) -> str:
    """``covert-uav benchmark --suite connectivity --json``: per task, detection against connectivity, with intervals."""
    from tools.readme_tables import _ci, _g, _markdown

    out = []
    for summary in payload["tasks"]:
        task = summary["task"]
        rows = [r for r in payload["rows"] if r["task"] == task["name"] and r["role"] != "frontier"]
        out.append(f"**{task['name']}** ({task['preset']}; {task['episodes']} episodes x {task['steps']} steps, "
                   f"seeds {task['seed']}..{task['seed'] + task['episodes'] - 1}): {task['hard_because']}.\n")
        body = [[r["controller"], *(_ci(r, k, 2 if k == "detection_rate" else 1) for k in _CONNECTIVITY),
                 _g(r["mean_power_mw"]), f"{r['decision_ms_median']:.2f}"] for r in rows]
        out += [_markdown(["row", "steps detected %", "node pairs connected %", "largest component %",
                           "nodes reaching node 0 %", "node-steps at C links %", "mW", "ms/step"], body), ""]
    out.append("Cells: value [95% interval] over episodes (episode bootstrap); rows whose intervals overlap "
               "are ties. ms/step: median wall time of one decision on the machine of that run.")
    return "\n".join(out)


_MS = ("greedy_median_ms", "milp_median_ms", "milp_max_ms")


def connectivity_scale_table(payload: dict[str, Any]) -> str:
    """``benchmarks/covert_connectivity_scale.py --json``: decision CPU time at N = 25 and 100; the greedy's gap."""
    from tools.readme_tables import _markdown, _pct

    body = []
    for t in payload["timing"]:
        where = "hard_flocking" + (" + 8 UAVs at 100 m, 20 dB" if t["overrides"] else "")
        for label, r in t["rows"].items():
            body.append([str(t["num_nodes"]), where, label, f"{r['median_ms']:.1f}", f"{r['p90_ms']:.1f}",
                         f"{r['max_ms']:.0f}", _pct(r.get("value_over_bound")), _pct(r.get("proven_optimal"))])
    first = _markdown(["N", "scenario", "controller", "median ms", "p90 ms", "max ms", "value / bound",
                       "proven optimal"], body)
    gaps = [[str(g["num_nodes"]), str(g["instances"]), _pct(g["milp_proven"]), f"{100 * g['gap_mean_share_of_nodes']:.2f}%",
             str(g["gap_max_nodes"]), _pct(g["greedy_below_milp"]), *(f"{g[k]:.1f}" for k in _MS)] for g in payload["gap"]]
    second = _markdown(["N", "instances", "MILP proven", "mean gap (share of N)", "max gap (nodes)",
                        "greedy below MILP", "greedy median ms", "MILP median ms", "MILP max ms"], gaps)
    return (first + f"\n\nCPU time of one decision (oracle forecasts, no margin), load average "
            f"{payload['load_average_start']:.1f} at the start, {payload['load_average_end']:.1f} at the end.\n\n" + second
            + "\n\nThe greedy heuristic against the MILP (largest component, oracle, no margin) on hard_flocking "
              "with 8 UAVs at 100 m and a 20 dB target, where the covertness budget binds.")
