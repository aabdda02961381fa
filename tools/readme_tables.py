"""Regenerate the docs' result tables from the commands' JSON, so numbers cannot drift.

Each table lives between ``<!-- table:NAME -->`` and ``<!-- /table:NAME -->`` in
whichever page holds it (README.md or any ``docs/*.md``; :func:`pages` lists them) and is
rebuilt from ``docs/results/<file>.json``, written by the command in :data:`SOURCES`::

    python -m tools.readme_tables --run    # run every command (tens of minutes on 2 cores: the
                                           # connectivity suite alone about 13; --run TABLE ... for some), then rewrite
    python -m tools.readme_tables          # rewrite every page from the JSON files as they are
    python -m tools.readme_tables --check  # exit 1 if a page is out of date or a table is in no page

A missing JSON file leaves its section as it is (with a note); a marker with no renderer,
or a table marked in two places, is an error. To move a table, move its marked section
to another page: nothing here names the page.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any, Callable

from tools.forecast_tables import FORECAST_SOURCES
from tools.rl_tables import eval_rl_table, rl_results_table
from tools.suite_tables import frontier_table, presets_table
from tools.table_format import _ci, _g, _markdown, _pct, _tasks

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "results"


def _ci_plain(r: dict[str, Any], key: str) -> str:
    low, high = r.get("ci", {}).get(key, (None, None))
    return "-" if r[key] is None else _g(r[key]) + ("" if low is None else f" [{_g(low)}, {_g(high)}]")


def suite_table(payload: dict[str, Any]) -> str:
    """``covert-uav benchmark --json`` of a suite: per task its headline, then its rows with
    95% intervals and the paired difference against the bound."""
    out = []
    for task, rows in _tasks(payload):
        out.append(f"**{task['name']}** ({task['preset']} + "
                   + ", ".join(f"{k}={v}" for k, v in task["overrides"].items())
                   + f"; {task['episodes']} episodes x {task['steps']} steps): {task['hard_because']}.\n")
        out += [f"* {line}" for line in payload["headline"][task["name"]]]
        body = []
        for r in rows:
            d = (r.get("difference") or {}).get("link_satisfaction")
            diff = "-" if d is None or r["controller"] == r["difference"]["against"] else \
                f"{100 * d['value']:+.1f} [{100 * d['low']:.1f}, {100 * d['high']:.1f}]"
            name = r["controller"] + (f" ({r['role']})" if r["role"] else "")
            body.append([name, _ci(r, "link_satisfaction"), diff, _ci(r, "detection_rate", 2),
                         _ci(r, "connected_pairs"), _ci_plain(r, "mean_power_mw")])
        out.append("\n" + _markdown(["row", "node-steps at C links %", "minus the bound, pts", "steps detected %",
                                      "node pairs connected %", "power (mW)"], body) + "\n")
    return "\n".join(out) + "\ncells: value [95% interval over episodes]; differences are paired (same seeds)."


def benchmark_table(rows: list[dict[str, Any]] | dict[str, Any]) -> str:
    """Every row of ``covert-uav benchmark --json``, full names, one line each (a suite's
    output: :func:`suite_table`)."""
    if isinstance(rows, dict):
        if rows.get("headline") and not all(t["task"]["name"].startswith("preset_") for t in rows["tasks"]):
            return suite_table(rows)
        rows = rows["rows"]
    graded = any(r.get("detector") == "radiometer" for r in rows)
    header = ["controller + predictor", "preset", "detected", "detected when feasible"]
    if graded:
        header += ["mean P", "P > eps", "excess P"]
    header += ["rx max", "rx p95", "links >= C", "connected", "power (mW)", "ms/step"]
    body = []
    for r in rows:
        line = [r["controller"], r["preset"], _pct(r["detection_rate"]), _pct(r["detected_when_feasible"])]
        if graded:
            line += [_g(r["detection_probability_mean"]), _pct(r["covertness_violation_rate"]),
                     _g(r["excess_detection_probability"])]
        line += [_g(r["rx_ratio_max"]), _g(r["rx_ratio_p95"]), _pct(r["link_satisfaction"]),
                 _pct(r["connected_fraction"]), _g(r["mean_power_mw"]), f"{r['decision_ms_median']:.2f}"]
        body.append(line)
    first = rows[0]
    detectors = sorted({r.get("detector", "") for r in rows})
    note = (f"{len(rows)} rows; {first['episodes']} episodes x {first['steps_per_episode']} steps per row and "
            f"preset, seeds {first['seed']}..{first['seed'] + first['episodes'] - 1}, detector "
            f"{', '.join(detectors)}; ms/step is the median decision time.")
    return _markdown(header, body) + "\n\n" + note


#: the radiometer table's rows: the paper's P2, and covertness-first control with four forecasts,
#: holding each UAV's detection probability at epsilon (plain) or the network's (``:network``)
RADIOMETER_ROWS = ",".join(
    ["per_node+oracle"]
    + [f"covert_first+{p}{v}" for v in ("", ":network") for p in ("oracle", "gkae", "last_seen", "constant_velocity")]
)


def _lower(x: float, reference: float) -> str:
    if reference == 0:
        return "the same" if x == 0 else "higher (from 0)"
    change = 1.0 - x / reference
    return f"{100 * change:.0f}% lower" if change >= 0 else f"{-100 * change:.0f}% higher"


def radiometer_table(rows: list[dict[str, Any]]) -> str:
    """``covert-uav benchmark --detector radiometer`` on the hard presets, then the measured line:
    how much GKAE-driven covertness-first control lowers the violations (steps with P > epsilon)
    and the excess (mean of max(0, P - epsilon)) against last_seen and constant_velocity forecasts."""
    rows = rows["rows"] if isinstance(rows, dict) else rows
    by = {(r["preset"], r["controller"]): r for r in rows}
    lines = []
    for preset in dict.fromkeys(r["preset"] for r in rows):
        for suffix, option in (("", "per-UAV"), (":network", "network")):
            gkae = by.get((preset, f"covert_first+gkae{suffix}"))
            if gkae is None:
                continue
            v, e = gkae["covertness_violation_rate"], gkae["excess_detection_probability"]
            parts = []
            for base in ("last_seen", "constant_velocity"):
                ref = by.get((preset, f"covert_first+{base}{suffix}"))
                if ref is not None:
                    rv, re_ = ref["covertness_violation_rate"], ref["excess_detection_probability"]
                    parts.append(f"{base} {_pct(rv)} and {_g(re_, 2)} (violations {_lower(v, rv)}, excess {_lower(e, re_)})")
            lines.append(f"* {preset}, {option} covertness: with GKAE forecasts P > epsilon on {_pct(v)} of steps, "
                         f"excess {_g(e, 2)}; " + "; ".join(parts) + ".")
    return benchmark_table(rows) + "\n\n" + "\n".join(lines)


def predictors_table(payload: dict[str, Any]) -> str:
    """``covert-uav eval-predictors --json``: RMSE at 10/40/80 steps and eps_pred per preset; best in bold."""
    rows = [r for r in payload["rows"] if r["status"] == "ok"]
    names = list(dict.fromkeys(r["predictor"] for r in rows))
    by = {(r["preset"], r["predictor"]): r for r in rows}
    columns: list[tuple[str, str, Callable[[dict], float]]] = []
    for preset, horizons in (("paper", ("10", "40", "80")), ("flocking", ("10", "40", "80")), ("patrol", ("80",))):
        for h in horizons:
            columns.append((preset, f"{preset} RMSE@{h}" if h == horizons[0] else f"@{h}",
                            lambda r, h=h: r["rmse_m"][h]))
        if preset != "patrol":
            columns.append((preset, f"{preset} eps_pred", lambda r: r["eps_pred"]))
    best = {}
    for k, (preset, _, get) in enumerate(columns):
        values = [get(by[(preset, n)]) for n in names if (preset, n) in by]
        best[k] = min(values) if values else None
    body = []
    for n in names:
        line = [n]
        for k, (preset, _, get) in enumerate(columns):
            if (preset, n) not in by:
                line.append("missing")
                continue
            value = get(by[(preset, n)])
            text = _g(value)
            line.append(f"**{text}**" if value == best[k] else text)
        body.append(line)
    meta = payload["meta"]
    windows = {r["preset"]: r["windows"] for r in rows}
    note = (f"{meta['flights_per_preset']} test flights per preset ({', '.join(f'{p}: {w} windows' for p, w in windows.items())}); "
            f"{meta['track_length']}-position tracks, {meta['horizon']}-step forecasts; RMSE in metres, 3-D; "
            f"bold: the best of each column. {meta['scaling']}")
    return _markdown(["predictor", *[c[1] for c in columns]], body) + "\n\n" + note


def reproduce_claims(results: dict[str, Any]) -> str:
    """``covert-uav reproduce --json``: one line per figure, the paper's claim against the measurement."""
    from covert_uav.reproduce import claims

    return "\n".join(f"* {line}" for line in claims(results))


