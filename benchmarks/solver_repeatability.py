"""Do the MILP controllers give the same actions on an idle and on a loaded machine?

Runs each controller over the same seeded episode twice, once idle and once
while ``--burners`` processes spin the CPU, and prints a table: a SHA-256 of
every action of the episode (bit for bit), whether the two runs agree, and
the median decision time of each. The default limits (a branch-and-bound node
budget) must agree; a wall-clock ``time_limit_s`` near the solve time shows
what load does to an answer that depends on the clock.

``--budget-nodes N`` adds a second table: how long two_way's ``predict`` takes
against a wall-clock ``time_limit_s`` on an N-node network, where HiGHS alone
would overrun (its set-up before the first node does not look at the clock)::

    python benchmarks/solver_repeatability.py
    python benchmarks/solver_repeatability.py --steps 400 --preset hard_flocking --burners 4
    python benchmarks/solver_repeatability.py --steps 0 --budget-nodes 120
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import hashlib
import multiprocessing
import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

import baselines

#: (row label, controller, options)
SETTINGS = (
    ("two_way (node_limit, default)", "two_way", {}),
    ("covert_first (node_limit, default)", "covert_first", {}),
    ("two_way time_limit_s=0.03", "two_way", {"time_limit_s": 0.03}),
)


@dataclass(frozen=True)
class Args:
    preset: str = "hard"
    predictor: str = "constant_velocity"
    steps: int = 200  # steps of the episode
    seed: int = 0
    burners: int = 0  # CPU-spinning processes during the loaded run (0: one per core)
    budget_nodes: int = 0  # N for the time_limit_s table (0: no table)
    budget_calls: int = 3  # predict calls timed per limit


def parse() -> Args:
    d = Args()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default=d.preset)
    p.add_argument("--predictor", default=d.predictor)
    p.add_argument("--steps", type=int, default=d.steps)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--burners", type=int, default=d.burners)
    p.add_argument("--budget-nodes", type=int, default=d.budget_nodes)
    p.add_argument("--budget-calls", type=int, default=d.budget_calls)
    return Args(**vars(p.parse_args()))


def episode(args: Args, name: str, options: dict) -> tuple[str, float]:
    """(SHA-256 of every action, median decision time in ms) for one seeded episode."""
    env = gym.make("covert_env:CovertComm-v0", preset=args.preset, predictor=args.predictor)
    ctrl = baselines.get(name, env.unwrapped.config, **options)
    obs, _ = env.reset(seed=args.seed)
    digest, times = hashlib.sha256(), []
    for _ in range(args.steps):
        start = time.perf_counter()
        action, _ = ctrl.predict(obs)
        times.append(time.perf_counter() - start)
        digest.update(np.ascontiguousarray(action).tobytes())
        obs, *_ = env.step(action)
    return digest.hexdigest()[:16], 1e3 * float(np.median(times))


def _spin() -> None:
    while True:
        pass


def budget_table(args: Args, limits=(0.2, 0.5, 1.0, 2.0)) -> list[dict]:
    """Wall-clock time of two_way's predict against its time_limit_s on one observation."""
    env = gym.make("covert_env:CovertComm-v0", preset=args.preset, predictor="oracle", num_nodes=args.budget_nodes)
    obs, _ = env.reset(seed=args.seed)
    rows = []
    print(f"\ntwo_way, {args.preset}, N = {args.budget_nodes}: seconds per predict call against time_limit_s\n")
    print("| time_limit_s | median s | max s | max / limit | optimal |")
    print("|---|---|---|---|---|")
    for limit in limits:
        ctrl = baselines.get("two_way", env.unwrapped.config, time_limit_s=limit)
        times = []
        for _ in range(args.budget_calls):
            start = time.perf_counter()
            ctrl.predict(obs)
            times.append(time.perf_counter() - start)
        rows.append({"time_limit_s": limit, "median_s": float(np.median(times)), "max_s": max(times)})
        print(f"| {limit} | {np.median(times):.3f} | {max(times):.3f} | {max(times) / limit:.3f} | {ctrl.last_optimal} |")
    return rows


def main(args: Args) -> list[dict]:
    if args.steps <= 0:
        return budget_table(args) if args.budget_nodes else []
    idle = {label: episode(args, name, options) for label, name, options in SETTINGS}
    burners = [multiprocessing.Process(target=_spin, daemon=True) for _ in range(args.burners or os.cpu_count() or 1)]
    for b in burners:
        b.start()
    try:
        loaded = {label: episode(args, name, options) for label, name, options in SETTINGS}
    finally:
        for b in burners:
            b.kill()
            b.join()
    rows = []
    print(f"{args.preset}, {args.predictor}, seed {args.seed}, {args.steps} steps, {len(burners)} burners\n")
    print("| controller | idle actions | loaded actions | identical | idle ms | loaded ms |")
    print("|---|---|---|---|---|---|")
    for label, _, _ in SETTINGS:
        (h0, t0), (h1, t1) = idle[label], loaded[label]
        rows.append({"controller": label, "identical": h0 == h1, "idle_ms": t0, "loaded_ms": t1})
        print(f"| {label} | {h0} | {h1} | {'yes' if h0 == h1 else 'NO'} | {t0:.1f} | {t1:.1f} |")
    if args.budget_nodes:
        budget_table(args)
    return rows


if __name__ == "__main__":
    main(parse())
