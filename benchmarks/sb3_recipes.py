"""What an outside user gets from Stable-Baselines3 PPO on a hard preset, and from recipes on the wrappers.

Trains SB3 PPO on the central env of ``--preset`` (default hard_flocking) for
``--timesteps`` env steps with each recipe, then runs the deterministic policy
on the benchmark's seeds through :func:`covert_uav.evaluation.run_episodes`
(the same loop as every controller), beside the per-node closed form and
``covert_first``:

* ``default``: the snippet of docs/integrations.md, ``MlpPolicy`` on
  ``flatten_observation=True``, 8 envs, SB3's default hyperparameters;
* ``scaled``: the same on :class:`covert_env.wrappers.ScaledObservation`;
* ``residual``: ``ScaledObservation`` + ``ResidualAction`` (an offset on the
  closed form), ``gamma=0`` (the powers change no later observation), a small
  initial action std (``log_std_init=-2``), 8 envs.

    python benchmarks/sb3_recipes.py --timesteps 200000 --json docs/results/sb3_recipes.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

RECIPES = ("default", "scaled", "residual")


@dataclass(frozen=True)
class Args:
    preset: str = "hard_flocking"
    predictor: str = "gkae"
    timesteps: int = 200_000
    recipes: str = ",".join(RECIPES)
    episodes: int = 16  # evaluation episodes, seeds seed .. seed + episodes - 1
    steps: int = 400
    seed: int = 0
    json: str = ""


class SB3Controller:
    """An SB3 model trained on a wrapped env, acting on the Dict observation (for run_episodes)."""

    name = "sb3"

    def __init__(self, model, recipe: str, config):
        from covert_env.wrappers import scaled_flat

        self.model, self.recipe, self.config = model, recipe, config
        self._flat = lambda obs: scaled_flat(obs, config)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        import numpy as np

        from covert_env.observation import flatten_central

        if self.recipe == "default":
            x = flatten_central({k: np.asarray(v)[None] for k, v in obs.items()})[0]
        else:
            x = self._flat(obs)
        a, _ = self.model.predict(x, deterministic=True)
        if self.recipe == "residual":
            a = np.clip(obs["required_action"] + 1.0 * np.clip(a, -1, 1), -1, 1)
        return np.asarray(a, dtype=np.float32), None


def make_env(recipe: str, preset: str, predictor: str):
    import gymnasium as gym

    from covert_env.wrappers import ResidualAction, ScaledObservation

    env = gym.make("covert_env:CovertComm-v0", preset=preset, predictor=predictor,
                   flatten_observation=recipe == "default")
    if recipe != "default":
        env = ScaledObservation(env)
    if recipe == "residual":
        env = ResidualAction(env)
    return env


def train(recipe: str, args: Args):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)
    venv = make_vec_env(lambda: make_env(recipe, args.preset, args.predictor), n_envs=8, seed=args.seed + 12345)
    kwargs = {} if recipe != "residual" else {"gamma": 0.0, "gae_lambda": 1.0, "policy_kwargs": {"log_std_init": -2.0}}
    model = PPO("MlpPolicy", venv, seed=args.seed, device="cpu", verbose=0, **kwargs)
    t0, c0 = time.time(), time.process_time()
    model.learn(total_timesteps=args.timesteps)
    return model, time.time() - t0, time.process_time() - c0


def main(args: Args) -> list[dict]:
    import baselines
    from covert_env.config import make_config
    from covert_uav.evaluation import run_episodes

    config = make_config(args.preset)
    seeds = [args.seed + e for e in range(args.episodes)]
    rows = []
    for recipe in [r for r in args.recipes.split(",") if r]:
        if recipe not in RECIPES:
            raise ValueError(f"--recipes: unknown recipe {recipe!r}; expected some of {list(RECIPES)}")
        model, wall, cpu = train(recipe, args)
        r = run_episodes(SB3Controller(model, recipe, config), args.preset, seeds, args.steps,
                         predictor=args.predictor).metrics.as_dict()
        rows.append({"row": f"sb3 ppo {recipe}", "timesteps": args.timesteps, "train_wall_s": round(wall, 1),
                     "train_cpu_s": round(cpu, 1), **r})
        print(f"{recipe}: detected {r['detection_rate']:.2%}, links {r['link_satisfaction']:.2%}, "
              f"{args.timesteps} steps, {cpu:.0f} s CPU", flush=True)
    for name in ("per_node", "covert_first"):
        r = run_episodes(baselines.get(name, args.preset), args.preset, seeds, args.steps,
                         predictor=args.predictor).metrics.as_dict()
        rows.append({"row": name, **r})
    print(f"\n{args.preset}, predictor {args.predictor}, seeds {seeds[0]}..{seeds[-1]} x {args.steps} steps\n")
    print("| row | env steps | train CPU s | detected | links >= C | mean reward |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['row']} | {r.get('timesteps', '')} | {r.get('train_cpu_s', '')} | {r['detection_rate']:.2%} | "
              f"{r['link_satisfaction']:.2%} | {r['mean_reward']:.3f} |")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"args": dataclasses.asdict(args), "rows": rows}, indent=2))
    return rows


def parse_args() -> Args:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for f in dataclasses.fields(Args):
        parser.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default)
    return Args(**vars(parser.parse_args()))


if __name__ == "__main__":
    main(parse_args())
