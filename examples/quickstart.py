"""The package in one page: a controller and a predictor in the Gymnasium env,
one evaluated episode, then random agents in the PettingZoo env.

    python examples/quickstart.py --steps 400
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Args:
    steps: int = 400
    seed: int = 0
    preset: str = "hard_flocking"
    controller: str = "covert_first"
    predictor: str = "gkae"


class RandomNodes:
    """A multi-agent controller: every node draws its power at random.

    ``acts_on = "parallel"``: it acts on the PettingZoo env, one action per agent."""

    acts_on = "parallel"

    def __init__(self, seed: int):
        self.rng = np.random.default_rng(seed)

    def predict(self, observations, state=None, episode_start=None, deterministic=True):
        return {agent: self.rng.uniform(-1.0, 1.0, size=1).astype(np.float32) for agent in observations}, None


def main(args: Args) -> dict[str, float]:
    import baselines
    import covert_env
    from covert_uav.evaluation import run_episodes

    # 1. The central unit: one Dict observation, all N powers in one action.
    env = covert_env.CovertCommEnv(preset=args.preset, predictor=args.predictor)
    obs, info = env.reset(seed=args.seed)
    controller = baselines.get(args.controller, env.config)
    action, _ = controller.predict(obs, deterministic=True)
    obs, reward, terminated, truncated, info = env.step(action)
    print(f"one step: rx_ratio {info['rx_ratio']:.3f}, detected {info['detected']}, "
          f"{100 * info['link_satisfaction']:.0f}% of nodes with C links")

    # 2. A whole episode, with the metrics every command reports (covert_uav.evaluation).
    metrics = run_episodes(controller, env, seeds=[args.seed], steps=args.steps).metrics
    summary = {
        "detection_rate": metrics.detection_rate,
        "link_satisfaction": metrics.link_satisfaction,
        "rx_ratio_max": metrics.rx_ratio_max,
    }
    print(f"{args.controller} + {args.predictor} on {args.preset}, {args.steps} steps: "
          f"detected on {100 * summary['detection_rate']:.1f}% of steps, "
          f"{100 * summary['link_satisfaction']:.1f}% of node-steps with C links, "
          f"max received power {summary['rx_ratio_max']:.2f} x P_det")

    # 3. One agent per ground node, acting at once (here: at random) in the PettingZoo env.
    penv = covert_env.parallel_env(preset=args.preset, predictor="constant_turn", max_cycles=args.steps)
    observations, infos = penv.reset(seed=args.seed)
    actions = {agent: penv.action_space(agent).sample() for agent in penv.agents}
    observations, rewards, terminations, truncations, infos = penv.step(actions)
    random = run_episodes(RandomNodes(args.seed), penv, seeds=[args.seed], steps=args.steps).metrics
    print(f"random per-node powers in the PettingZoo env: detected on {100 * random.detection_rate:.1f}% of steps")
    summary["random_detection_rate"] = random.detection_rate
    return summary


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for field, default in Args().__dict__.items():
        parser.add_argument(f"--{field}", type=type(default), default=default)
    main(Args(**vars(parser.parse_args())))
