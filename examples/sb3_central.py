"""Stable-Baselines3 PPO for the central unit of CovertComm-v0.

``MlpPolicy`` learns on the flat observation (``flatten_observation=True``, a
finite Box); ``MultiInputPolicy`` learns on the default Dict observation. The
env passes SB3's ``check_env`` either way, and is then used exactly as SB3's
documentation shows for any registered Gymnasium id.

    pip install "covert-uav[sb3]"
    python examples/sb3_central.py                              # MlpPolicy, flat observation
    python examples/sb3_central.py --policy MultiInputPolicy    # Dict observation
    python examples/sb3_central.py --tiny                       # a few hundred steps (the test)
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass

ENV_ID = "covert_env:CovertComm-v0"


@dataclass(frozen=True)
class Args:
    policy: str = "MlpPolicy"  # or "MultiInputPolicy" (the Dict observation)
    preset: str = "paper"
    predictor: str = "constant_velocity"
    timesteps: int = 200_000  # environment steps, summed over n_envs
    n_envs: int = 8
    n_steps: int = 256  # rollout length per env and PPO update
    episode_steps: int = 800  # steps per episode (truncation)
    eval_episodes: int = 3
    seed: int = 0
    threads: int = 1  # torch CPU threads
    tiny: bool = False  # 64 steps per env, past three episode ends: checks that everything runs, learns nothing


def tiny(args: Args) -> Args:
    return dataclasses.replace(args, timesteps=128, n_envs=2, n_steps=32, episode_steps=20, eval_episodes=1)


def main(args: Args) -> dict[str, float]:
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_checker import check_env
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    if args.policy not in ("MlpPolicy", "MultiInputPolicy"):
        raise ValueError(f"policy must be 'MlpPolicy' or 'MultiInputPolicy', got {args.policy!r}")
    if args.tiny:
        args = tiny(args)
    torch.set_num_threads(args.threads)
    env_kwargs = {"preset": args.preset, "predictor": args.predictor, "max_episode_steps": args.episode_steps}
    if args.policy == "MlpPolicy":
        env_kwargs["flatten_observation"] = True  # a finite Box; the Dict is the default
    # SB3's checker; on the Dict it warns that the 2-D keys are "unconventional" (MultiInputPolicy flattens them)
    check_env(gym.make(ENV_ID, **env_kwargs).unwrapped, warn=args.policy == "MlpPolicy")

    venv = make_vec_env(ENV_ID, n_envs=args.n_envs, seed=args.seed, env_kwargs=env_kwargs)
    model = PPO(args.policy, venv, n_steps=args.n_steps, batch_size=min(64, args.n_steps * args.n_envs),
                seed=args.seed, device="cpu", verbose=0)
    model.learn(total_timesteps=args.timesteps)

    eval_env = make_vec_env(ENV_ID, n_envs=1, seed=args.seed + 10_000, env_kwargs=env_kwargs)
    mean, std = evaluate_policy(model, eval_env, n_eval_episodes=args.eval_episodes, deterministic=True)
    print(f"PPO {args.policy} on {args.preset}, {model.num_timesteps} steps: "
          f"episode return {mean:.2f} +- {std:.2f} over {args.eval_episodes} episode(s) of {args.episode_steps} steps")
    return {"timesteps": model.num_timesteps, "return_mean": float(mean), "return_std": float(std)}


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
