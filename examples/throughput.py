"""Steps per second of the environments, with PettingZoo MPE's simple_spread
measured in the same run for reference.

    python examples/throughput.py            # full table
    python examples/throughput.py --quick    # a few seconds

Each row is the median of ``--repeats`` timed runs of ``--steps`` steps
(resets included when an episode ends). Actions are drawn in advance, so the
timing is the environment's, not the sampler's. Two action sets: ``random``
(uniform in [-1, 1]: mostly sparse, disconnected networks, the slower path of
the connectivity check) and ``per-node`` (each node at the power it needs for C
links: the connected networks a controller produces). For the vector env
(``gymnasium.make_vec``), steps/s counts environment steps: num_envs per call.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Args:
    steps: int = 3000
    repeats: int = 5
    quick: bool = False


def _time(fn, repeats: int) -> float:
    rates = []
    for _ in range(repeats):
        rates.append(fn())
    return statistics.median(rates)


def gym_rate(env, steps: int, policy: str) -> float:
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    N = env.action_space.shape[0]
    actions = rng.uniform(-1, 1, size=(steps, N)).astype(np.float32)
    start = time.perf_counter()
    for k in range(steps):
        a = actions[k] if policy == "random" else obs["required_action"]
        obs, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            obs, _ = env.reset()
    return steps / (time.perf_counter() - start)


def vector_rate(venv, steps: int, policy: str) -> float:
    """Environment steps per second (num_envs per call) of a vector env."""
    rng = np.random.default_rng(0)
    obs, _ = venv.reset(seed=0)
    B, N = venv.action_space.shape
    calls = max(1, steps // B)
    actions = rng.uniform(-1, 1, size=(calls, B, N)).astype(np.float32)
    start = time.perf_counter()
    for k in range(calls):
        obs, *_ = venv.step(actions[k] if policy == "random" else obs["required_action"])
    return calls * B / (time.perf_counter() - start)


def parallel_rate(env, steps: int, policy: str) -> float:
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    agents = list(env.possible_agents)
    if policy == "discrete":  # simple_spread: Discrete(5) actions
        draws = rng.integers(0, 5, size=(steps, len(agents)))
        table = [dict(zip(agents, map(int, row))) for row in draws]
    else:
        draws = rng.uniform(-1, 1, size=(steps, len(agents), 1)).astype(np.float32)
        table = [dict(zip(agents, row)) for row in draws]
    start = time.perf_counter()
    for k in range(steps):
        if policy == "per-node":
            actions = {a: obs[a][:1] for a in agents}
        else:
            actions = table[k]
        obs, _, _, _, _ = env.step(actions)
        if not env.agents:
            obs, _ = env.reset()
    return steps / (time.perf_counter() - start)


def main(args: Args) -> None:
    import gymnasium as gym

    import covert_env

    warnings.filterwarnings("ignore")
    steps, repeats = (600, 3) if args.quick else (args.steps, args.repeats)
    rows: list[tuple[str, str, str, float]] = []

    try:
        from mpe2 import simple_spread_v3

        spread = simple_spread_v3.parallel_env(max_cycles=10**9)
        ref = _time(lambda: parallel_rate(spread, steps, "discrete"), repeats)
        rows.append(("mpe2 simple_spread_v3 (parallel, N=3)", "-", "random", ref))
    except ImportError:
        ref = float("nan")
        print("mpe2 is not installed (pip install mpe2): no reference row")

    for N, L in ((25, 4), (100, 8)):
        kw = dict(num_nodes=N, num_uavs=L)
        made = gym.make("covert_env:CovertComm-v0", **kw)
        for policy in ("random", "per-node"):
            rows.append((f"CovertComm-v0 gym.make", f"N={N}, L={L}", policy, _time(lambda: gym_rate(made, steps, policy), repeats)))
            rows.append((f"CovertCommEnv unwrapped", f"N={N}, L={L}", policy, _time(lambda: gym_rate(made.unwrapped, steps, policy), repeats)))
            par = covert_env.parallel_env(**kw)
            rows.append((f"covert parallel_env", f"N={N}, L={L}", policy, _time(lambda: parallel_rate(par, steps // 2, policy), repeats)))
            for B in (8, 32):
                venv = gym.make_vec("covert_env:CovertComm-v0", num_envs=B, **kw)
                budget = 4 * steps if N <= 25 else steps  # env steps per timed run
                rows.append((f"CovertComm-v0 make_vec, num_envs={B}", f"N={N}, L={L}", policy, _time(lambda: vector_rate(venv, budget, policy), repeats)))

    print(f"\nsteps/s, median of {repeats} runs of {steps} steps (parallel env: {steps // 2})")
    print(f"{'environment':40s} {'size':14s} {'actions':9s} {'steps/s':>10s} {'x simple_spread':>16s}")
    for name, size, policy, rate in rows:
        print(f"{name:40s} {size:14s} {policy:9s} {rate:10.0f} {rate / ref:16.1f}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=Args.steps)
    parser.add_argument("--repeats", type=int, default=Args.repeats)
    parser.add_argument("--quick", action="store_true")
    ns = parser.parse_args()
    main(Args(steps=ns.steps, repeats=ns.repeats, quick=ns.quick))
