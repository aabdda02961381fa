"""Forecast speed of every registered predictor on one CPU thread (torch, BLAS and OpenMP all set to 1).

Prints, per predictor and swarm size, the median latency of one 80-step
forecast (10-step track) and the throughput of batched forecasts, with
constant turn timed in the same run as the reference::

    python benchmarks/predictor_speed.py                       # all predictors, 4 and 8 UAVs
    python benchmarks/predictor_speed.py --uavs 4,8 --json speed.json gkae kae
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
import torch

import predictors
from predictors.training.windows import make_windows


@dataclass(frozen=True)
class Args:
    names: tuple[str, ...] = ()  # predictors to time (default: all registered)
    horizon: int = 80  # forecast steps
    repeats: int = 300  # single forecasts timed (median reported)
    batch: int = 1000  # swarms per batched call
    batch_repeats: int = 5  # batched calls timed (median reported)
    uavs: tuple[int, ...] = (4, 8)  # swarm sizes (flocking preset with num_uavs = L)
    json: str = ""  # also write the rows to this JSON file


def parse() -> Args:
    d = Args()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("names", nargs="*", help="predictor names (default: all registered)")
    p.add_argument("--horizon", type=int, default=d.horizon)
    p.add_argument("--repeats", type=int, default=d.repeats)
    p.add_argument("--batch", type=int, default=d.batch)
    p.add_argument("--batch-repeats", type=int, default=d.batch_repeats)
    p.add_argument("--uavs", default="4,8", help="comma-separated swarm sizes (default 4,8)")
    p.add_argument("--json", default="", help="also write the rows to this JSON file")
    a = p.parse_args()
    uavs = tuple(int(x) for x in a.uavs.split(",") if x.strip())
    return Args(tuple(a.names), a.horizon, a.repeats, a.batch, a.batch_repeats, uavs, a.json)


def median_seconds(fn, repeats: int) -> float:
    fn()  # warm-up: lazy imports, cached Koopman powers
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    import json

    from covert_env.config import make_config

    args = parse()
    torch.set_num_threads(1)
    names = args.names or tuple(predictors.available())
    loaded = {}
    for name in names:
        try:
            loaded[name] = predictors.get(name)
        except (ValueError, FileNotFoundError, ImportError) as err:
            print(f"{name:<20} unavailable: {err}")
    rows = []
    print(f"{'predictor':<20} {'L':>3} {'single forecast (ms)':>21} {'batched (forecasts/s)':>22}")
    for L in args.uavs:
        windows = make_windows(make_config("flocking", num_uavs=L), "test", 4, flight_steps=600)
        tracks = np.resize(windows.tracks, (args.batch,) + windows.tracks.shape[1:])
        one = tracks[0]
        for name, p in loaded.items():
            single = median_seconds(lambda: p.predict(one, args.horizon), args.repeats)
            batched = median_seconds(lambda: p.predict_batch(tracks, args.horizon), args.batch_repeats)
            rows.append({"predictor": name, "uavs": L, "single_ms": single * 1e3, "forecasts_per_s": args.batch / batched})
            print(f"{name:<20} {L:>3} {single * 1e3:>21.3f} {args.batch / batched:>22,.0f}")
    print(f"(track {one.shape[0]} steps, horizon {args.horizon}, batch {args.batch}, torch threads 1)")
    if args.json:
        meta = {"horizon": args.horizon, "batch": args.batch, "repeats": args.repeats, "threads": 1,
                "load_average_1min": os.getloadavg()[0]}
        with open(args.json, "w") as fh:
            json.dump({"meta": meta, "rows": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
