"""Ray RLlib in one page: a policy shared by every ground node, trained on the
PettingZoo env, then run as a controller through the same env.

    pip install "covert-uav[rllib]"          # Ray pins gymnasium 1.2.2: use a venv of its own
    python examples/rllib_multiagent.py --iterations 5 --num-env-runners 2
    python examples/rllib_multiagent.py --address HEAD_IP:6379   # join a Ray cluster

The same through the CLI: ``covert-uav train-rl --engine rllib --kind shared
--preset hard_flocking --num-env-runners 2 --out outputs/rllib_hf`` and
``covert-uav eval-rl --policy outputs/rllib_hf``.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass


@dataclass(frozen=True)
class Args:
    preset: str = "hard_flocking"
    predictor: str = "gkae"
    iterations: int = 2
    steps_per_iteration: int = 400  # env steps per runner per iteration
    num_env_runners: int = 1
    address: str | None = None  # None: a local Ray instance
    out: str = "outputs/rllib_multiagent"
    eval_steps: int = 200


def main(args: Args) -> dict[str, float]:
    from covert_uav.evaluation import run_episodes
    from baselines.rl_training import TrainSpec
    from baselines.rllib_policy import RLlibPolicy
    from baselines.rllib_training import train_rllib
    from covert_env.config import make_config

    # 1. Train: NodeEnv wraps covert_env.parallel_env (node rows in, keep-or-silence gate out,
    #    per-node reward); one RLlib PPO policy "shared" maps every node to the same network.
    spec = TrainSpec(preset=args.preset, predictor=args.predictor, kind="shared", n_steps=args.steps_per_iteration,
                     episode_steps=args.steps_per_iteration, env_steps=10**9, batch_size=1000)
    run = train_rllib(spec, args.out, num_env_runners=args.num_env_runners, address=args.address,
                      max_iterations=args.iterations)
    print(f"trained {run['env_steps']} env steps in {run['wall_s']:.0f} s "
          f"({run['env_steps_per_s']:.0f} env-steps/s with {args.num_env_runners} env runner(s))")

    # 2. Act: the checkpoint's RLModule as a controller on the PettingZoo env (acts_on = "parallel").
    policy = RLlibPolicy(make_config(args.preset), path=args.out)
    metrics = run_episodes(policy, args.preset, seeds=[1000], steps=args.eval_steps, predictor=args.predictor).metrics.as_dict()
    print(f"rl_shared (RLlib) on {args.preset}: detected {metrics['detection_rate']:.1%} of steps, "
          f"link satisfaction {metrics['link_satisfaction']:.1%}, {metrics['decision_ms_median']:.2f} ms per decision")
    return {**metrics, "env_steps_per_s": run["env_steps_per_s"]}


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for name, default in Args().__dict__.items():
        p.add_argument("--" + name.replace("_", "-"), type=type(default) if default is not None else str, default=default)
    main(Args(**vars(p.parse_args())))