def throughput_table(payload: dict[str, Any]) -> str:
    """``python benchmarks/throughput.py --json``: env-steps/s of every env form, with the reference
    (the ratio is of CPU-time rates, the less load-sensitive ones)."""
    rows = payload["rows"]
    ref = next((r["cpu_env_steps_per_s"] for r in rows if r["env"].startswith("mpe2")), float("nan"))
    body = [[r["env"], r["size"], f"{r['env_steps_per_s']:.0f}", f"{r['cpu_env_steps_per_s']:.0f}",
             f"{r['cpu_env_steps_per_s'] / ref:.1f}", f"{r['mb_per_env']:.3f}", f"{r['reset_s']:.3f}"] for r in rows]
    backend = payload.get("backend", "numpy")
    note = (f"One thread, {backend} kernels; wall-clock and CPU-time env-steps/s (median of "
            f"{payload.get('repeats', 3)} timed runs), memory per sub-env and the time of one reset of the batch; "
            f"load average {payload['load_average']:.1f} during the run.")
    compiled = payload.get("compile") or {}
    if compiled:
        note += (f" The compiled kernels took {compiled['first_s']:.1f} CPU s to compile in a first process and "
                 f"{compiled['cached_s']:.2f} CPU s to load from numba's cache in a second.")
    header = ["environment", "size", "env-steps/s", "cpu env-steps/s", "x simple_spread", "MB/env", "reset (s)"]
    before = payload.get("before")
    if before:  # an earlier commit's run in the same session: CPU-time rate and reset time, after / before
        old = {(r["env"], r["size"]): r for r in before["rows"]}
        header += ["cpu x before", "reset x before"]
        for line, r in zip(body, rows):
            b = old.get((r["env"], r["size"]))
            line += ["-", "-"] if b is None else [f"{r['cpu_env_steps_per_s'] / b['cpu_env_steps_per_s']:.2f}",
                                                  "-" if r["reset_s"] != r["reset_s"] else f"{b['reset_s'] / r['reset_s']:.2f}"]
        note += (f" Before: the same script at {before['label']}, in the same session (load average "
                 f"{before['load_average']:.1f}); the ratios are after / before of CPU-time rates and before / after "
                 f"of reset times (above 1: faster now).")
    return _markdown(header, body) + "\n\n" + note


