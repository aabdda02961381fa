"""Renderers of the forecasting results for :mod:`tools.readme_tables`: predictor speed, the sensed per-member
tables (``covert-uav eval-family --noise-levels``) and the control outcome per forecaster
(``benchmarks/forecast_control.py``)."""

from __future__ import annotations

from typing import Any


def _markdown(header: list[str], rows: list[list[str]]) -> str:
    from tools.table_format import _markdown as markdown

    return markdown(header, rows)


def _kind(r: dict[str, Any]) -> str:
    if r.get("constant_turn_exact"):
        return "exact"
    if r.get("drift"):
        return "drifting"
    return "coupled" if r.get("coupled") else "uncoupled"


def family_sensed_table(payload: dict[str, Any], noise_m: float, horizon: str = "80") -> str:
    """``covert-uav eval-family --noise-levels ...``: per member and swarm size at one noise level,
    constant turn's RMSE and each learned forecaster's ratio to it, [paired 95% interval]."""
    meta = payload["meta"]
    rows = [r for r in payload["rows"] if abs(r["noise_m"] - noise_m) < 1e-9]
    names = list(dict.fromkeys(r["predictor"] for r in rows))
    by = {(r["member"], r["num_uavs"], r["predictor"]): r for r in rows}
    body = []
    for member, L in dict.fromkeys((r["member"], r["num_uavs"]) for r in rows):
        ref = by[(member, L, "constant_turn")]
        lo, hi = ref["ci95_m"][horizon]
        line = [member, _kind(ref), str(L), f"{ref['rmse_m'][horizon]:.1f} [{lo:.1f}, {hi:.1f}]"]
        for n in names[1:]:
            r = by.get((member, L, n))
            ratio, ci = (None, None) if r is None else (r["ratio"][horizon], r["ratio_ci95"][horizon])
            line.append("-" if ratio is None else f"{ratio:.3f}" + (f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else ""))
        body.append(line)
    dropout = f", each UAV missed at {meta['dropout']:g} of the instants" if meta.get("dropout") else ""
    note = (f"Sensing noise {noise_m:g} m{dropout}. RMSE (m, 3-D) at {horizon} steps of constant turn through its tracker "
            f"[95% bootstrap over {meta['flights']} flights per row], and each forecaster's RMSE over it "
            f"[paired 95% interval]: below 1 is better. Every sensing instant (every {meta['sensing_interval']} steps "
            f"of {meta['steps']}-step flights) through reset/sense; kind: UAVs steer each other (coupled), or not, "
            f"turn rates drift, or constant turn is the true model (exact).")
    return _markdown(["member", "kind", "L", "constant_turn (m)", *names[1:]], body) + "\n\n" + note


def forecast_floor_table(payload: dict[str, Any], horizon: str = "80") -> str:
    """``python benchmarks/forecast_floor.py --json``: per member and swarm size, the floor's RMSE at
    ``horizon`` steps, and per noise level constant turn's RMSE, the floor's ratio to it [paired 95%
    interval] and, from a ``--compare`` file, the GKAE's ratio (clean model at 0 m, tracked above)."""
    rows = payload["rows"]
    levels = list(dict.fromkeys(r["noise_m"] for r in rows))
    by = {(r["member"], r["num_uavs"], r["noise_m"]): r for r in rows}
    compared = any("compared" in r for r in rows)
    header = ["member", "kind", "L", "floor (m)"]
    for level in levels:
        header += [f"CT {level:g} m (m)", f"floor / CT {level:g} m"] + ([f"GKAE / CT {level:g} m"] if compared else [])
    body = []
    for member, L in dict.fromkeys((r["member"], r["num_uavs"]) for r in rows):
        first = by[(member, L, levels[0])]
        lo, hi = first["floor_ci95_m"][horizon]
        line = [member, _kind(first), str(L), f"{first['floor_m'][horizon]:.1f} [{lo:.1f}, {hi:.1f}]"]
        for level in levels:
            r = by[(member, L, level)]
            ratio, ci = r["floor_ratio"][horizon], r["floor_ratio_ci95"][horizon]
            line += [f"{r['reference_m'][horizon]:.1f}",
                     "-" if ratio is None else f"{ratio:.2f}" + (f" [{ci[0]:.2f}, {ci[1]:.2f}]" if ci else "")]
            if compared:
                got = r.get("compared", {}).get("gkae" if level == 0 else "gkae+tracker")
                line.append("-" if got is None or got["ratio"] is None else f"{got['ratio']:.3f}")
        body.append(line)
    first = rows[0] if rows else {"flights": 0, "branches": 0}
    note = (f"RMSE (m, 3-D) at {horizon} steps over every sensing instant and UAV of {first['flights']} flights per row "
            f"(eval-family's flights). Floor: the error of the mean over {first['branches']} futures branched at each "
            f"instant from the flight's exact state (with the truth, {first['branches'] + 1} draws; sample variance), "
            f"[95% bootstrap over flights]: no forecaster of the sensed past can do better on average, at any noise "
            f"level. CT: constant turn through its tracker at that sensing noise. floor / CT: the smallest ratio to "
            f"constant turn any forecaster could reach [paired 95% interval]"
            + ("; GKAE / CT: the shipped GKAE's ratio on the same flights (the clean model at 0 m, gkae+tracker "
               "above), from the eval-family tables." if compared else "."))
    return _markdown(header, body) + "\n\n" + note


