"""Ray RLlib single-agent PPO for the central unit, on the flat observation.

RLlib's default models take a flat Box, so the env is made with
``flatten_observation=True`` (a finite Box; see ``covert_env.CovertCommEnv``)
and RLlib builds it from the registered id itself; no wrapper or connector is
needed.

    pip install "covert-uav[rllib]"      # Ray pins gymnasium 1.2.2
    python examples/rllib_single_agent.py --iterations 50
    python examples/rllib_single_agent.py --tiny    # one small iteration (the test)
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass

ENV_ID = "covert_env:CovertComm-v0"


@dataclass(frozen=True)
class Args:
    preset: str = "paper"
    predictor: str = "constant_velocity"
    iterations: int = 20  # PPO training iterations
    batch_steps: int = 4000  # env steps per iteration
    minibatch_size: int = 500
    epochs: int = 5
    envs_per_runner: int = 4  # sub-envs RLlib vectorises with gymnasium.make_vec
    episode_steps: int = 800  # steps per episode (truncation)
    seed: int = 0
    tiny: bool = False  # one iteration of a few hundred steps: checks that everything runs


def tiny(args: Args) -> Args:
    return dataclasses.replace(args, iterations=1, batch_steps=64, minibatch_size=32, epochs=1, envs_per_runner=2,
                               episode_steps=20)


def main(args: Args) -> dict[str, float]:
    import gymnasium as gym
    import ray
    from gymnasium.utils.env_checker import check_env
    from ray.rllib.algorithms.ppo import PPOConfig

    import covert_env  # noqa: F401  (RLlib's workers import it through the id's "covert_env:" prefix)

    if args.tiny:
        args = tiny(args)
    env_config = {"preset": args.preset, "predictor": args.predictor, "flatten_observation": True,
                  "max_episode_steps": args.episode_steps}
    check_env(gym.make(ENV_ID, **env_config).unwrapped)

    ray.init(num_cpus=1, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)
    config = (
        PPOConfig()
        .environment(ENV_ID, env_config=env_config)  # RLlib calls gym.make(ENV_ID, **env_config)
        .env_runners(num_env_runners=0, num_envs_per_env_runner=args.envs_per_runner)
        .training(train_batch_size_per_learner=args.batch_steps, minibatch_size=args.minibatch_size,
                  num_epochs=args.epochs)
        .debugging(seed=args.seed)
    )
    algo = config.build_algo()
    try:
        for i in range(args.iterations):
            result = algo.train()
            returns = result["env_runners"].get("episode_return_mean", float("nan"))
            steps = result["num_env_steps_sampled_lifetime"]
            print(f"iteration {i + 1}: {steps} env steps, mean episode return {returns:.2f}")
    finally:
        algo.stop()
        ray.shutdown()
    return {"iterations": args.iterations, "env_steps": int(steps), "return_mean": float(returns)}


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