def predictors_sensed_table(payload: dict[str, Any]) -> str:
    """``covert-uav eval-predictors --json``, its ``sensed_rows``: next-step error ratio and radius coverage."""
    rows = payload.get("sensed_rows", [])
    names = list(dict.fromkeys(r["predictor"] for r in rows))
    cells = {(r["preset"], r["num_uavs"], r["noise_m"], r["predictor"]): r for r in rows}
    body = []
    for key in dict.fromkeys((r["preset"], r["num_uavs"], r["noise_m"]) for r in rows):
        line = [key[0], str(key[1]), f"{key[2]:g}"]
        for n in names:
            r = cells.get((*key, n))
            line.append("-" if r is None else f"{r['next_step_rms_ratio']:.3f} ({_pct(r['coverage'])})")
        body.append(line)
    flights = rows[0]["flights"] if rows else 0
    note = (f"{flights} held-out test flights of 800 steps per row, sensed every 80 steps through `sense`; each cell: "
            f"the RMS error of the forecast for t + 1 over every step t, divided by last_seen's on the same flights, "
            f"and (in brackets) the share of forecast errors within the calibrated 95% radius. Noise-free rows whose "
            f"errors are (nearly) deterministic cover 100%: no radius can cover 95% of a point mass.")
    return _markdown(["preset", "L", "noise (m)", *names], body) + "\n\n" + note