def forecast_control_table(payload: dict[str, Any]) -> str:
    """``python benchmarks/forecast_control.py --json``: per task and forecaster, the node-steps at C
    links at a detection rate of at most 1% and the shares of the gaps it closes, [paired 95% intervals]
    (the script's own table, so the page and the run print the same)."""
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "benchmarks" / "forecast_control.py"
    spec = importlib.util.spec_from_file_location("forecast_control", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(spec.name, module)  # dataclasses look their module up by name
    spec.loader.exec_module(module)
    first = payload["results"][0] if payload["results"] else {}
    note = (f"{first.get('episodes', '?')} episodes x {first.get('steps', '?')} steps per task (the task's seeds, the same "
            "episodes for every row); covert_first swept over the margin scale of each forecaster's calibrated radius "
            "(covert_uav.frontier), links: node-steps at C links at detection of at most 1% on the frontier. Value of "
            "prediction: the share of the last_seen-to-oracle gap closed; share of the CT-to-oracle gap: "
            "(x_F - x_CT) / (x_oracle - x_CT); minus CT: x_F - x_CT in points. [paired 95% bootstrap over episodes]; "
            "an interval that holds 0 is a tie.")
    return module.table(payload["results"]) + "\n\n" + note



def horizon_gain_table(payload: dict[str, Any]) -> str:
    """``python -m predictors.training.horizon_gain --json``: the fitted gains at a few steps, and per
    family member and swarm size of the validation flights the RMSE at 80 steps without and with them."""
    gain = payload["gain"]
    steps = [k for k in (1, 10, 20, 40, 80, 120, 160, 200) if k <= len(gain)]
    key = next(k for k in payload if k.startswith("validation_at_"))
    at = key.removeprefix("validation_at_")
    body = []
    for name, r in payload[key].items():
        member, L = name.split("/")
        ratio = lambda x: "-" if x is None else f"{x:.3f}"  # noqa: E731
        body.append([member, _kind(r), L, ratio(r["ratio"]), ratio(r["ratio_with_gain"]), f"{r['rmse_m']:.2f}",
                     f"{r['rmse_m_with_gain']:.2f}"])
    fit = payload["fit"]
    line = "Gain h_k at step " + ", ".join(f"{k}: {gain[k - 1]:.2f}" for k in steps) + f" (the last held past step {len(gain)})."
    note = (f"{line} Validation: {fit['validation_flights']} flights of {fit['flight_steps']} steps per member and swarm size "
            f"(seeds of their own, not the fit's), windows of {fit['track_length']} positions every {fit['stride']} steps, "
            f"clean tracks; RMSE (m, 3-D) at step {at} of the model without the gains and with them, and over constant "
            f"turn's on the same windows (-: constant turn exact there, metres only).")
    return _markdown(["member", "kind", "L", f"/ CT at {at}, without", "with", "RMSE (m), without", "with"], body) + "\n\n" + note


def predictor_speed_table(payload: dict[str, Any]) -> str:
    """``python benchmarks/predictor_speed.py --json``: CPU time of one forecast, batched throughput
    in forecasts per CPU-second, and that throughput over constant turn's in the same run."""
    body = [[r["predictor"], str(r["uavs"]), f"{r['single_ms']:.3g}", f"{r['forecasts_per_s']:,.0f}",
             f"{r['ratio_to_constant_turn']:.2f}" if "ratio_to_constant_turn" in r else "-"]
            for r in payload["rows"] if "single_ms" in r]
    meta = payload["meta"]
    note = (f"One thread, CPU time; flocking swarms of L UAVs, {meta['horizon']}-step forecasts; median of "
            f"{meta['repeats']} single forecasts and of batches of {meta['batch']}; constant turn timed in the same "
            f"run; load average {meta['load_average_1min']:.1f}.")
    out = _markdown(["predictor", "L", "one forecast (CPU ms)", "batched (forecasts per CPU-s)", "x constant_turn"],
                    body) + "\n\n" + note
    sense = [r for r in payload["rows"] if "sense_ms" in r]
    if sense:  # --sense B: one sensing instant through the tracker
        rows = [[r["predictor"], str(r["uavs"]), f"{r['sense_ms']:.3g}", f"{r['sense_ratio_to_constant_turn']:.2f}"] for r in sense]
        out += ("\n\n" + _markdown(["through sense", "L", f"one sensing instant, B = {sense[0]['sense_batch']} (CPU ms)",
                                     "x constant_turn"], rows)
                + "\n\nOne sensing instant of `sense` (the tracker's update and the forecast) for B flocking swarms sensed "
                  "every 80 steps with 1 m of noise, median over the instants of a 2,000-step flight.")
    return out

FAMILY_SENSED = "constant_turn,gkae+tracker,gkae_nograph+tracker,kae+tracker,gkae,constant_velocity+tracker"
HELDOUT_SENSED = "constant_turn,gkae+tracker,kae+tracker,gkae"
#: the held-out tables also show the tracker's own constant-velocity forecast
HELDOUT_SENSED_CV = HELDOUT_SENSED + ",constant_velocity+tracker"
#: this module's tables in :data:`tools.readme_tables.SOURCES` form
FORECAST_SOURCES = {
    "horizon_gain": ("horizon_gain_fit.json", horizon_gain_table,
                     ("predictors/training/horizon_gain.py", "--model", "gkae", "--out", "outputs/models/horizon/gkae.pt", "--quiet")),
    "predictor_speed": ("predictor_speed.json", predictor_speed_table, ("benchmarks/predictor_speed.py", "--sense", "16")),
    **{f"family_sensed_{level:g}": ("family_sensed.json", lambda p, level=level: family_sensed_table(p, level),
                                    ("eval-family", "--noise-levels", "0,1,5", "--predictors", FAMILY_SENSED))
       for level in (0.0, 1.0, 5.0)},
    **{f"{name}_{level:g}": (f"{name}.json", lambda p, level=level: family_sensed_table(p, level),
                             ("eval-family", "--behaviours", f"benchmarks/{script}", "--noise-levels", "0,1,5",
                              "--predictors", HELDOUT_SENSED_CV))
       for name, script in (("heldout_sensed", "heldout_swarms.py"), ("heldout2_sensed", "heldout_swarms_2.py"),
                            ("heldout3_sensed", "heldout_swarms_3.py"), ("heldout4_sensed", "heldout_swarms_4.py"))
       for level in (0.0, 1.0, 5.0)},
    "heldout_dropout_1": ("heldout_dropout.json", lambda p: family_sensed_table(p, 1.0),
                          ("eval-family", "--behaviours", "benchmarks/heldout_swarms.py", "--noise-levels", "1",
                           "--dropout", "0.2", "--predictors", HELDOUT_SENSED)),
    "forecast_control_noisy16": ("forecast_control_noisy16.json", forecast_control_table,
                                 ("benchmarks/forecast_control.py", "--task", "sparse_sensing", "--set", "sensing_noise_m=2",
                                  "--forecasters", "constant_turn,gkae+tracker", "--episodes", "16", "--workers", "1")),
    "forecast_control_clean16": ("forecast_control_clean16.json", forecast_control_table,
                                 ("benchmarks/forecast_control.py", "--task", "sparse_sensing", "--forecasters",
                                  "constant_turn,gkae,gkae+tracker", "--episodes", "16", "--workers", "1")),
    "forecast_control_clean64": ("forecast_control_clean64.json", forecast_control_table,
                                 ("benchmarks/forecast_control.py", "--task", "sparse_sensing", "--forecasters",
                                  "constant_turn,gkae", "--episodes", "64", "--workers", "2")),
    "forecast_control_dense64": ("forecast_control_dense64.json", forecast_control_table,
                                 ("benchmarks/forecast_control.py", "--task", "low_dense_swarm", "--forecasters",
                                  "constant_turn,gkae", "--episodes", "64", "--workers", "1")),
    "forecast_control_large64": ("forecast_control_large64.json", forecast_control_table,
                                 ("benchmarks/forecast_control.py", "--task", "large_network", "--forecasters",
                                  "constant_turn,gkae", "--episodes", "64", "--workers", "1")),
    "forecast_floor_heldout": ("forecast_floor_heldout.json", forecast_floor_table,
                               ("benchmarks/forecast_floor.py",
                                *(x for n, f in (("", "heldout_swarms.py"), ("2", "heldout_swarms_2.py"), ("3", "heldout_swarms_3.py"))
                                  for x in ("--behaviours", f"benchmarks/{f}", "--compare", f"docs/results/heldout{n}_sensed.json")),
                                "--workers", "2", "--no-progress")),
    "forecast_floor_family": ("forecast_floor_family.json", forecast_floor_table,
                              ("benchmarks/forecast_floor.py", "--compare", "docs/results/family_sensed.json", "--workers", "2",
                               "--no-progress")),
    "forecast_control": ("forecast_control.json", forecast_control_table,
                         ("benchmarks/forecast_control.py", "--episodes", "6", "--workers", "1")),
}
