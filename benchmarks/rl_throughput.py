"""Training throughput: env steps per second of whole PPO iterations (sampling + update).

Rows, in one run on this machine (its cores and load are printed):

* ``sb3 DummyVecEnv``: Stable-Baselines3 PPO on 8 single ``CovertComm-v0`` envs
  with a flattened Dict observation (the plain SB3 path, for reference);
* ``torch ppo_power central/shared``: ``train-rl --algo ppo`` (:mod:`baselines.ppo_power`,
  the native vector env with B sub-envs, one network over the node rows), with
  where its CPU time goes (env step with rows and reward, policy forward and
  sampling, PPO update);
* ``sb3 NodeVecEnv central/shared``: ``train-rl --algo gate`` (:mod:`baselines.rl_training`);
* ``rllib ppo/gate, K runners``: ``train-rl --engine rllib --algo ppo|gate`` with K
  env runners (needs Ray; the median over iterations after the first, Ray start-up
  excluded; wall time only, its work runs in other processes).

Single-process rows report env steps per CPU-second of this process (what one
core gives with ``--threads 1``, whatever the machine's load) and per wall second
of the training loop (for the torch rows: the trainer's own clock, set-up excluded;
with ``--threads 2`` on an idle 2-core machine, the "on 2 cores" figure).

With ``--workers 1,2`` each torch row runs with one process, then with two data-parallel
worker processes (``train-rl --workers 2``, :mod:`baselines.ppo_power_parallel`): CPU seconds
are both workers', wall seconds worker 0's loop (process start and set-up excluded; the
column "with start-up" includes them), and "waiting" is each worker's share of wall time in
the gradient exchange's barrier.

The headline rows of docs/rl.md (the torch trainer, one thread; one process, then two):

    python benchmarks/rl_throughput.py --groups torch --power-steps 204800 --num-envs 128 --threads 1 --workers 1,2

All rows: ``python benchmarks/rl_throughput.py --steps 20000 --power-steps 204800 --runners 1,2``.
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
    power_steps: int = 204800  # env steps per torch ppo_power row
    num_envs: int = 256  # B of the torch rows (all workers together)
    rollout_steps: int = 16  # T of the torch rows
    runners: str = "1,2"  # RLlib env runner counts; empty: no RLlib rows
    rllib_actions: str = "ppo,gate"
    groups: str = "sb3,torch,gate,rllib"  # which rows: sb3 DummyVecEnv, torch ppo_power, sb3 gate, rllib
    iterations: int = 6
    fragment: int = 400  # RLlib env steps per runner per iteration
    preset: str = "hard_flocking"
    predictor: str = "gkae"
    out: str = "outputs/rl_throughput"
    threads: str = "1"  # torch threads of the torch ppo_power rows, a comma list: one row per value
    workers: str = "1"  # worker processes of the torch ppo_power rows, a comma list (rows: threads x workers)


def _sb3_dummy(args: Args) -> dict:
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    import covert_env  # noqa: F401

    venv = make_vec_env("CovertComm-v0", n_envs=8, seed=0, wrapper_class=gym.wrappers.FlattenObservation,
                        env_kwargs={"preset": args.preset, "predictor": args.predictor})
    model = PPO("MlpPolicy", venv, n_steps=80, batch_size=640, n_epochs=4, gamma=0.0, seed=0, device="cpu")
    t0, c0 = time.time(), time.process_time()
    model.learn(total_timesteps=args.steps)
    return {"steps": model.num_timesteps, "wall_s": time.time() - t0, "cpu_s": time.process_time() - c0}


def _sb3_nodes(args: Args, kind: str) -> dict:
    from baselines.rl_training import TrainSpec, train

    spec = TrainSpec(preset=args.preset, predictor=args.predictor, kind=kind, env_steps=args.steps)
    t0, c0 = time.time(), time.process_time()
    model = train(spec, f"{args.out}/sb3_{kind}.zip", note=lambda m: None)
    return {"steps": model.num_timesteps // model.env.N, "wall_s": time.time() - t0, "cpu_s": time.process_time() - c0}


def _torch_power(args: Args, kind: str, threads: int, workers: int) -> dict:
    """The trainer's own timers: env, policy and update CPU seconds (every thread's, summed over
    the workers), the loop's wall seconds (worker 0's clock: set-up, process start and the
    evaluations excluded); ``whole_s``: the whole call, process start and set-up included."""
    import torch

    from baselines.ppo_power import PowerSpec, train

    spec = PowerSpec(preset=args.preset, predictor=args.predictor, kind=kind, env_steps=args.power_steps,
                     num_envs=args.num_envs, rollout_steps=args.rollout_steps, eval_every=10**6, eval_envs=workers, eval_steps=1, workers=workers)
    t0 = time.time()
    run = train(spec, f"{args.out}/power_{kind}_{threads}_{workers}.pt", threads=threads, note=lambda m: None)
    whole = time.time() - t0
    torch.set_num_threads(1)
    cpu = run["env_s"] + run["policy_s"] + run["update_s"]
    return {"steps": run["env_steps"], "wall_s": run["wall_s"], "cpu_s": cpu, "whole_s": whole,
            "split": {k: run[k] / cpu for k in ("env_s", "policy_s", "update_s")},
            "sync": run["sync_s"] / (workers * run["wall_s"])}


def _rllib(args: Args, k: int, action: str) -> dict:
    from baselines.rl_spec import TrainSpec
    from baselines.rllib_training import train_rllib

    spec = TrainSpec(preset=args.preset, predictor=args.predictor, kind="shared", n_steps=args.fragment,
                     episode_steps=args.fragment, env_steps=10**9, batch_size=2000, n_epochs=2,
                     detection_weight=1.0 if action == "ppo" else 2.0)
    run = train_rllib(spec, f"{args.out}/rllib_{action}_{k}", num_env_runners=k, max_iterations=args.iterations,
                      action=action, note=lambda m: None)
    rate = statistics.median(steps / sec for steps, sec in run["per_iteration"][1:] if sec > 0)
    return {"steps": rate, "wall_s": 1.0, "cpu_s": None}


def main(args: Args) -> list[dict]:
    import torch

    torch.set_num_threads(1)
    groups = set(args.groups.split(","))
    jobs = [("sb3", "sb3 DummyVecEnv (8 envs)", lambda: _sb3_dummy(args))]
    jobs += [("torch", f"torch ppo_power {kind} (B={args.num_envs}, T={args.rollout_steps}), {t} thread{'s' * (t > 1)}, "
                       f"{w} process{'es' * (w > 1)}",
              lambda kind=kind, t=t, w=w: _torch_power(args, kind, t, w))
             for t in map(int, filter(None, args.threads.split(",")))
             for w in map(int, filter(None, args.workers.split(","))) for kind in ("central", "shared")]
    jobs += [("gate", "sb3 NodeVecEnv gate central (8 envs)", lambda: _sb3_nodes(args, "central")),
             ("gate", "sb3 NodeVecEnv gate shared (8 envs)", lambda: _sb3_nodes(args, "shared"))]
    jobs += [("rllib", f"rllib {a}, {k} env runner(s)", lambda k=k, a=a: _rllib(args, k, a))
             for a in filter(None, args.rllib_actions.split(",")) for k in map(int, filter(None, args.runners.split(",")))]
    jobs = [(name, job) for group, name, job in jobs if group in groups]
    rows = []
    for name, job in jobs:
        load = os.getloadavg()[0]
        r = job()
        rows.append({"engine": name, "per_wall_s": r["steps"] / r["wall_s"],
                     "per_whole_s": r["steps"] / r["whole_s"] if r.get("whole_s") else None,
                     "per_cpu_s": r["steps"] / r["cpu_s"] if r["cpu_s"] else None, "split": r.get("split"),
                     "sync": r.get("sync"),
                     "load_before": load, "load_after": os.getloadavg()[0]})
    base = rows[0]["per_cpu_s"] or rows[0]["per_wall_s"]
    fmt = lambda x: "-" if x is None else f"{x:.0f}"
    print(f"cores: {os.cpu_count()}; preset {args.preset}, predictor {args.predictor}; torch threads {args.threads} "
          f"per process, worker processes {args.workers} (SB3 rows: 1)\n")
    print("| training path | env-steps per CPU-s | x first row (CPU-s, or wall-s where no CPU-s) | env-steps per wall-s | "
          "per wall-s with start-up | CPU: env / policy / update | waiting for the other workers | "
          "load avg before | after |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        split = " / ".join(f"{100 * v:.0f}%" for v in r["split"].values()) if r["split"] else ""
        ratio = f"{(r['per_cpu_s'] or r['per_wall_s']) / base:.2f}"
        sync = "" if r["sync"] is None else f"{100 * r['sync']:.0f}%"
        print(f"| {r['engine']} | {fmt(r['per_cpu_s'])} | {ratio} | {fmt(r['per_wall_s'])} | {fmt(r['per_whole_s'])} | "
              f"{split} | {sync} | "
              f"{r['load_before']:.1f} | {r['load_after']:.1f} |")
    return rows


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for name, default in Args().__dict__.items():
        p.add_argument("--" + name.replace("_", "-"), type=type(default), default=default)
    main(Args(**vars(p.parse_args())))
