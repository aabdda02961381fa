"""Noisy sensing: forecast error along whole episodes, error-radius coverage, and tracker speed.

Every predictor is driven as the env drives it (``reset``/``sense`` at every
sensing instant, tracks with Gaussian noise), on held-out test flights
(:mod:`predictors.evaluation.sensed`). Prints three tables and writes them as JSON
(default ``docs/results/tracker_benchmark.json``, read by the README):

1. next-step error on the paper preset with 1 m noise: the forecast made for
   step t + 1 against the truth, every step of 800-step episodes, as RMS and
   mean (m) and as a ratio of ``last_seen``'s on the same flights;
2. the share of forecast errors within the calibrated 95% radius, for every
   preset and noise level (0, 0.2, 1, 5 m);
3. tracker + predictor time per sensing instant for one 4-UAV swarm (median)
   and batched throughput (swarm forecasts per second at B swarms), one thread:
   CPU time of this process (robust to other load on the machine), wall time in the JSON.

    python benchmarks/tracker_benchmark.py                 # about 10 minutes on one core
    python benchmarks/tracker_benchmark.py --quick         # a smoke run, not for the README
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

import predictors
from covert_env.config import PRESETS
from predictors.evaluation.sensed import evaluate_sensed, scenario, sensed_flights

NAMES = ("last_seen", "constant_velocity", "constant_turn", "dmd", "gkae", "gkae+tracker", "kae+tracker")
TIMED = ("constant_velocity", "constant_turn", "dmd", "gkae+tracker")
NOISE_LEVELS = (0.0, 0.2, 1.0, 5.0)


def parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--flights", type=int, default=32, help="held-out test flights per preset (default 32)")
    p.add_argument("--batch", type=int, default=1000, help="swarms per batched sense call (default 1000)")
    p.add_argument("--repeats", type=int, default=20, help="episodes timed per predictor (default 20)")
    p.add_argument("--quick", action="store_true", help="4 flights, 2 presets, 3 repeats: a smoke run")
    p.add_argument("--out", "--json", dest="out", default="docs/results/tracker_benchmark.json",
                   help="output JSON (default: %(default)s)")
    return p.parse_args()


def timing(name: str, batch: int, repeats: int) -> dict:
    """Median seconds per sense call for one swarm, and swarm forecasts per second batched."""
    import torch

    torch.set_num_threads(1)
    config = scenario("flocking")
    truth = sensed_flights(config, "test", 4, 800)
    rng = np.random.default_rng(0)
    s = config.sensing
    H, S, p = s.track_length, s.sensing_interval, s.prediction_horizon

    def tracks(rows: np.ndarray, i: int) -> np.ndarray:
        k = H - 1 + S * i
        return rows[:, k - H + 1 : k + 1] + rng.normal(0.0, 1.0, rows[:, k - H + 1 : k + 1].shape)

    predictor = predictors.get(name)
    one = truth[:1]
    per_instant = []
    for _ in range(repeats):
        predictor.reset(1)
        for i in range(10):
            t = tracks(one, i)
            t0, c0 = time.perf_counter(), time.process_time()
            predictor.sense(t, p, elapsed_steps=0 if i == 0 else S)
            per_instant.append((time.perf_counter() - t0, time.process_time() - c0))
    many = np.resize(truth, (batch,) + truth.shape[1:])
    predictor.reset(batch)
    calls = []
    for i in range(6):
        t = tracks(many, i)
        t0, c0 = time.perf_counter(), time.process_time()
        predictor.sense(t, p, elapsed_steps=0 if i == 0 else S)
        calls.append((time.perf_counter() - t0, time.process_time() - c0))
    wall, cpu = np.median(per_instant, axis=0)
    batch_wall, batch_cpu = np.median(calls[1:], axis=0)
    return {
        "predictor": name,
        "ms_per_sensing_instant_4_uavs": float(cpu * 1e3),
        "batched_forecasts_per_s": float(batch / batch_cpu),
        "wall_ms_per_sensing_instant_4_uavs": float(wall * 1e3),
        "wall_batched_forecasts_per_s": float(batch / batch_wall),
        "batch": batch,
    }


def main() -> None:
    args = parse()
    flights, repeats = (4, 3) if args.quick else (args.flights, args.repeats)
    presets = ("paper", "flocking") if args.quick else tuple(PRESETS)
    t0 = time.perf_counter()
    rows = evaluate_sensed(NAMES, presets, NOISE_LEVELS, flights=flights)

    print("1. next-step error along 800-step episodes, paper preset, 1 m noise "
          f"({flights} test flights; ratio: of last_seen's on the same flights; target <= 0.2)")
    print(f"{'predictor':<18} {'RMS (m)':>9} {'mean (m)':>9} {'RMS ratio':>10} {'mean ratio':>11} {'RMSE@80 (m)':>12}")
    for r in rows:
        if r["preset"] == "paper" and r["noise_m"] == 1.0:
            print(f"{r['predictor']:<18} {r['next_step_rms_m']:>9.2f} {r['next_step_mean_m']:>9.2f} "
                  f"{r['next_step_rms_ratio']:>10.3f} {r['next_step_mean_ratio']:>11.3f} {r['rmse_m']['80']:>12.2f}")

    print("\n2. share of errors within the calibrated 95% radius (target 0.92..0.98), every preset and noise level")
    print(f"{'preset':<20} {'noise':>5} " + " ".join(f"{n[:12]:>12}" for n in NAMES))
    for preset in presets:
        for noise in NOISE_LEVELS:
            found = {r["predictor"]: r for r in rows if r["preset"] == preset and r["noise_m"] == noise}
            if not found:  # a preset with its own noise level runs at that level only
                continue
            cells = [f"{found[n]['coverage']:>12.3f}" if found[n]["coverage"] is not None else f"{'-':>12}" for n in NAMES]
            print(f"{preset:<20} {noise:>5} " + " ".join(cells))

    print(f"\n3. tracker + predictor speed, one thread, CPU time (batch {args.batch}; targets <= 1 ms, >= 20,000/s)")
    print(f"{'predictor':<18} {'ms per sensing instant (4 UAVs)':>32} {'batched forecasts/s':>20}")
    times = [timing(n, args.batch, repeats) for n in TIMED]
    for t in times:
        print(f"{t['predictor']:<18} {t['ms_per_sensing_instant_4_uavs']:>32.3f} {t['batched_forecasts_per_s']:>20,.0f}")
    result = {
        "what": "benchmarks/tracker_benchmark.py: predictors through sense on noisy held-out flights",
        "settings": {"flights": flights, "steps": 800, "split": "test", "noise_levels_m": NOISE_LEVELS,
                     "presets": presets, "batch": args.batch, "repeats": repeats, "quick": args.quick,
                     "threads": 1, "machine": platform.processor() or platform.machine(),
                     "load_average_1min": os.getloadavg()[0]},
        "rows": rows,
        "timing": times,
        "seconds": time.perf_counter() - t0,
        "targets": {"next_step_ratio_max": 0.2, "coverage_within": 0.03, "ms_per_sensing_instant_max": 1.0,
                    "batched_forecasts_per_s_min": 20000},
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=1))
    os.replace(tmp, out)
    print(f"\nwrote {out} ({result['seconds']:.0f} s; load average {result['settings']['load_average_1min']:.1f})")


if __name__ == "__main__":
    main()
