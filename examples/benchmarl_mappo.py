"""BenchMARL MAPPO on the PettingZoo env, through the task class the package ships.

``covert_env.integrations.benchmarl.CovertCommTask`` has one member per preset;
BenchMARL then runs any of its algorithms and models on it, as on its own
tasks. Here: MAPPO with MLP actor and critic, parameters shared by all nodes.

    pip install "covert-uav[benchmarl]"
    python examples/benchmarl_mappo.py --frames 600000
    python examples/benchmarl_mappo.py --tiny       # one small iteration (the test)
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from dataclasses import dataclass


@dataclass(frozen=True)
class Args:
    preset: str = "paper"
    predictor: str = "constant_velocity"
    algorithm: str = "mappo"  # any on-policy or off-policy BenchMARL algorithm for continuous actions
    frames: int = 300_000  # env steps in all
    frames_per_batch: int = 6000  # env steps per iteration
    envs: int = 10  # env copies per collector
    minibatch_size: int = 400
    minibatch_iters: int = 45  # gradient steps per iteration
    episode_steps: int = 800  # max_cycles
    save_folder: str = ""  # BenchMARL's output folder; empty: a temporary folder
    seed: int = 0
    tiny: bool = False  # one iteration of 20 env steps, no evaluation: checks that everything runs


def tiny(args: Args) -> Args:
    return dataclasses.replace(args, frames=20, frames_per_batch=20, envs=2, minibatch_size=10, minibatch_iters=2,
                               episode_steps=10)


def main(args: Args) -> dict[str, float]:
    import benchmarl.algorithms
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from covert_env.integrations.benchmarl import CovertCommTask

    if args.tiny:
        args = tiny(args)
    task = CovertCommTask[args.preset.upper()].get_task({"predictor": args.predictor, "max_cycles": args.episode_steps})
    algorithm = benchmarl.algorithms.algorithm_config_registry[args.algorithm].get_from_yaml()
    config = ExperimentConfig.get_from_yaml()
    config.max_n_frames = args.frames
    config.on_policy_collected_frames_per_batch = config.off_policy_collected_frames_per_batch = args.frames_per_batch
    config.on_policy_n_envs_per_worker = config.off_policy_n_envs_per_worker = args.envs
    config.on_policy_minibatch_size = config.off_policy_train_batch_size = args.minibatch_size
    config.on_policy_n_minibatch_iters = config.off_policy_n_optimizer_steps = args.minibatch_iters
    config.evaluation = not args.tiny
    config.render = False
    config.loggers = ["csv"]
    config.checkpoint_at_end = False
    with tempfile.TemporaryDirectory() as tmp:
        config.save_folder = args.save_folder or tmp
        experiment = Experiment(task=task, algorithm_config=algorithm, model_config=MlpConfig.get_from_yaml(),
                                critic_model_config=MlpConfig.get_from_yaml(), seed=args.seed, config=config)
        experiment.run()
    print(f"BenchMARL {args.algorithm} on {task}: {experiment.total_frames} frames in {experiment.n_iters_performed} iteration(s)")
    return {"frames": experiment.total_frames, "iterations": experiment.n_iters_performed}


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
