"""Parameter-shared PPO (Stable-Baselines3) over the PettingZoo env, through SuperSuit.

Every ground node is an agent with its own observation; one MlpPolicy acts
for all of them. SuperSuit turns the parallel env into a vector env with one
row per agent (``pettingzoo_env_to_vec_env_v1``) and stacks copies of it
(``concat_vec_envs_v1``), as in SuperSuit's and PettingZoo's SB3 tutorials.

    pip install "covert-uav[sb3]"
    python examples/sb3_pettingzoo.py
    python examples/sb3_pettingzoo.py --normalize   # SuperSuit's normalize_obs_v0 first
    python examples/sb3_pettingzoo.py --tiny        # a few hundred steps (the test)

SuperSuit's SB3 vector env has no ``seed()``, so ``PPO(seed=...)`` fails: seed
torch with ``set_random_seed`` and the inner vector env once with
``reset(seed=...)`` before training (below); later resets keep its generators.
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Args:
    preset: str = "paper"
    predictor: str = "constant_velocity"
    timesteps: int = 400_000  # agent steps, summed over agents and copies
    n_copies: int = 2  # parallel envs; each contributes one row per agent
    n_steps: int = 128  # rollout length per row and PPO update
    episode_steps: int = 800  # max_cycles
    normalize: bool = False  # SuperSuit normalize_obs_v0 (maps the finite bounds to [0, 1])
    seed: int = 0
    threads: int = 1  # torch CPU threads
    tiny: bool = False  # 24 steps, past one episode end: checks that everything runs, learns nothing


def tiny(args: Args) -> Args:
    return dataclasses.replace(args, timesteps=600, n_copies=1, n_steps=8, episode_steps=20)


def make_parallel_env(args: Args):
    import covert_env

    env = covert_env.parallel_env(preset=args.preset, predictor=args.predictor, max_cycles=args.episode_steps)
    if args.normalize:
        import supersuit as ss

        env = ss.normalize_obs_v0(env)
    return env


def main(args: Args) -> dict[str, float]:
    import supersuit as ss
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecMonitor

    if args.tiny:
        args = tiny(args)
    torch.set_num_threads(args.threads)
    set_random_seed(args.seed)  # not PPO(seed=...): that calls the vector env's seed(), which SuperSuit lacks
    venv = ss.pettingzoo_env_to_vec_env_v1(make_parallel_env(args))
    venv = ss.concat_vec_envs_v1(venv, args.n_copies, num_cpus=0, base_class="stable_baselines3")
    venv.venv.reset(seed=args.seed)  # SuperSuit's SB3 wrapper has no seed(): seed the inner envs once
    venv = VecMonitor(venv)
    model = PPO("MlpPolicy", venv, n_steps=args.n_steps, batch_size=args.n_steps * venv.num_envs // 4, device="cpu", verbose=0)
    model.learn(total_timesteps=args.timesteps)

    # One episode with the shared policy deciding for every node.
    env = make_parallel_env(args)
    observations, infos = env.reset(seed=args.seed + 10_000)
    total, detected, satisfied = 0.0, 0, []
    while env.agents:
        batch = np.stack([observations[a] for a in env.agents])
        actions, _ = model.predict(batch, deterministic=True)
        observations, rewards, terminations, truncations, infos = env.step(dict(zip(env.agents, actions)))
        first = next(iter(infos))
        total += rewards[first]  # the reward is shared
        detected += infos[first]["detected"]
        satisfied.append(infos[first]["link_satisfaction"])
    steps = len(satisfied)
    print(f"parameter-shared PPO on {args.preset}, {model.num_timesteps} agent steps: episode return {total:.2f}, "
          f"detected on {100 * detected / steps:.1f}% of {steps} steps, link satisfaction {100 * np.mean(satisfied):.1f}%")
    return {"timesteps": model.num_timesteps, "return": float(total), "steps": steps,
            "detection_rate": detected / steps, "link_satisfaction": float(np.mean(satisfied))}


def parse_args() -> Args:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for field in dataclasses.fields(Args):
        if field.type == "bool":
            parser.add_argument(f"--{field.name.replace('_', '-')}", action="store_true")
        else:
            parser.add_argument(f"--{field.name.replace('_', '-')}", type=type(field.default), default=field.default)
    return Args(**vars(parser.parse_args()))


if __name__ == "__main__":
    main(parse_args())
