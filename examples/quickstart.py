"""The package in one page: a controller and a predictor in the Gymnasium env,
then random agents in the PettingZoo env.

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


def main(args: Args) -> dict[str, float]:
    import baselines
    import covert_env

    # 1. The central unit: one Dict observation, all N powers in one action.
    env = covert_env.CovertCommEnv(preset=args.preset, predictor=args.predictor)
    controller = baselines.get(args.controller, env.config)
    obs, info = env.reset(seed=args.seed)
    detected, satisfied, ratios = [], [], []
    for _ in range(args.steps):
        action, _ = controller.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action)
        detected.append(info["detected"])
        satisfied.append(info["link_satisfaction"])
        ratios.append(info["rx_ratio"])
    summary = {
        "detection_rate": float(np.mean(detected)),
        "link_satisfaction": float(np.mean(satisfied)),
        "rx_ratio_max": float(np.max(ratios)),
    }
    print(f"{args.controller} + {args.predictor} on {args.preset}, {args.steps} steps: "
          f"detected on {100 * summary['detection_rate']:.1f}% of steps, "
          f"{100 * summary['link_satisfaction']:.1f}% of node-steps with C links, "
          f"max received power {summary['rx_ratio_max']:.2f} x P_det")

    # 2. One agent per ground node, acting at once (here: at random).
    penv = covert_env.parallel_env(preset=args.preset, predictor="constant_turn", max_cycles=args.steps)
    observations, infos = penv.reset(seed=args.seed)
    for agent in penv.possible_agents:
        penv.action_space(agent).seed(args.seed)
    caught = 0
    while penv.agents:
        actions = {agent: penv.action_space(agent).sample() for agent in penv.agents}
        observations, rewards, terminations, truncations, infos = penv.step(actions)
        caught += infos["node_0"]["detected"]
    print(f"random per-node powers in the PettingZoo env: detected on {100 * caught / args.steps:.1f}% of steps")
    summary["random_detection_rate"] = caught / args.steps
    return summary


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for field, default in Args().__dict__.items():
        parser.add_argument(f"--{field}", type=type(default), default=default)
    main(Args(**vars(parser.parse_args())))