def tracker_table(payload: dict[str, Any]) -> str:
    """``python benchmarks/tracker_benchmark.py --json``: paper at 1 m noise, and the speed of tracker + predictor."""
    timing = {t["predictor"]: t for t in payload["timing"]}
    body = []
    for r in payload["rows"]:
        if r["preset"] == "paper" and r["noise_m"] == 1.0:
            t = timing.get(r["predictor"])
            body.append([r["predictor"], f"{r['next_step_rms_ratio']:.3f}", f"{r['next_step_mean_ratio']:.3f}",
                         f"{r['rmse_m']['80']:.3g}", f"{_pct(r['coverage'])}",
                         "-" if t is None else f"{t['ms_per_sensing_instant_4_uavs']:.2f}",
                         "-" if t is None else f"{t['batched_forecasts_per_s']:,.0f}"])
    s = payload["settings"]
    note = (f"Paper preset, 1 m noise, {s['flights']} test flights of 800 steps. next-step: error of the forecast for "
            f"t + 1 against the truth, every step, RMS and mean, divided by last_seen's. Speed: CPU time of one "
            f"thread for one sensing instant of one 4-UAV swarm (median) and swarm forecasts per second in batches "
            f"of {s['batch']}; load average {s['load_average_1min']:.1f} during the run.")
    header = ["predictor", "next-step RMS / last_seen", "mean / last_seen", "RMSE@80 (m)", "95% radius coverage",
              "ms per sensing instant", "batched forecasts/s"]
    return _markdown(header, body) + "\n\n" + note


def family_table(payload: dict[str, Any]) -> str:
    """``covert-uav eval-family``: RMSE at 80 steps per family member, with 95% intervals over flights."""
    rows = payload["rows"]
    names = list(dict.fromkeys(r["predictor"] for r in rows))
    members = list(dict.fromkeys(r["member"] for r in rows))
    cell = {(r["member"], r["predictor"]): r for r in rows}
    body = []
    for m in members:
        first = cell.get((m, names[0]), {})
        kind = "coupled" if first.get("coupled") else ("exact" if first.get("constant_turn_exact") else "uncoupled")
        line = [m, kind]
        for n in names:
            r = cell.get((m, n))
            if r is None:
                line.append("-")
                continue
            lo, hi = r["ci95_m"]["80"]
            line.append(f"{r['rmse_m']['80']:.1f} [{lo:.1f}, {hi:.1f}]")
        body.append(line)
    training = payload.get("training", {})
    times = ", ".join(f"{k} {v['train_seconds']:.0f} s" for k, v in training.items()
                      if isinstance(v, dict) and "train_seconds" in v and k != "gkae_nograph")
    note = ("RMSE (m, 3-D) at 80 steps on each member's held-out test flights, [95% bootstrap interval over "
            "flights]; kind: neighbours steer each other (coupled), or not, or constant turn is the true model "
            "(exact). 10-position tracks, 2-12 UAVs." + (f" Training time: {times}." if times else ""))
    return _markdown(["member", "kind", *names], body) + "\n\n" + note


def connectivity_table(payload: dict[str, Any]) -> str:
    """``covert-uav benchmark --suite connectivity --json``: detection against connectivity, with intervals."""
    out, keys = [], ("detection_rate", "connected_pairs", "largest_component", "sink_reach", "link_satisfaction")
    for task, rows in _tasks(payload):
        out += [f"**{task['name']}** ({task['preset']}; {task['episodes']} episodes x {task['steps']} steps, seeds "
                f"{task['seed']}..{task['seed'] + task['episodes'] - 1}): {task['hard_because']}.\n",
                _markdown(["row", "steps detected %", "node pairs connected %", "largest component %",
                           "nodes reaching node 0 %", "node-steps at C links %", "mW", "ms/step"],
                          [[r["controller"], *(_ci(r, k, 2 if k == "detection_rate" else 1) for k in keys),
                            _g(r["mean_power_mw"]), f"{r['decision_ms_median']:.2f}"] for r in rows]), ""]
    if payload.get("replaced"):  # tools/replace_rows.py
        out.append(f"The {payload['replaced']['controller']} rows: a later run on the same seeds "
                   f"(`{' '.join(payload['replaced']['command'])}`), whose shared rows agree in every metric.\n")
    return "\n".join(out) + ("Cells: value [95% interval] over episodes (episode bootstrap); rows whose intervals "
                             "overlap are ties. ms/step: median wall time of one decision on the machine of that run.")


