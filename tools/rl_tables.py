"""The RL tables of docs/rl.md (eval-rl, the shipped policies' results), rendered by
:mod:`tools.readme_tables` (registry entries ``eval_rl``, ``rl_results``)."""

from __future__ import annotations

from typing import Any


def rl_results_table(payload: dict[str, Any]) -> str:
    """``python benchmarks/rl_results.py --json``: every shipped policy against ``covert_first`` and
    ``per_node`` on its preset, with 95% episode-bootstrap intervals and paired differences."""
    from tools.readme_tables import _markdown

    pp = lambda x: f"{100 * x:.1f}"
    ci = lambda lo_hi: f"[{pp(lo_hi[0])}, {pp(lo_hi[1])}]"
    body = []
    for r in payload["rows"]:
        budget = ""
        if r.get("train_env_steps"):
            cpu = r.get("train_cpu_s")
            budget = f"{r['train_env_steps']:,}, " + (f"{cpu:.0f} CPU s" if cpu else f"{r['train_wall_s']:.0f} wall s")
        body.append([r["preset"], r["controller"], r["predictor"],
                     f"{pp(r['detection_rate'])} {ci(r['detection_rate_ci'])}",
                     f"{pp(r['detection_rate_vs_cf'])} {ci(r['detection_rate_vs_cf_ci'])}",
                     f"{pp(r['link_satisfaction'])} {ci(r['link_satisfaction_ci'])}",
                     f"{pp(r['link_satisfaction_vs_cf'])} {ci(r['link_satisfaction_vs_cf_ci'])}",
                     f"{r['mean_power_mw']:.3f}", f"{r['decision_ms_median']:.2f}", budget])
    seeds = payload["seeds"]
    note = (f"Env seeds {seeds[0]}..{seeds[-1]} ({len(seeds)} episodes), {payload['steps']} steps each; pooled over "
            "steps [95% episode-bootstrap interval]; vs cf: the paired difference to covert_first with GKAE on the "
            "same resampled episodes, percentage points; links: node-steps with at least C out-links.")
    header = ["preset", "controller", "predictor", "detected %", "vs cf", "links %", "vs cf", "power mW",
              "decision ms", "trained (env steps, time)"]
    return _markdown(header, body) + "\n\n" + note


def eval_rl_table(payload: dict[str, Any]) -> str:
    """``covert-uav eval-rl --json``: the policy and the references on the same seeds."""
    from tools.readme_tables import _g, _markdown, _pct

    body = [[name, f"{r['mean_reward']:.4f}", _pct(r["detection_rate"]), f"{r['link_satisfaction']:.4f}",
             _pct(r["connected_fraction"]), _g(r["rx_ratio_max"]), _g(r["mean_power_mw"])]
            for name, r in payload["results"].items()]
    seeds = payload["seeds"]
    note = (f"preset {payload['preset']}, {payload['predictor']} forecasts, seeds {seeds[0]}..{seeds[-1]}, "
            f"{payload['steps']} steps each.")
    header = ["controller", "mean reward", "detected", "link satisfaction", "connected", "rx max", "power (mW)"]
    return _markdown(header, body) + "\n\n" + note

