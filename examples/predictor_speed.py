"""Forecast speed of every registered predictor on one CPU thread (torch, BLAS and OpenMP all set to 1).

Prints, per predictor, the median latency of one 80-step forecast of a 4-UAV
swarm (10-step track) and the throughput of batched forecasts::

    python examples/predictor_speed.py            # all predictors
    python examples/predictor_speed.py --batch 1000 --repeats 300 gkae kae
    python examples/predictor_speed.py --json docs/results/predictor_speed.json   # also as JSON (README)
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
from predictors.data import make_windows


@dataclass(frozen=True)
class Args:
    names: tuple[str, ...] = ()  # predictors to time (default: all registered)
    horizon: int = 80  # forecast steps
    repeats: int = 300  # single forecasts timed (median reported)
    batch: int = 1000  # swarms per batched call
    batch_repeats: int = 5  # batched calls timed (median reported)
    json: str | None = None  # also write the results to this JSON file


def parse() -> Args:
    d = Args()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("names", nargs="*", help="predictor names (default: all registered)")
    p.add_argument("--horizon", type=int, default=d.horizon)
    p.add_argument("--repeats", type=int, default=d.repeats)
    p.add_argument("--batch", type=int, default=d.batch)
    p.add_argument("--batch-repeats", type=int, default=d.batch_repeats)
    p.add_argument("--json", default=None, help="also write the results to this JSON file")
    a = p.parse_args()
    return Args(tuple(a.names), a.horizon, a.repeats, a.batch, a.batch_repeats, a.json)


def median_seconds(fn, repeats: int) -> float:
    fn()  # warm-up: lazy imports, cached Koopman powers
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    args = parse()
    torch.set_num_threads(1)
    windows = make_windows("flocking", "test", 4, flight_steps=600)
    tracks = np.resize(windows.tracks, (args.batch,) + windows.tracks.shape[1:])
    one = tracks[0]
    names = args.names or tuple(predictors.available())
    print(f"{'predictor':<20} {'single forecast (ms)':>21} {'batched (forecasts/s)':>22}")
    rows = []
    for name in names:
        try:
            p = predictors.get(name)
        except (ValueError, FileNotFoundError, ImportError) as err:
            print(f"{name:<20} unavailable: {err}")
            continue
        single = median_seconds(lambda: p.predict(one, args.horizon), args.repeats)
        batched = median_seconds(lambda: p.predict_batch(tracks, args.horizon), args.batch_repeats)
        print(f"{name:<20} {single * 1e3:>21.3f} {args.batch / batched:>22,.0f}")
        rows.append({"predictor": name, "single_ms": single * 1e3, "batched_per_s": args.batch / batched})
    print(f"(L = {one.shape[1]} UAVs, track {one.shape[0]} steps, horizon {args.horizon}, batch {args.batch}, torch threads 1)")
    if args.json:
        import json
        from pathlib import Path

        payload = {"uavs": int(one.shape[1]), "track_length": int(one.shape[0]), "horizon": args.horizon,
                   "batch": args.batch, "repeats": args.repeats, "batch_repeats": args.batch_repeats, "rows": rows}
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(payload, indent=2) + "\n")


if __name__ == "__main__":
    main()
