"""The fading draws: numpy's float32 exponential draws against the compiled ones
(covert_env._numba_random, the same numbers), one thread, and the throughput rows they
feed against another checkout, interleaved in fresh interpreters.

    python benchmarks/draw_speed.py                            # draws per second, numpy vs compiled
    python benchmarks/draw_speed.py --base /tmp/draws-base     # ... and the rows of both checkouts, interleaved

The micro-benchmark draws ``--draws`` float32 values from each of ``--generators``
generators (the window build's pattern: one stream per sub-env), numpy's
``standard_exponential(out=..., dtype=np.float32)`` per generator against one call of the
compiled ``fill``; medians of ``--repeats`` interleaved runs in CPU time. With ``--base``,
each of ``--pairs`` rounds runs every row (``make_vec`` B = 1024 and 4096 at N = 25, L = 4;
B = 256 at N = 100, L = 8) once per checkout, each in a fresh interpreter through that
checkout's own ``benchmarks/throughput.py --row``; the medians of CPU-time env-steps/s and
of the reset's wall time are printed with their ratio (this checkout / base) and the load.
``--compile`` also times the compiled kernels' import with an empty numba cache and again
cached, for both checkouts (as ``throughput.py`` does).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROWS = ([1024, 25, 4], [4096, 25, 4], [256, 100, 8])
_COMPILE_PROBE = ("import time, covert_env; t = time.process_time(); import covert_env._numba_kernels; "
                  "print(time.process_time() - t)")


def draw_rates(generators: int, draws: int, repeats: int) -> dict[str, float]:
    """Median ns per draw (CPU time) of numpy's draws and of the compiled ones."""
    from covert_env import _numba_random

    rngs = [np.random.default_rng(b) for b in range(generators)]
    addresses = _numba_random.state_addresses(rngs)
    out = np.empty((generators, draws), dtype=np.float32)

    def numpy_draws():
        for b, rng in enumerate(rngs):
            rng.standard_exponential(out=out[b], dtype=np.float32)

    runs = {"numpy": (numpy_draws, []), "compiled": (lambda: _numba_random.fill(addresses, out), [])}
    for _ in range(repeats):
        for fn, times in runs.values():
            t0 = time.process_time()
            fn()
            times.append((time.process_time() - t0) / out.size * 1e9)
    return {name: statistics.median(times) for name, (_, times) in runs.items()}


def _row(checkout: str, spec: list) -> dict:
    env = {**os.environ, "PYTHONPATH": checkout}
    cmd = [sys.executable, os.path.join(checkout, "benchmarks", "throughput.py"), "--row", json.dumps(["vector", *spec])]
    out = subprocess.run(cmd, env=env, cwd=checkout, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def compile_seconds(checkout: str) -> tuple[float, float]:
    """CPU s to import the compiled kernels with an empty numba cache, then cached."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONPATH": checkout}
        first, cached = (float(subprocess.run([sys.executable, "-c", _COMPILE_PROBE], env=env, cwd=checkout,
                                              capture_output=True, text=True, check=True).stdout.split()[-1])
                         for _ in range(2))
    return first, cached


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generators", type=int, default=256)
    parser.add_argument("--draws", type=int, default=8 * 300, help="draws per generator and run")
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--base", default="", help="another checkout (e.g. a detached worktree of main)")
    parser.add_argument("--pairs", type=int, default=3, help="with --base: rounds of interleaved rows")
    parser.add_argument("--compile", action="store_true", help="also time the kernels' compile (both checkouts)")
    args = parser.parse_args()
    for name, value in (("--generators", args.generators), ("--draws", args.draws), ("--repeats", args.repeats),
                        ("--pairs", args.pairs)):
        if value < 1:
            raise SystemExit(f"{name} must be a positive int, got {value}")
    if args.base and not os.path.isfile(os.path.join(args.base, "benchmarks", "throughput.py")):
        raise SystemExit(f"--base {args.base!r} is not a checkout of this project (no benchmarks/throughput.py)")
    rates = draw_rates(args.generators, args.draws, args.repeats)
    print(f"float32 exponential draws, {args.generators} generators x {args.draws}, one thread, median of "
          f"{args.repeats}; load average {os.getloadavg()[0]:.1f}")
    for name, ns in rates.items():
        print(f"  {name:9s} {ns:6.2f} ns a draw  {1e3 / ns:7.1f} M draws/s")
    print(f"  compiled / numpy speed: {rates['numpy'] / rates['compiled']:.2f}x")
    checkouts = {"this": ROOT, "base": os.path.abspath(args.base)} if args.base else {}
    if args.compile:
        for label, path in (checkouts or {"this": ROOT}).items():
            first, cached = compile_seconds(path)
            print(f"compile ({label}): {first:.1f} CPU s with an empty cache, {cached:.2f} CPU s cached")
    if not checkouts:
        return
    results = {(label, tuple(spec)): [] for label in checkouts for spec in ROWS}
    loads = []
    for _ in range(args.pairs):
        for spec in ROWS:
            for label, path in checkouts.items():
                results[(label, tuple(spec))].append(_row(path, spec))
                loads.append(os.getloadavg()[0])
    print(f"\nrows, {args.pairs} interleaved fresh-process runs per checkout (base: {args.base}); "
          f"load average {min(loads):.1f}-{max(loads):.1f}")
    print(f"{'row':22s} {'this cpu/s':>11s} {'base cpu/s':>11s} {'ratio':>6s} {'this reset':>11s} "
          f"{'base reset':>11s} {'faster':>6s}")
    for spec in ROWS:
        this, base = results[("this", tuple(spec))], results[("base", tuple(spec))]
        rate = [statistics.median(r["cpu_env_steps_per_s"] for r in rows) for rows in (this, base)]
        reset = [statistics.median(r["reset_s"] for r in rows) for rows in (this, base)]
        print(f"B={spec[0]}, N={spec[1]}, L={spec[2]:<6d} {rate[0]:11,.0f} {rate[1]:11,.0f} {rate[0] / rate[1]:6.2f} "
              f"{reset[0]:10.3f}s {reset[1]:10.3f}s {reset[1] / reset[0]:6.2f}")
        print(f"{'':22s} runs: {[round(r['cpu_env_steps_per_s']) for r in this]} vs "
              f"{[round(r['cpu_env_steps_per_s']) for r in base]}")


if __name__ == "__main__":
    main()