def connectivity_scale_table(payload: dict[str, Any]) -> str:
    """``benchmarks/covert_connectivity_scale.py --json``: decision CPU time at N = 25 and 100; the heuristics' gaps."""
    body = [[str(t["num_nodes"]), "hard_flocking" + (" + 8 UAVs at 100 m, 20 dB" if t["overrides"] else ""), label,
             *(f"{r[k]:.1f}" for k in ("median_ms", "p90_ms", "max_ms")),
             *(_pct(r.get(k)) for k in ("value_over_bound", "proven_optimal", "c_link_share"))]
            for t in payload["timing"] for label, r in t["rows"].items()]
    gaps = [[str(g["num_nodes"]), str(g["instances"]), *(_pct(g[k]) for k in ("milp_proven", "greedy_below_milp")),
             f"{100 * g['gap_mean_share_of_nodes']:.2f}%", str(g["gap_max_nodes"]), _pct(g["c_link_share"]),
             _pct(g["lex_c_link_share"]), f"{100 * g['c_gap_mean_share_of_nodes']:.2f}%", str(g["c_gap_max_nodes"]),
             _pct(g["lex_proven"])] for g in payload["gap"]]
    return (_markdown(["N", "scenario", "controller", "median ms", "p90 ms", "max ms", "value / bound", "proven optimal",
                       "nodes at C links"], body) + "\n\nCPU time of one decision (oracle forecasts, no margin), load "
            f"average {payload['load_average_start']:.1f} at the start, {payload['load_average_end']:.1f} at the end.\n\n"
            + _markdown(["N", "instances", "MILP proven", "greedy below MILP", "mean gap (share of N)", "max gap (nodes)",
                         "at C links", "lexicographic MILP", "C-link gap (share of N)", "max C-link gap",
                         "lexicographic proven"], gaps))


def mutations_table(rows: list[dict[str, Any]]) -> str:
    """``tools/mutate.py --json``: each mutation, what it breaks, and the test that killed it
    (or why it is equivalent)."""
    from tools.mutations import MUTATIONS

    notes = {m.id: m.note for m in MUTATIONS}
    body = []
    for r in rows:
        change = r["change"].replace("\n", " ").replace("|", "\\|")
        by = r["detail"]
        if r["status"] == "killed" and by.startswith(("FAILED ", "ERROR ")):
            by = "`" + by.split(" ", 1)[1].split(" - ")[0].replace("tests/", "") + "`"
        body.append([r["id"], f"`{r['path']}`", notes.get(r["id"], ""), f"`{change}`", r["status"], by.replace("|", "\\|")])
    counts = {s: sum(r["status"] == s for r in rows) for s in ("killed", "equivalent", "survived", "stale", "not run")}
    summary = (f"{len(rows)} mutations: {counts['killed']} killed, {counts['equivalent']} equivalent, "
               f"{counts['survived']} unexplained survivors, {counts['stale']} stale, {counts['not run']} not run.")
    return _markdown(["id", "file", "what it breaks", "change", "result", "killed by (or why equivalent)"], body) + "\n\n" + summary


#: table name -> (JSON file under docs/results, renderer, the command that writes it, before ``--json PATH``):
#: ``covert-uav`` arguments, or a script under benchmarks/
SOURCES: dict[str, tuple[str, Callable[[Any], str], tuple[str, ...]]] = {
    "benchmark": ("benchmark.json", benchmark_table, ("benchmark", "--no-plots")),
    "frontiers": ("benchmark_frontiers.json", frontier_table,
                  ("benchmark", "--no-plots", "--frontiers", "last_seen,constant_turn,gkae", "--scales",
                   "0,0.5,1,2", "--episodes", "8", "--steps", "450")),
    "radiometer": ("benchmark_radiometer.json", radiometer_table,
                   ("benchmark", "--no-plots", "--detector", "radiometer", "--preset", "hard,hard_flocking",
                    "--controllers", RADIOMETER_ROWS, "--episodes", "3", "--steps", "800")),
    "predictors": ("eval_predictors.json", predictors_table, ("eval-predictors",)),
    "predictors_sensed": ("eval_predictors.json", predictors_sensed_table, ("eval-predictors",)),
    "tracker": ("tracker_benchmark.json", tracker_table, ("benchmarks/tracker_benchmark.py",)),
    "reproduce": ("reproduce.json", reproduce_claims, ("reproduce",)),
    "eval_rl": ("eval_rl.json", eval_rl_table, ("eval-rl",)),
    "rl_results": ("rl_results.json", rl_results_table, ("benchmarks/rl_results.py",)),
    "throughput": ("throughput.json", throughput_table, ("benchmarks/throughput.py",)),
    "family": ("predictors.json", family_table, ("eval-family", "--dataset", "data/family.npz")),
    **FORECAST_SOURCES,
    "presets": ("benchmark_paper.json", presets_table, ("benchmark", "--no-plots", "--suite", "paper")),
    "connectivity": ("connectivity.json", connectivity_table, ("benchmark", "--no-plots", "--suite", "connectivity")),
    "connectivity_scale": ("covert_connectivity_scale.json", connectivity_scale_table, ("benchmarks/covert_connectivity_scale.py",)),
    "mutations": ("mutations.json", mutations_table, ("tools/mutate.py",)),
}


