"""CPU microseconds per env-step of ``make_vec`` at two batch sizes, as shipped and with one
part of the step taken away, to find what makes a large batch cost more per sub-env.

    python benchmarks/batch_scaling.py                                 # B = 1024 and 4096, every variant
    python benchmarks/batch_scaling.py --variants shipped,no_dense --pairs 5 --json out.json

Variants (diagnostics only: ``no_dense`` returns a wrong observation):

* ``shipped``: the env as users run it.
* ``no_dense``: the observation's (B, N, N) link-threshold matrix is allocated but never
  written (the largest array a step hands back: 10 MB at B = 4096, N = 25).
* ``short_window``: sensing every 20 steps instead of 80, so the window's thresholds and the
  observation's window blocks are a quarter the size (B = 4096 then holds what B = 1024 holds
  with the default window); more sensing instants per step, so compare it across B only.
* ``no_outputs``: neither the observation nor the info is built (the step returns empty
  dicts): the simulator's step and window builds alone.
* ``host_writes``: no simulator: a step allocates fresh arrays of the shapes and dtypes of one
  step's observation and info and fills them from a cache-resident source: what handing back
  a step's bytes costs on this host, at each B.
* ``chunked``: ``make_vec`` envs of at most 1024 sub-envs (:data:`CHUNK_ENVS`), stepped in turn
  (B = 4096: four of 1024; B = 1024: one, the shipped env): a step pipeline cut by sub-env, so
  the large batch's window rows, state and outputs are touched a small batch at a time, and the
  ratio compares B = 4096 so cut with the shipped B = 1024.

Every measurement runs in a fresh interpreter (rows measured after a large batch in the
same process run slower); the sizes and variants alternate within each pair, and a row is the
median over pairs of the median of ``--repeats`` timed runs of ``--windows`` windows of steps
after a warm-up window. The ratio is B_small's time per env-step over B_large's: at least 1
means the large batch is no slower per env-step; its interval is the 95% bootstrap interval
of the median over pairs (:func:`ratio_interval`).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

VARIANTS = ("shipped", "no_dense", "short_window", "no_outputs", "host_writes", "chunked")
CHUNK_ENVS = 1024  # the ``chunked`` variant's envs, sub-envs each


def measure(B: int, variant: str, windows: int, repeats: int, num_nodes: int, num_uavs: int) -> float:
    """Median CPU microseconds per env-step of one make_vec of B sub-envs under ``variant``."""
    import warnings

    import gymnasium as gym
    import numpy as np

    import covert_env  # noqa: F401  (registers the id)
    from covert_env import observation, simulator, vector_env
    from covert_env.config import make_config

    warnings.filterwarnings("ignore")
    extra = {}
    if variant == "no_dense":
        observation.dense_thresholds = lambda sim, out, divisor=1.0, b=None: out
    elif variant == "short_window":
        extra = {"sensing_interval": 20}
    elif variant == "no_outputs":
        vector_env.CovertCommVectorEnv._observe = lambda self: {}
        simulator.CovertSimulator.info = lambda self, b=None: {}
    elif variant == "host_writes":
        return _host_writes(B, windows, repeats, num_nodes, num_uavs)
    elif variant == "chunked":
        return _chunked(B, windows, repeats, num_nodes, num_uavs)
    elif variant != "shipped":
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    venv = gym.make_vec("covert_env:CovertComm-v0", num_envs=B, num_nodes=num_nodes, num_uavs=num_uavs,
                        max_episode_steps=None, **extra)
    venv.reset(seed=0)
    S = venv.unwrapped.config.sensing.sensing_interval
    default_window = make_config("paper").sensing.sensing_interval  # the env's default preset
    steps = windows * max(S, default_window)  # a short window times as many steps as the default one
    actions = np.random.default_rng(0).uniform(-1, 1, (8, B, num_nodes)).astype(np.float32)
    for k in range(max(S, default_window)):
        venv.step(actions[k % 8])
    times = []
    for _ in range(repeats):
        c0 = time.process_time()
        for k in range(steps):
            venv.step(actions[k % 8])
        times.append((time.process_time() - c0) / (steps * B) * 1e6)
    return statistics.median(times)


def _chunked(B: int, windows: int, repeats: int, num_nodes: int, num_uavs: int) -> float:
    """Median CPU microseconds per env-step of B sub-envs as vector envs of at most
    :data:`CHUNK_ENVS` each, stepped in turn (sub-env i of env k seeded as sub-env
    k * CHUNK_ENVS + i of one env of B)."""
    import gymnasium as gym
    import numpy as np

    import covert_env  # noqa: F401
    from covert_env.config import make_config

    b = min(B, CHUNK_ENVS)
    if B % b:
        raise ValueError(f"variant chunked needs B at most {CHUNK_ENVS} or a multiple of it, got B = {B}")
    parts = B // b
    venvs = [gym.make_vec("covert_env:CovertComm-v0", num_envs=b, num_nodes=num_nodes, num_uavs=num_uavs,
                          max_episode_steps=None) for _ in range(parts)]
    for k, venv in enumerate(venvs):
        venv.reset(seed=k * b)
    S = make_config("paper").sensing.sensing_interval
    actions = np.random.default_rng(0).uniform(-1, 1, (8, b, num_nodes)).astype(np.float32)
    for k in range(S):
        for venv in venvs:
            venv.step(actions[k % 8])
    times = []
    for _ in range(repeats):
        c0 = time.process_time()
        for k in range(windows * S):
            for venv in venvs:
                venv.step(actions[k % 8])
        times.append((time.process_time() - c0) / (windows * S * B) * 1e6)
    return statistics.median(times)


def _host_writes(B: int, windows: int, repeats: int, num_nodes: int, num_uavs: int) -> float:
    """Median CPU microseconds per sub-env of writing one step's observation and info, as fresh
    arrays of their shapes and dtypes, from a source that stays in cache (no simulator)."""
    import gymnasium as gym
    import numpy as np

    import covert_env  # noqa: F401
    from covert_env.config import make_config

    venv = gym.make_vec("covert_env:CovertComm-v0", num_envs=2, num_nodes=num_nodes, num_uavs=num_uavs,
                        max_episode_steps=None)
    venv.reset(seed=0)
    obs, *_, info = venv.step(np.zeros((2, num_nodes), np.float32))
    templates = [np.ascontiguousarray(v[:1]) for v in (*obs.values(), *info.values()) if isinstance(v, np.ndarray)]
    steps = windows * make_config("paper").sensing.sensing_interval
    for t in templates:  # warm-up: the allocator's free lists at this size
        np.empty((B,) + t.shape[1:], t.dtype)[...] = t
    times = []
    for _ in range(repeats):
        c0 = time.process_time()
        for _ in range(steps):
            handed = []
            for t in templates:
                out = np.empty((B,) + t.shape[1:], t.dtype)
                out[...] = t
                handed.append(out)
        times.append((time.process_time() - c0) / (steps * B) * 1e6)
    return statistics.median(times)


def ratio_interval(ratios: list[float], seed: int = 0) -> tuple[float, float, float]:
    """The median of per-pair ratios and its 95% bootstrap interval over pairs (a fixed seed,
    so one set of runs always prints one interval)."""
    import numpy as np

    from covert_uav.stats import bootstrap_statistic

    if not ratios:
        raise ValueError("ratio_interval needs at least one ratio, got none")
    est = bootstrap_statistic([np.array([r]) for r in ratios], np.median, np.random.default_rng(seed))
    return est.value, est.low, est.high


def _child(spec: list, args: argparse.Namespace) -> float:
    cmd = [sys.executable, os.path.abspath(__file__), "--child", json.dumps(spec), "--windows", str(args.windows),
           "--repeats", str(args.repeats), "--num-nodes", str(args.num_nodes), "--num-uavs", str(args.num_uavs)]
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p)}
    out = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if out.returncode != 0:
        raise RuntimeError(f"measurement {spec} failed:\n{out.stderr[-2000:]}")
    return float(out.stdout.split()[-1])


def _sizes(text: str) -> tuple[int, int]:
    parts = [int(x) for x in text.split(",")]
    if len(parts) != 2 or min(parts) < 1 or parts[0] >= parts[1]:
        raise argparse.ArgumentTypeError(f"--sizes must be two increasing positive ints, got {text!r}")
    return parts[0], parts[1]


def _variants(text: str) -> tuple[str, ...]:
    names = tuple(v for v in text.split(",") if v)
    bad = [v for v in names if v not in VARIANTS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"--variants must be a comma list of {VARIANTS}, got {text!r}")
    return names


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=_sizes, default=(1024, 4096), help="B_small,B_large (default 1024,4096)")
    p.add_argument("--variants", type=_variants, default=VARIANTS, help=f"comma list of {','.join(VARIANTS)}")
    p.add_argument("--pairs", type=int, default=3, help="fresh-interpreter rounds per variant and size")
    p.add_argument("--windows", type=int, default=2, help="windows of steps per timed run")
    p.add_argument("--repeats", type=int, default=3, help="timed runs per measurement")
    p.add_argument("--num-nodes", type=int, default=25)
    p.add_argument("--num-uavs", type=int, default=4)
    p.add_argument("--json", default="", help="also write the rows as JSON")
    p.add_argument("--child", default="", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    for name in ("pairs", "windows", "repeats", "num_nodes", "num_uavs"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.child:
        B, variant = json.loads(args.child)
        print(measure(B, variant, args.windows, args.repeats, args.num_nodes, args.num_uavs))
        return 0
    small, large = args.sizes
    runs: dict[str, dict[int, list[float]]] = {v: {small: [], large: []} for v in args.variants}
    for _ in range(args.pairs):
        for variant in args.variants:
            for B in (small, large):
                runs[variant][B].append(_child([B, variant], args))
    load = os.getloadavg()[0]
    print(f"us per env-step (CPU), N = {args.num_nodes}, L = {args.num_uavs}, median of {args.pairs} "
          f"fresh-interpreter runs, load {load:.1f}")
    print(f"{'variant':14s} {'B=' + str(small):>10s} {'B=' + str(large):>10s} {'ratio':>7s} {'95% interval':>16s}  "
          "per-run ratios")
    rows = []
    for variant in args.variants:
        a, b = runs[variant][small], runs[variant][large]
        ratios = [x / y for x, y in zip(a, b)]
        ratio, low, high = ratio_interval(ratios)
        row = {"variant": variant, "small": small, "large": large, "us_small": statistics.median(a),
               "us_large": statistics.median(b), "ratio": ratio, "ratio_low": low, "ratio_high": high,
               "ratios": ratios, "runs_small": a, "runs_large": b}
        rows.append(row)
        print(f"{variant:14s} {row['us_small']:10.3f} {row['us_large']:10.3f} {ratio:7.3f} "
              f"{f'[{low:.3f}, {high:.3f}]':>16s}  " + " ".join(f"{r:.3f}" for r in ratios))
    if args.json:
        from predictors.learned.fileio import atomic_write

        payload = {"command": ["python", "benchmarks/batch_scaling.py", *(argv or sys.argv[1:])],
                   "load_average_1min": load, "rows": rows}
        atomic_write(args.json, lambda fh: fh.write(json.dumps(payload, indent=1).encode()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
