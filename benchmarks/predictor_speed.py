"""Forecast speed of every registered predictor on one CPU thread (torch, BLAS and OpenMP all set to 1).

Prints, per predictor and swarm size, the median CPU time of one 80-step
forecast (10-step track) and the throughput of batched forecasts in forecasts
per CPU-second (``time.process_time``: what the process itself spent, however
loaded the machine), with constant turn timed in the same run as the
reference (``x constant_turn``: the predictor's throughput over constant turn's)::

    python benchmarks/predictor_speed.py                       # all predictors, 4 and 8 UAVs
    python benchmarks/predictor_speed.py --uavs 4,8 --json speed.json gkae kae
    python benchmarks/predictor_speed.py --uavs 4 --ungated gkae      # also the gated models without their gate
    python benchmarks/predictor_speed.py --uavs 4 --sense 16 gkae+tracker  # also the CPU time per sensing instant

``--sense B`` also times ``sense`` through the tracker, as the env drives it: B swarms
sensed every 80 steps with 1 m of noise, the median CPU time of one sensing instant
(the tracker's update and the forecast) of each ``NAME+tracker`` given and of
``constant_turn`` (whose ``sense`` runs the same tracker).
"""

from __future__ import annotations

import os

# one core: BLAS and OpenMP pools read these when numpy / torch load
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import time
from dataclasses import dataclass

import numpy as np

REFERENCE = "constant_turn"


@dataclass(frozen=True)
class Args:
    names: tuple[str, ...] = ()  # predictors to time (default: all registered); constant_turn is always timed
    horizon: int = 80  # forecast steps
    repeats: int = 300  # single forecasts timed (median reported)
    batch: int = 1000  # swarms per batched call
    batch_repeats: int = 9  # batched calls timed (median reported)
    uavs: tuple[int, ...] = (4, 8)  # swarm sizes (flocking preset with num_uavs = L)
    json: str = ""  # also write the rows to this JSON file
    ungated: bool = False  # also time each gated learned model with its gate off ("NAME (ungated)")
    sense: int = 0  # > 0: also time one sensing instant through sense for this many swarms


def parse(argv: list[str] | None = None) -> Args:
    d = Args()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("names", nargs="*", help="predictor names (default: all registered)")
    p.add_argument("--horizon", type=int, default=d.horizon)
    p.add_argument("--repeats", type=int, default=d.repeats)
    p.add_argument("--batch", type=int, default=d.batch)
    p.add_argument("--batch-repeats", type=int, default=d.batch_repeats)
    p.add_argument("--uavs", default="4,8", help="comma-separated swarm sizes (default 4,8)")
    p.add_argument("--json", default="", help="also write the rows to this JSON file")
    p.add_argument("--ungated", action="store_true", help="also time each gated learned model with its gate off")
    p.add_argument("--sense", type=int, default=0, metavar="B", help="also time one sensing instant through sense for B swarms")
    a = p.parse_args(argv)
    uavs = tuple(int(x) for x in a.uavs.split(",") if x.strip())
    if a.sense < 0:
        p.error(f"--sense: expected a number of swarms >= 0, got {a.sense}")
    return Args(tuple(a.names), a.horizon, a.repeats, a.batch, a.batch_repeats, uavs, a.json, a.ungated, a.sense)


def tracked_forms(loaded: dict) -> dict:
    """The predictors timed through ``sense``: those with a tracker, and ``NAME+tracker`` of each learned ``NAME``."""
    import predictors

    out = {}
    for name, p in loaded.items():
        if getattr(p, "tracker_config", None) is not None:
            out[name] = p
        elif name in predictors.LEARNED and name + predictors.TRACKED_SUFFIX not in loaded:
            try:
                out[name + predictors.TRACKED_SUFFIX] = predictors.get(name + predictors.TRACKED_SUFFIX)
            except (ValueError, FileNotFoundError, ImportError) as err:
                print(f"{name + predictors.TRACKED_SUFFIX:<20} unavailable: {err}")
    return out


def sense_cpu_seconds(p, tracks: np.ndarray, horizon: int, interval: int = 80) -> float:
    """Median CPU time (s) of one sensing instant of ``sense`` over the instants of ``tracks``
    (I, B, H, L, 3) after the first (the first is timed again as a warm-up episode)."""
    p.reset(tracks.shape[1])
    p.sense(tracks[0], horizon)
    times = []
    for i in range(1, len(tracks)):
        t0 = time.process_time()
        p.sense(tracks[i], horizon, elapsed_steps=interval)
        times.append(time.process_time() - t0)
    return float(np.median(times))