def command(name: str, results: Path = RESULTS) -> list[str]:
    """The command line that writes table ``name``'s JSON file."""
    file, _, args = SOURCES[name]
    prefix = ["python"] if args[0].endswith(".py") else ["covert-uav"]
    return [*prefix, *args, "--json", str(results / file)]


def run_commands(names: list[str], results: Path = RESULTS) -> None:
    """Run the commands of ``names``, one after another (torch seeded at 0 before each)."""
    import subprocess

    import torch

    from covert_uav import cli

    for name in names:
        argv = command(name, results)
        print(" ".join(argv), flush=True)
        if argv[0] == "python":
            subprocess.run([sys.executable, str(ROOT / argv[1]), *argv[2:]], check=True)
            continue
        torch.manual_seed(0)
        if cli.main(argv[1:]) != 0:
            raise RuntimeError(f"{' '.join(argv)} failed")

_SECTION = re.compile(r"(<!-- table:(?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- /table:(?P=name) -->)", re.S)


def render(text: str, results: Path = RESULTS, note: Callable[[str], Any] = print) -> str:
    """``text`` with every marked section rebuilt from its JSON file."""

    def replace(match: re.Match) -> str:
        name = match["name"]
        if name not in SOURCES:
            raise ValueError(f"marker table:{name} has no renderer; known tables are {sorted(SOURCES)}")
        file, renderer, _ = SOURCES[name]
        path = results / file
        if not path.is_file():
            note(f"note: {path} is missing (run `{' '.join(command(name, results))}`); "
                 f"table {name} left as it is")
            return match.group(0)
        body = renderer(json.loads(path.read_text()))
        return f"{match.group(1)}{body}\n{match.group(4)}"

    return _SECTION.sub(replace, text)


def pages(root: Path = ROOT) -> list[Path]:
    """Every page that may hold a table: README.md, then docs/*.md by name."""
    return [root / "README.md", *sorted((root / "docs").glob("*.md"))]


def tables_in(text: str) -> list[str]:
    """The names of the marked tables in ``text``, in order."""
    return [m["name"] for m in _SECTION.finditer(text)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--page", type=Path, action="append", default=None,
                        help="a page to rewrite (repeat for several; default: README.md and every docs/*.md)")
    parser.add_argument("--results", type=Path, default=RESULTS, help="folder of the commands' JSON files")
    parser.add_argument("--check", action="store_true",
                        help="change nothing; exit 1 if a page is out of date or a table is in no page")
    parser.add_argument("--run", nargs="*", metavar="TABLE", default=None,
                        help=f"first run the commands of these tables (none named: all of {list(SOURCES)})")
    args = parser.parse_args(argv)
    if args.run is not None:
        unknown = [n for n in args.run if n not in SOURCES]
        if unknown:
            parser.error(f"--run: unknown table(s) {unknown}; expected some of {list(SOURCES)}")
        run_commands(args.run or list(SOURCES), args.results)
    targets = args.page or pages()
    stale, where = [], {}
    for page in targets:
        old = page.read_text()
        for name in tables_in(old):
            if name in where:
                raise ValueError(f"table:{name} is marked in {where[name]} and in {page}; keep one")
            where[name] = page
        new = render(old, args.results)
        if new == old:
            continue
        if args.check:
            stale.append(page)
        else:
            page.write_text(new)
            print(f"rewrote the tables of {page}")
    if args.check:
        for page in stale:
            print(f"{page} is out of date: run python -m tools.readme_tables", file=sys.stderr)
        missing = [] if args.page else [n for n in SOURCES if n not in where]
        if missing:
            print(f"table(s) {missing} are marked in no page of {[str(p) for p in targets]}", file=sys.stderr)
        return 1 if stale or missing else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
