"""Steps per CPU-second of the small cases: the single Gymnasium env (``gym.make``, with its
wrappers; Dict and flat observations) and the PettingZoo parallel env, default settings
(``paper`` preset, ``constant_velocity`` through the tracker, numba kernels), one thread.

    python benchmarks/small_env_speed.py                                  # this checkout
    python benchmarks/small_env_speed.py --base /tmp/main --label main    # ... and another, interleaved
    python benchmarks/small_env_speed.py --repeats 1 --steps 200          # seconds: a smoke run

Each measurement is a fresh interpreter (``PYTHONPATH`` set to the checkout, so that
checkout's package is imported): reset, 80 warm-up steps, then ``--steps`` steps timed in
CPU time (``time.process_time``; sensing windows included, random actions drawn in advance).
With ``--base`` the two checkouts alternate within every repeat, so both see the same
machine; the table gives the median of ``--repeats`` and the ratio of the medians. The load
average is printed with the table. ``--json`` writes the rows."""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: case -> the code run in a fresh interpreter; it prints CPU steps per second
CASES = {
    "gym.make, Dict obs": "gym",
    "gym.make, flat obs": "flat",
    "parallel_env": "parallel",
}

_PROBE = r"""
import os, sys, time, warnings
os.environ["OMP_NUM_THREADS"] = "1"
warnings.filterwarnings("ignore")
import numpy as np
kind, steps = sys.argv[1], int(sys.argv[2])
if kind in ("gym", "flat"):
    import gymnasium as gym
    env = gym.make("covert_env:CovertComm-v0", max_episode_steps=10**9, flatten_observation=kind == "flat")
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps + 80, 25)).astype(np.float32)
    step = lambda k: env.step(actions[k])
else:
    import covert_env
    env = covert_env.parallel_env(max_cycles=10**9)
    env.reset(seed=0)
    rows = np.random.default_rng(0).uniform(-1, 1, (steps + 80, 25, 1)).astype(np.float32)
    table = [dict(zip(env.possible_agents, row)) for row in rows]
    step = lambda k: env.step(table[k])
for k in range(80):
    step(k)
c0 = time.process_time()
for k in range(80, steps + 80):
    step(k)
print(steps / (time.process_time() - c0))
"""


def measure(checkout: str, kind: str, steps: int) -> float:
    env = {**os.environ, "PYTHONPATH": checkout, "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", _PROBE, kind, str(steps)], env=env, cwd=checkout,
                         capture_output=True, text=True, check=True)
    return float(out.stdout.split()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=4000, help="timed steps per measurement (80 per sensing window)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--base", default="", help="another checkout to measure interleaved with this one")
    parser.add_argument("--label", default="base", help="the other checkout's name in the table")
    parser.add_argument("--json", default="", help="write the rows to this file")
    args = parser.parse_args()
    checkouts = {"this": ROOT} if not args.base else {args.label: os.path.abspath(args.base), "this": ROOT}
    rates: dict[tuple[str, str], list[float]] = {}
    loads = [os.getloadavg()[0]]
    for _ in range(args.repeats):
        for case, kind in CASES.items():
            for name, path in checkouts.items():
                rates.setdefault((case, name), []).append(measure(path, kind, args.steps))
        loads.append(os.getloadavg()[0])
    names = list(checkouts)
    print(f"\nsteps per CPU-second, one thread, median of {args.repeats} (interleaved); "
          f"load average {min(loads):.1f}-{max(loads):.1f}")
    head = "".join(f"{n:>12s}" for n in names) + (f"{'ratio':>8s}" if len(names) == 2 else "")
    print(f"{'environment':22s}{head}")
    rows = []
    for case in CASES:
        medians = [statistics.median(rates[(case, n)]) for n in names]
        ratio = medians[-1] / medians[0] if len(names) == 2 else None
        print(f"{case:22s}" + "".join(f"{m:12,.0f}" for m in medians) + (f"{ratio:8.2f}x" if ratio else ""))
        rows.append({"env": case, **{f"cpu_steps_per_s_{n}": m for n, m in zip(names, medians)},
                     **({"ratio": ratio} if ratio else {}),
                     "runs": {n: rates[(case, n)] for n in names}})
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"load_average": [min(loads), max(loads)], "steps": args.steps, "repeats": args.repeats,
                       "labels": names, "rows": rows}, f, indent=2)
            f.write("\n")


if __name__ == "__main__":
    main()
