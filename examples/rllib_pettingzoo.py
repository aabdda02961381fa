"""Ray RLlib multi-agent PPO over the PettingZoo env: one policy shared by every node.

The parallel env is wrapped in RLlib's ``ParallelPettingZooEnv``, passes
RLlib's ``check_multiagent_environments``, and trains on RLlib's default (new)
API stack with every agent mapped to one ``shared`` module, as in RLlib's
PettingZoo examples. (``covert-uav train-rl --engine rllib`` is the package's
own trainer; this script is the plain-RLlib way.)

    pip install "covert-uav[rllib]"      # Ray pins gymnasium 1.2.2
    python examples/rllib_pettingzoo.py --iterations 50
    python examples/rllib_pettingzoo.py --tiny      # one small iteration (the test)
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from typing import Any

ENV_NAME = "covert_comm_parallel"


@dataclass(frozen=True)
class Args:
    preset: str = "paper"
    predictor: str = "constant_velocity"
    iterations: int = 20  # PPO training iterations
    batch_steps: int = 1000  # env steps per iteration (each gives one sample per node)
    minibatch_size: int = 250
    epochs: int = 5
    episode_steps: int = 800  # max_cycles
    seed: int = 0
    tiny: bool = False  # one iteration of 10 env steps (250 agent steps): checks that everything runs


def tiny(args: Args) -> Args:
    return dataclasses.replace(args, iterations=1, batch_steps=10, minibatch_size=10, epochs=1, episode_steps=5)


def make_env(env_config: dict[str, Any]):
    """RLlib's env creator: the PettingZoo parallel env in RLlib's wrapper."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    import covert_env

    return ParallelPettingZooEnv(covert_env.parallel_env(**env_config))


def main(args: Args) -> dict[str, float]:
    import ray
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.utils.pre_checks.env import check_multiagent_environments
    from ray.tune.registry import register_env

    if args.tiny:
        args = tiny(args)
    env_config = {"preset": args.preset, "predictor": args.predictor, "max_cycles": args.episode_steps}
    check_multiagent_environments(make_env(env_config))

    ray.init(num_cpus=1, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)
    register_env(ENV_NAME, make_env)
    config = (
        PPOConfig()
        .environment(ENV_NAME, env_config=env_config)
        .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, episode, **kwargs: "shared")
        .env_runners(num_env_runners=0)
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
