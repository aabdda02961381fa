"""The examples run (tiny budgets), and the envs take learned predictors by name."""

from __future__ import annotations

import numpy as np

import covert_env

from scripts import load_script



def test_quickstart_runs(capsys):
    module = load_script("examples/quickstart.py")
    summary = module.main(module.Args(steps=25))
    assert set(summary) == {"detection_rate", "link_satisfaction", "rx_ratio_max", "random_detection_rate"}
    assert 0.0 <= summary["detection_rate"] <= 1.0 and summary["link_satisfaction"] > 0.5
    assert "covert_first + gkae" in capsys.readouterr().out


def test_envs_take_gkae_by_name_and_forecast_well():
    """predictor="gkae" loads the shipped model; on the paper swarm its forecast of the
    next step stays within a few metres of the truth across a sensing instant."""
    env = covert_env.CovertCommEnv(predictor="gkae")
    obs, _ = env.reset(seed=4)
    errors = []
    for _ in range(120):
        forecast = obs["uav_forecast"].astype(float)
        obs, _, _, _, info = env.step(obs["required_action"])
        truth = info["uav_positions"].copy()
        truth[:, :2] -= env.sim.centre_xy
        errors.append(np.linalg.norm(forecast - truth, axis=1).max())
    assert max(errors) < 5.0
    penv = covert_env.parallel_env(predictor="kae", max_cycles=5)
    observations, _ = penv.reset(seed=0)
    while penv.agents:
        observations, *_ = penv.step({a: np.zeros(1) for a in penv.agents})
    assert observations["node_0"].shape == penv.observation_space("node_0").shape
