"""Tianshou's high-level API: PPO for the central unit, on the flat observation.

Tianshou's default networks take a flat Box, so the env is made with
``flatten_observation=True`` (a finite Box; see ``covert_env.CovertCommEnv``)
through Tianshou's ``EnvFactoryRegistered``, which calls ``gymnasium.make``
on the registered id, as for any Gymnasium env.

    pip install "covert-uav[tianshou]"
    python examples/tianshou_ppo.py --epochs 20
    python examples/tianshou_ppo.py --tiny      # one small epoch (the test)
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
    epochs: int = 10  # each: epoch_steps env steps of collection and updates, then one test episode
    epoch_steps: int = 20_000
    training_envs: int = 4
    collect_steps: int = 2048  # env steps per collection step (one PPO update)
    batch_size: int = 256
    repeats: int = 4  # passes over each collection
    episode_steps: int = 800  # steps per episode (truncation)
    hidden: int = 64
    seed: int = 0
    threads: int = 1  # torch CPU threads
    tiny: bool = False  # one epoch of 40 env steps: checks that everything runs, learns nothing


def tiny(args: Args) -> Args:
    return dataclasses.replace(args, epochs=1, epoch_steps=40, training_envs=2, collect_steps=20, batch_size=10,
                               repeats=1, episode_steps=10, hidden=16)


def main(args: Args) -> dict[str, float]:
    import torch
    from tianshou.highlevel.config import OnPolicyTrainingConfig
    from tianshou.highlevel.env import EnvFactoryRegistered, VectorEnvType
    from tianshou.highlevel.experiment import ExperimentConfig, PPOExperimentBuilder
    from tianshou.highlevel.params.algorithm_params import PPOParams

    if args.tiny:
        args = tiny(args)
    torch.set_num_threads(args.threads)
    env_factory = EnvFactoryRegistered(
        task=ENV_ID,
        venv_type=VectorEnvType.DUMMY,  # in-process; SUBPROC for one process per env
        preset=args.preset,
        predictor=args.predictor,
        flatten_observation=True,
        max_episode_steps=args.episode_steps,
    )
    experiment = (
        PPOExperimentBuilder(
            env_factory,
            ExperimentConfig(seed=args.seed, device="cpu", watch=False, persistence_enabled=False),
            OnPolicyTrainingConfig(
                max_epochs=args.epochs,
                epoch_num_steps=args.epoch_steps,
                num_training_envs=args.training_envs,
                num_test_envs=1,
                buffer_size=args.collect_steps,
                collection_step_num_env_steps=args.collect_steps,
                batch_size=args.batch_size,
                update_step_num_repetitions=args.repeats,
            ),
        )
        .with_ppo_params(PPOParams(lr=3e-4, gamma=0.99, gae_lambda=0.95))
        .with_actor_factory_default(hidden_sizes=(args.hidden, args.hidden))
        .with_critic_factory_default(hidden_sizes=(args.hidden, args.hidden))
        .build()
    )
    result = experiment.run()
    stats = result.trainer_result  # tianshou.data.InfoStats
    print(f"Tianshou PPO on {args.preset}: {stats.train_step} env steps, {stats.update_step} updates, "
          f"best test return {stats.best_reward:.2f}")
    return {"train_step": int(stats.train_step), "update_step": int(stats.update_step),
            "best_reward": float(stats.best_reward)}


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