def median_cpu_seconds(fn, repeats: int) -> float:
    """Median CPU time (s) of ``fn()`` over ``repeats`` calls, after one warm-up call
    (lazy imports, cached Koopman powers)."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return float(np.median(times))


def main(argv: list[str] | None = None) -> list[dict]:
    import json

    import torch

    import predictors
    from covert_env.config import make_config
    from predictors.training.windows import make_windows

    args = parse(argv)
    torch.set_num_threads(1)
    names = tuple(dict.fromkeys((REFERENCE,) + (args.names or tuple(predictors.available()))))
    loaded = {}
    for name in names:
        try:
            loaded[name] = predictors.get(name)
        except (ValueError, FileNotFoundError, ImportError) as err:
            print(f"{name:<20} unavailable: {err}")
            continue
        inner = getattr(loaded[name], "inner", loaded[name])
        if args.ungated and getattr(inner, "gate", None) is not None:
            import copy

            off = copy.copy(inner).set_gate(None)  # shares the network; only the gate differs
            if inner is not loaded[name]:  # NAME+tracker: the same tracker adapter around it
                wrapper = copy.copy(loaded[name])
                wrapper.inner, off = off, wrapper
            loaded[f"{name} (ungated)"] = off
    rows = []
    load_before = os.getloadavg()[0]
    print(f"{'predictor':<20} {'L':>3} {'one forecast (CPU ms)':>22} {'batched (forecasts/CPU-s)':>26} {'x ' + REFERENCE:>16}")
    for L in args.uavs:
        windows = make_windows(make_config("flocking", num_uavs=L), "test", 4, flight_steps=600)
        tracks = np.resize(windows.tracks, (args.batch,) + windows.tracks.shape[1:])
        one = tracks[0]
        reference = None
        for name, p in loaded.items():
            single = median_cpu_seconds(lambda: p.predict(one, args.horizon), args.repeats)
            batched = median_cpu_seconds(lambda: p.predict_batch(tracks, args.horizon), args.batch_repeats)
            rate = args.batch / batched
            reference = rate if name == REFERENCE else reference
            rows.append({"predictor": name, "uavs": L, "single_ms": single * 1e3, "forecasts_per_s": rate,
                         "ratio_to_constant_turn": rate / reference})
            print(f"{name:<20} {L:>3} {single * 1e3:>22.3f} {rate:>26,.0f} {rate / reference:>16.2f}")
    if args.sense:
        from predictors.training.families import simulate_flight
        from predictors.training.tracked_data import sense_flight

        print(f"{'through sense':<20} {'L':>3} {'one instant, B = ' + str(args.sense) + ' (CPU ms)':>30} {'x ' + REFERENCE:>16}")
        for L in args.uavs:
            truth = np.stack([simulate_flight("flocking", L, 2000, np.random.default_rng([5, b])) for b in range(args.sense)])
            tracks = sense_flight(truth, 80, 10, 1.0, 0.0, np.random.default_rng(6))[1]
            config = make_config("flocking", num_uavs=L, sensing_noise_m=1.0)
            reference = None
            for name, p in tracked_forms(loaded).items():
                p.for_scenario(config)
                sense_cpu_seconds(p, tracks[:4], args.horizon)  # warm-up: compiled kernels, lazy imports
                cost = sense_cpu_seconds(p, tracks, args.horizon)
                reference = cost if name == REFERENCE else reference
                rows.append({"predictor": name, "uavs": L, "sense_batch": args.sense, "sense_ms": cost * 1e3,
                             "sense_ratio_to_constant_turn": cost / reference})
                print(f"{name:<20} {L:>3} {cost * 1e3:>30.3f} {cost / reference:>16.2f}")
    load = 0.5 * (load_before + os.getloadavg()[0])
    print(f"(track {one.shape[0]} steps, horizon {args.horizon}, batch {args.batch}, one thread, CPU time; "
          f"load average {load:.1f})")
    if args.json:
        meta = {"horizon": args.horizon, "batch": args.batch, "repeats": args.repeats, "batch_repeats": args.batch_repeats,
                "threads": 1, "clock": "CPU time (time.process_time)", "load_average_1min": load}
        with open(args.json, "w") as fh:
            json.dump({"meta": meta, "rows": rows}, fh, indent=1)
    return rows


if __name__ == "__main__":
    main()
