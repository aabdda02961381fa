"""Env-steps per second of the batch-first core through each environment, with PettingZoo
MPE's simple_spread measured in the same run for reference. One thread.

    python benchmarks/throughput.py                 # the full table (a few minutes)
    python benchmarks/throughput.py --quick         # seconds: a smoke run
    python benchmarks/throughput.py --json out.json # also write the rows as JSON

Rows: the native vector env (``gymnasium.make_vec``) at B = 1, 32, 256, 1024, 4096
sub-envs with N = 25 nodes, L = 4 UAVs, and B = 1, 256 at N = 100, L = 8; the
single Gymnasium env (``gym.make``, with its wrappers); the PettingZoo parallel env.
Each rate is the median of ``--repeats`` timed runs, each of at least two sensing
windows (so window building is included), random actions drawn in advance. Also
given: memory held per sub-env (window and trajectory buffers, MB) and the time
of one ``reset`` of the whole batch. Wall-clock rates are what a user sees; the
CPU-time rate (``time.process_time``) is less sensitive to other load on a shared
machine; the load average is printed with the table.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one thread, before numpy loads BLAS
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from dataclasses import asdict, dataclass  # noqa: E402

import numpy as np  # noqa: E402


@dataclass(frozen=True)
class Args:
    repeats: int = 3
    quick: bool = False
    json: str = ""


@dataclass
class Row:
    env: str
    size: str
    env_steps_per_s: float
    cpu_env_steps_per_s: float
    mb_per_env: float = float("nan")
    reset_s: float = float("nan")


def _median_rate(run, repeats: int) -> tuple[float, float]:
    wall, cpu = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        steps = run()
        wall.append(steps / (time.perf_counter() - w0))
        cpu.append(steps / max(time.process_time() - c0, 1e-9))
    return statistics.median(wall), statistics.median(cpu)


def vector_row(B: int, N: int, L: int, windows: int, repeats: int) -> Row:
    import gymnasium as gym

    venv = gym.make_vec("covert_env:CovertComm-v0", num_envs=B, num_nodes=N, num_uavs=L, max_episode_steps=None)
    t0 = time.perf_counter()
    venv.reset(seed=0)
    reset_s = time.perf_counter() - t0
    S = venv.unwrapped.config.sensing.sensing_interval
    calls = windows * S
    actions = np.random.default_rng(0).uniform(-1, 1, (8, B, N)).astype(np.float32)

    def run() -> int:
        for k in range(calls):
            venv.step(actions[k % 8])
        return calls * B

    wall, cpu = _median_rate(run, repeats)
    mb = venv.unwrapped.nbytes_per_env / 1e6
    return Row(f"make_vec, B={B}", f"N={N}, L={L}", wall, cpu, mb, reset_s)


def gym_row(steps: int, repeats: int) -> Row:
    import gymnasium as gym

    env = gym.make("covert_env:CovertComm-v0", max_episode_steps=10**9)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 25)).astype(np.float32)

    def run() -> int:
        for k in range(steps):
            env.step(actions[k])
        return steps

    wall, cpu = _median_rate(run, repeats)
    return Row("gym.make (single env)", "N=25, L=4", wall, cpu)


def parallel_row(make, name: str, size: str, steps: int, repeats: int, discrete: bool = False) -> Row:
    env = make()
    env.reset(seed=0)
    agents = list(env.possible_agents)
    rng = np.random.default_rng(0)
    if discrete:  # simple_spread: Discrete(5) actions
        table = [dict(zip(agents, map(int, row))) for row in rng.integers(0, 5, size=(steps, len(agents)))]
    else:
        table = [dict(zip(agents, row)) for row in rng.uniform(-1, 1, (steps, len(agents), 1)).astype(np.float32)]

    def run() -> int:
        for k in range(steps):
            env.step(table[k])
            if not env.agents:
                env.reset()
        return steps

    wall, cpu = _median_rate(run, repeats)
    return Row(name, size, wall, cpu)


def main(args: Args) -> list[Row]:
    import covert_env

    warnings.filterwarnings("ignore")
    windows = 1 if args.quick else 2
    steps = 200 if args.quick else 2000
    sizes = [(1, 25, 4), (32, 25, 4), (256, 25, 4), (1024, 25, 4), (4096, 25, 4), (1, 100, 8), (256, 100, 8)]
    if args.quick:
        sizes = [(1, 25, 4), (32, 25, 4), (1, 100, 8)]
    rows: list[Row] = []
    try:
        from mpe2 import simple_spread_v3

        rows.append(parallel_row(lambda: simple_spread_v3.parallel_env(max_cycles=10**9), "mpe2 simple_spread_v3",
                                 "N=3 agents", steps, args.repeats, discrete=True))
    except ImportError:
        print("mpe2 is not installed (pip install mpe2): no reference row")
    for B, N, L in sizes:
        rows.append(vector_row(B, N, L, windows, args.repeats))
    rows.append(gym_row(steps, args.repeats))
    rows.append(parallel_row(lambda: covert_env.parallel_env(max_cycles=10**9), "parallel_env", "N=25, L=4",
                             steps, args.repeats))
    ref = rows[0].env_steps_per_s if rows and rows[0].env.startswith("mpe2") else float("nan")
    print(f"\nenv-steps/s, one thread, median of {args.repeats} runs; load average {os.getloadavg()[0]:.1f}")
    print(f"{'environment':24s} {'size':11s} {'wall':>9s} {'cpu':>9s} {'x spread':>9s} {'MB/env':>7s} {'reset s':>8s}")
    for r in rows:
        print(f"{r.env:24s} {r.size:11s} {r.env_steps_per_s:9.0f} {r.cpu_env_steps_per_s:9.0f} "
              f"{r.env_steps_per_s / ref:9.1f} {r.mb_per_env:7.3f} {r.reset_s:8.3f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"load_average": os.getloadavg()[0], "rows": [asdict(r) for r in rows]}, fh, indent=1)
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=Args.repeats, help="timed runs per row (median)")
    parser.add_argument("--quick", action="store_true", help="a few small rows, for a smoke test")
    parser.add_argument("--json", default="", help="also write the rows to this JSON file")
    ns = parser.parse_args()
    main(Args(repeats=ns.repeats, quick=ns.quick, json=ns.json))
