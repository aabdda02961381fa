"""The radiometer warden through the environments: detections follow the probability,
and nothing else changes with the detector."""

from __future__ import annotations

import math

import numpy as np

from covert_env import CovertCommEnv, CovertCommVectorEnv


def test_drawn_detections_follow_the_probability_binomial():
    venv = CovertCommVectorEnv(num_envs=16, preset="hard", detector="radiometer", max_episode_steps=None)
    obs, _ = venv.reset(seed=3)
    p_sum = drawn = var = 0.0
    for _ in range(400):
        obs, rewards, _, _, info = venv.step(obs["required_action"])
        p = info["detection_probability"]
        assert ((p >= 0) & (p <= 1)).all()
        np.testing.assert_allclose(p, 1 - np.prod(1 - info["uav_detection_probability"], axis=1), rtol=1e-12)
        p_sum += p.sum()
        var += (p * (1 - p)).sum()
        drawn += info["detected"].sum()
    assert 0 < p_sum / (16 * 400) < 1
    assert abs(drawn - p_sum) < 4 * math.sqrt(var)


def test_motion_fading_and_sensing_do_not_depend_on_the_detector():
    envs = {d: CovertCommEnv(preset="hard_flocking_noisy", detector=d) for d in ("aggregate", "per_node", "radiometer")}
    out = {}
    for name, env in envs.items():
        obs, info = env.reset(seed=8)
        rows = []
        for _ in range(170):
            obs, reward, _, _, info = env.step(np.zeros(25))
            rows.append((info["uav_positions"], info["forecast_next"], obs["link_threshold_dbm"]))
        out[name] = rows
    for name in ("per_node", "radiometer"):
        for a, b in zip(out["aggregate"], out[name]):
            for x, y in zip(a, b):
                np.testing.assert_array_equal(x, y)


def test_reward_uses_the_expected_penalty():
    env = CovertCommEnv(preset="hard", detector="radiometer", detection_penalty=2.0, power_penalty=0.0)
    obs, _ = env.reset(seed=0)
    for _ in range(50):
        obs, reward, _, _, info = env.step(np.ones(25))
        expected = info["link_satisfaction"] - 2.0 * info["detection_probability"]
        assert reward == expected or math.isclose(reward, expected, rel_tol=1e-12, abs_tol=1e-12)
