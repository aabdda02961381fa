"""A small episode loop for the learned controllers, on the central or the PettingZoo env.

Controllers with ``acts_on = "parallel"`` get the dict of agent observations
and return a dict of actions; all others get the central Dict observation.
Metrics (DESIGN.md section 7): detection rate, link satisfaction, mean
reward, mean power, median decision time.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np


def evaluate(controller: Any, preset: str, predictor: str, seeds: list[int], steps: int) -> dict[str, float]:
    """Run ``controller`` for each seed; both env layers give the same scenario for a seed."""
    import gymnasium as gym

    import covert_env
    from covert_env.config import make_config

    config = make_config(preset)
    parallel = getattr(controller, "acts_on", "central") == "parallel"
    det, sat, rew, power, dt = [], [], [], [], []
    for seed in seeds:
        if parallel:
            env = covert_env.parallel_env(config=config, predictor=predictor, max_cycles=steps)
            first = env.possible_agents[0]
        else:
            env = gym.make("CovertComm-v0", config=config, predictor=predictor, max_episode_steps=steps)
        obs, _ = env.reset(seed=seed)
        for _ in range(steps):
            t0 = time.perf_counter()
            action, _ = controller.predict(obs, deterministic=True)
            dt.append(time.perf_counter() - t0)
            obs, r, _, _, info = env.step(action)
            if parallel:
                r, info = r[first], info[first]
            det.append(info["detected"])
            sat.append(info["link_satisfaction"])
            rew.append(r)
            power.append(np.mean(info["tx_power"]))
        env.close()
    return {
        "detection_rate": float(np.mean(det)),
        "link_satisfaction": float(np.mean(sat)),
        "mean_reward": float(np.mean(rew)),
        "mean_power_mw": 1e3 * float(np.mean(power)),
        "decision_ms_median": 1e3 * float(np.median(dt)),
    }
