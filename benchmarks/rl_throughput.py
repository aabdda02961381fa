"""Training throughput: env steps per second of whole PPO iterations (sampling + update).

Rows, in one run on this machine (its cores and load are printed):

* ``sb3 DummyVecEnv``: Stable-Baselines3 PPO on 8 single ``CovertComm-v0`` envs
  with a flattened Dict observation (the plain SB3 path, for reference);
* ``sb3 NodeVecEnv central``: the training path of ``train-rl`` (the native
  vector env, one row per node, :mod:`baselines.rl_training`);
* ``sb3 NodeVecEnv shared``: the same over 8 PettingZoo envs (``--kind shared``);
* ``rllib, K runners``: ``train-rl --engine rllib`` with K env runners (needs
  Ray; the median over iterations after the first, Ray start-up excluded).

    python benchmarks/rl_throughput.py --steps 20000 --runners 1,2
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from dataclasses import dataclass


@dataclass(frozen=True)
class Args:
    steps: int = 20000  # env steps per SB3 row
    runners: str = "1,2"  # RLlib env runner counts; empty: no RLlib rows
    iterations: int = 6
    fragment: int = 400  # RLlib env steps per runner per iteration
    preset: str = "hard_flocking"
    predictor: str = "gkae"
    out: str = "outputs/rl_throughput"


def _sb3_dummy(args: Args) -> float:
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    import covert_env  # noqa: F401

    venv = make_vec_env("CovertComm-v0", n_envs=8, seed=0, wrapper_class=gym.wrappers.FlattenObservation,
                        env_kwargs={"preset": args.preset, "predictor": args.predictor})
    model = PPO("MlpPolicy", venv, n_steps=80, batch_size=640, n_epochs=4, gamma=0.0, seed=0, device="cpu")
    t0 = time.time()
    model.learn(total_timesteps=args.steps)
    return model.num_timesteps / (time.time() - t0)


def _sb3_nodes(args: Args, kind: str) -> float:
    from baselines.rl_training import TrainSpec, train

    spec = TrainSpec(preset=args.preset, predictor=args.predictor, kind=kind, env_steps=args.steps)
    t0 = time.time()
    model = train(spec, f"{args.out}/sb3_{kind}.zip", note=lambda m: None)
    return model.num_timesteps / model.env.N / (time.time() - t0)


def _rllib(args: Args, k: int) -> float:
    from baselines.rl_training import TrainSpec
    from baselines.rllib_training import train_rllib

    spec = TrainSpec(preset=args.preset, predictor=args.predictor, kind="shared", n_steps=args.fragment,
                     episode_steps=args.fragment, env_steps=10**9, batch_size=2000, n_epochs=2)
    run = train_rllib(spec, f"{args.out}/rllib_{k}", num_env_runners=k, max_iterations=args.iterations,
                      note=lambda m: None)
    return statistics.median(steps / sec for steps, sec in run["per_iteration"][1:] if sec > 0)


def main(args: Args) -> list[dict]:
    import torch

    torch.set_num_threads(1)
    jobs = [("sb3 DummyVecEnv (8 envs)", lambda: _sb3_dummy(args)),
            ("sb3 NodeVecEnv central (8 envs)", lambda: _sb3_nodes(args, "central")),
            ("sb3 NodeVecEnv shared (8 envs)", lambda: _sb3_nodes(args, "shared"))]
    jobs += [(f"rllib, {k} env runner(s)", lambda k=k: _rllib(args, k)) for k in map(int, filter(None, args.runners.split(",")))]
    rows = []
    for name, job in jobs:
        load = os.getloadavg()[0]
        rows.append({"engine": name, "env_steps_per_s": job(), "load_before": load, "load_after": os.getloadavg()[0]})
    base = rows[0]["env_steps_per_s"]
    print(f"cores: {os.cpu_count()}; preset {args.preset}, predictor {args.predictor}; torch threads 1\n")
    print("| training path | env-steps/s | x first row | load avg before | after |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['engine']} | {r['env_steps_per_s']:.0f} | {r['env_steps_per_s'] / base:.2f} | "
              f"{r['load_before']:.1f} | {r['load_after']:.1f} |")
    return rows


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for name, default in Args().__dict__.items():
        p.add_argument("--" + name.replace("_", "-"), type=type(default), default=default)
    main(Args(**vars(p.parse_args())))
