"""Env-steps per second of the batch-first core through each environment, with PettingZoo
MPE's simple_spread measured in the same run for reference. One thread.

    python benchmarks/throughput.py                   # the full table (a few minutes)
    python benchmarks/throughput.py --quick           # seconds: a smoke run
    python benchmarks/throughput.py --backend numpy   # the numpy reference kernels
    python benchmarks/throughput.py --json out.json   # also write the rows as JSON
    python benchmarks/throughput.py --sizes 1024x25x4,4096x25x4,256x100x8   # these make_vec rows only
    python benchmarks/throughput.py --json out.json --before old.json --before-label 4680934
        # ... with the rows of an earlier commit's run (this script, same session) for the ratio

Rows: the native vector env (``gymnasium.make_vec``) at B = 1 .. 4096 sub-envs with
N = 25 nodes, L = 4 UAVs, at B = 1, 256 with N = 100, L = 8 and at B = 1, 8 with
N = 400, L = 8; the single Gymnasium env (``gym.make``, with its wrappers); the
PettingZoo parallel env. Each rate is the median of ``--repeats`` timed runs, each of
at least two sensing windows (so window building is included), random actions drawn
in advance. Also given: memory held per sub-env (window, trajectory and observation
blocks, MB) and the time of one ``reset`` of the whole batch. Wall-clock rates are what
a user sees; the CPU-time rate (``time.process_time``) is less sensitive to other load
on a shared machine, so the ratio to simple_spread is taken of CPU-time rates; the load
average is printed with the table. The compiled kernels' first-call compile time (an
empty numba cache) and the load time of a second process (the cache filled) are
measured in fresh interpreters, and every row is measured in a fresh interpreter of its own (a
row measured after the large batches in the same process ran about half as fast).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one thread, before numpy loads BLAS
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import importlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from dataclasses import asdict, dataclass  # noqa: E402

import numpy as np  # noqa: E402


@dataclass(frozen=True)
class Args:
    repeats: int = 3
    quick: bool = False
    backend: str = "numba"
    json: str = ""
    before: str = ""  # a JSON file this script wrote for an earlier commit, in the same session
    before_label: str = ""
    sizes: str = ""  # "BxNxL,...": only these make_vec rows (and the reference), no compile or small-env rows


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


def vector_row(B: int, N: int, L: int, windows: int, repeats: int, backend: str) -> Row:
    import gymnasium as gym

    venv = gym.make_vec("covert_env:CovertComm-v0", num_envs=B, num_nodes=N, num_uavs=L, max_episode_steps=None,
                        backend=backend)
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


def gym_row(steps: int, repeats: int, backend: str) -> Row:
    import gymnasium as gym

    env = gym.make("covert_env:CovertComm-v0", max_episode_steps=10**9, backend=backend)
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


def simple_spread():
    """mpe2's simple_spread module under whichever version suffix it has (v3 until mpe2 1.1,
    v4 since 1.2), or a sentence saying why there is none."""
    try:
        mpe2 = importlib.import_module("mpe2")
    except ImportError:
        return "mpe2 is not installed (pip install mpe2): no reference row"
    import pkgutil

    names = sorted((m.name for m in pkgutil.iter_modules(mpe2.__path__) if m.name.startswith("simple_spread_v")),
                   key=lambda name: int(name.rsplit("_v", 1)[1]))
    if not names:
        return f"mpe2 {getattr(mpe2, '__version__', '')} has no simple_spread_v* module: no reference row"
    return importlib.import_module(f"mpe2.{names[-1]}")


_COMPILE_PROBE = ("import time, covert_env; t = time.process_time(); import covert_env._numba_kernels; "
                  "print(time.process_time() - t)")


def compile_seconds() -> dict[str, float]:
    """CPU seconds to import the compiled kernels (numba included) in a fresh interpreter
    that has imported covert_env: with an empty numba cache (the first call's compile) and
    again with the cache it filled (a second process)."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p)
        times = [float(subprocess.run([sys.executable, "-c", _COMPILE_PROBE], env=env, capture_output=True,
                                      text=True, check=True).stdout.split()[-1]) for _ in range(2)]
    return {"first_s": times[0], "cached_s": times[1]}


def measure_row(spec: list, args: Args) -> Row | str:
    """One row of the table, named by ``spec``: ["spread"], ["vector", B, N, L], ["gym"] or
    ["parallel"] (a str when mpe2's reference is missing)."""
    import covert_env

    warnings.filterwarnings("ignore")
    windows, steps = (1, 200) if args.quick else (2, 2000)
    kind = spec[0]
    if kind == "spread":
        spread = simple_spread()
        if isinstance(spread, str):
            return spread
        return parallel_row(lambda: spread.parallel_env(max_cycles=10**9), f"mpe2 {spread.__name__[5:]}",
                            "N=3 agents", steps, args.repeats, discrete=True)
    if kind == "vector":
        return vector_row(*spec[1:], windows, args.repeats, args.backend)
    if kind == "gym":
        return gym_row(steps, args.repeats, args.backend)
    return parallel_row(lambda: covert_env.parallel_env(max_cycles=10**9, backend=args.backend), "parallel_env",
                        "N=25, L=4", steps, args.repeats)


def _row_in_fresh_process(spec: list, args: Args) -> Row | str:
    """measure_row in a new interpreter: a row measured after the large batches in the same
    process ran about half as fast (the single and parallel env rows), so every row starts clean."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p)}
    cmd = [sys.executable, os.path.abspath(__file__), "--row", json.dumps(spec), "--repeats", str(args.repeats),
           "--backend", args.backend] + ["--quick"] * args.quick
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1]
    value = json.loads(out)
    return value if isinstance(value, str) else Row(**value)


def main(args: Args) -> list[Row]:
    sizes = [(1, 25, 4), (32, 25, 4), (256, 25, 4), (1024, 25, 4), (4096, 25, 4), (1, 100, 8), (256, 100, 8),
             (1, 400, 8), (8, 400, 8)]
    if args.quick:
        sizes = [(1, 25, 4), (32, 25, 4), (1, 100, 8)]
    small = [["gym"], ["parallel"]]
    if args.sizes:
        sizes, small = [tuple(int(v) for v in size.split("x")) for size in args.sizes.split(",")], []
    compile_s = compile_seconds() if args.backend == "numba" and not args.sizes else {}
    rows: list[Row] = []
    for spec in [["spread"]] + [["vector", *size] for size in sizes] + small:
        row = _row_in_fresh_process(spec, args)
        if isinstance(row, str):
            print(row)
        else:
            rows.append(row)
    ref = rows[0].cpu_env_steps_per_s if rows and rows[0].env.startswith("mpe2") else math.nan
    load = os.getloadavg()[0]
    print(f"\nenv-steps/s, one thread, {args.backend} kernels, median of {args.repeats} runs; load average {load:.1f}")
    if compile_s:
        print(f"compiled kernels: {compile_s['first_s']:.1f} CPU s to compile in a first process, "
              f"{compile_s['cached_s']:.2f} CPU s to load from the cache in a second")
    print(f"{'environment':24s} {'size':11s} {'wall':>9s} {'cpu':>9s} {'x spread':>9s} {'MB/env':>7s} {'reset s':>8s}")
    for r in rows:
        print(f"{r.env:24s} {r.size:11s} {r.env_steps_per_s:9.0f} {r.cpu_env_steps_per_s:9.0f} "
              f"{r.cpu_env_steps_per_s / ref:9.1f} {r.mb_per_env:7.3f} {r.reset_s:8.3f}")
    if args.json:
        payload = {"load_average": load, "backend": args.backend, "repeats": args.repeats, "compile": compile_s,
                   "rows": [asdict(r) for r in rows]}
        if args.before:
            with open(args.before) as fh:
                earlier = json.load(fh)
            payload["before"] = {"label": args.before_label or args.before, "load_average": earlier["load_average"],
                                 "compile": earlier.get("compile") or {}, "rows": earlier["rows"]}
        with open(args.json, "w") as fh:
            json.dump(payload, fh, indent=1)
    return rows


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=Args.repeats, help="timed runs per row (median)")
    parser.add_argument("--quick", action="store_true", help="a few small rows, for a smoke test")
    parser.add_argument("--backend", choices=("numba", "numpy"), default=Args.backend,
                        help="the step's kernels: compiled, or the numpy reference")
    parser.add_argument("--json", default="", help="also write the rows to this JSON file")
    parser.add_argument("--before", default="", help="with --json: embed this earlier run's JSON (another commit, "
                        "same session) for a before/after ratio")
    parser.add_argument("--before-label", default="", help="what --before measured (e.g. a commit)")
    parser.add_argument("--sizes", default="", help="only these make_vec rows, BxNxL comma-separated (e.g. "
                        "1024x25x4,256x100x8), with the reference row; no compile or single/parallel rows")
    parser.add_argument("--row", default="", help=argparse.SUPPRESS)  # internal: measure one row, print it as JSON
    ns = parser.parse_args()
    if ns.row:
        one = measure_row(json.loads(ns.row), Args(repeats=ns.repeats, quick=ns.quick, backend=ns.backend))
        print(json.dumps(one if isinstance(one, str) else asdict(one)))
        sys.exit(0)
    main(Args(repeats=ns.repeats, quick=ns.quick, backend=ns.backend, json=ns.json, before=ns.before,
              before_label=ns.before_label, sizes=ns.sizes))
