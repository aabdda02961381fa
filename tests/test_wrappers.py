"""covert_env.wrappers: env checkers clean, the scaled observation by hand and within fixed bounds,
the gate and residual actions against the closed form, the vector twins equal the single env."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import covert_env
from covert_env.observation import central_flat_layout
from covert_env.wrappers import (GateAction, GateVectorAction, ResidualAction, ResidualVectorAction, ScaledObservation,
                                 ScaledVectorObservation, closed_form_action, scaled_flat, scaled_space)

WRAPPED = {
    "scaled": lambda e: ScaledObservation(e),
    "gate": lambda e: GateAction(ScaledObservation(e)),
    "gate_box": lambda e: GateAction(ScaledObservation(e), discrete=False),
    "residual": lambda e: ResidualAction(ScaledObservation(e)),
}


@pytest.mark.parametrize("name", list(WRAPPED))
def test_env_checkers_are_clean(name):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = WRAPPED[name](covert_env.CovertCommEnv(preset="hard_flocking"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check(env)
        gym_check(env, skip_render_check=True)
    # Gymnasium always notes that a wrapped env differs from its unwrapped one; nothing else
    messages = [str(w.message) for w in caught if "is different from the unwrapped version" not in str(w.message)]
    assert messages == []


def test_scaled_observation_by_hand_and_within_its_fixed_bounds():
    config = covert_env.make_config("hard_flocking")
    env = ScaledObservation(gym.make("covert_env:CovertComm-v0", preset="hard_flocking", predictor="constant_velocity"))
    raw = gym.make("covert_env:CovertComm-v0", preset="hard_flocking", predictor="constant_velocity")
    obs, _ = env.reset(seed=3)
    robs, _ = raw.reset(seed=3)
    lay = central_flat_layout(config)
    pmax_dbm, pdet_dbm = 20.0, 10 * math.log10(5e-7) + 30
    rng = np.random.default_rng(0)
    seen = []
    for t in range(300):
        np.testing.assert_allclose(obs[lay["required_power_dbm"]], (robs["required_power_dbm"] - pmax_dbm) / 10, atol=1e-5)
        np.testing.assert_allclose(obs[lay["node_xy"]], robs["node_xy"].ravel() / 250.0, atol=1e-6)
        np.testing.assert_allclose(obs[lay["uav_forecast"]], robs["uav_forecast"].ravel() / 1000.0, atol=1e-6)
        np.testing.assert_allclose(obs[lay["uav_gain_db"]], (robs["uav_gain_db"].ravel() + pmax_dbm - pdet_dbm) / 10,
                                   atol=1e-5)
        assert env.observation_space.contains(obs)
        seen.append(obs)
        a = rng.uniform(-1, 1, 25).astype(np.float32)
        obs, *_ = env.step(a)
        robs, *_ = raw.step(a)
    seen = np.array(seen)
    # the point of the scaling: every feature of order one (the raw std of UAV positions is ~260 m, of dB ~20)
    assert seen.std(axis=0).max() < 2.0
    space = scaled_space(config)
    assert np.isfinite(space.low).all() and np.isfinite(space.high).all() and space.shape == (838,)
    with pytest.raises(ValueError, match="flatten_observation=False"):
        ScaledObservation(gym.make("covert_env:CovertComm-v0", flatten_observation=True))
    with pytest.raises(TypeError, match="covert_env environment"):
        ScaledObservation(gym.make("Pendulum-v1"))


def test_gate_and_residual_actions_against_the_closed_form():
    base = lambda: gym.make("covert_env:CovertComm-v0", preset="hard", predictor="constant_velocity")
    gate, residual, plain = GateAction(base()), ResidualAction(base(), scale=0.5), base()
    obs, _ = plain.reset(seed=1)
    gate.reset(seed=1)
    residual.reset(seed=1)
    keep = np.zeros(25, dtype=np.int64)
    keep[::2] = 1
    for _ in range(3):
        np.testing.assert_array_equal(closed_form_action(gate), obs["required_action"])
        expected = np.where(keep == 1, obs["required_action"], -1.0).astype(np.float32)
        np.testing.assert_array_equal(gate.action(keep), expected)
        np.testing.assert_array_equal(residual.action(np.zeros(25)), obs["required_action"])
        np.testing.assert_allclose(residual.action(np.full(25, -1.0)), np.clip(obs["required_action"] - 0.5, -1, 1),
                                   atol=1e-7)
        _, _, _, _, gi = gate.step(keep)
        _, _, _, _, ri = residual.step(np.zeros(25))
        obs, _, _, _, pi = plain.step(obs["required_action"])
        assert ri["link_satisfaction"] == pi["link_satisfaction"] == 1.0  # a = 0: the per-node closed form
        assert gi["link_satisfaction"] <= 13 / 25
        np.testing.assert_array_equal(gi["tx_power"][1::2], 0.0)
    with pytest.raises(ValueError, match="0 \\(silent\\) or 1 \\(keep\\)"):
        gate.step(np.full(25, 2))
    with pytest.raises(ValueError, match="residual action must be finite"):
        residual.step(np.full(25, np.nan))
    with pytest.raises(ValueError, match="scale must be"):
        ResidualAction(base(), scale=0.0)


def test_vector_twins_equal_the_single_env_wrappers():
    B = 3
    venv = ResidualVectorAction(ScaledVectorObservation(
        gym.make_vec("covert_env:CovertComm-v0", num_envs=B, preset="hard", predictor="constant_velocity")), scale=0.7)
    singles = [ResidualAction(ScaledObservation(gym.make("covert_env:CovertComm-v0", preset="hard",
                                                         predictor="constant_velocity")), scale=0.7) for _ in range(B)]
    obs, _ = venv.reset(seed=10)
    single = [e.reset(seed=10 + i)[0] for i, e in enumerate(singles)]
    rng = np.random.default_rng(2)
    for _ in range(5):
        for i in range(B):
            np.testing.assert_array_equal(obs[i], single[i])
        assert venv.observation_space.contains(obs)
        a = rng.uniform(-1, 1, (B, 25)).astype(np.float32)
        obs, r, *_ = venv.step(a)
        out = [e.step(a[i]) for i, e in enumerate(singles)]
        single = [o[0] for o in out]
        np.testing.assert_allclose(r, [o[1] for o in out])
    gvenv = GateVectorAction(gym.make_vec("covert_env:CovertComm-v0", num_envs=B, preset="hard"))
    dict_obs, _ = gvenv.reset(seed=0)
    np.testing.assert_array_equal(gvenv.actions(np.ones((B, 25), int)), dict_obs["required_action"])
    np.testing.assert_array_equal(scaled_flat(dict_obs, gvenv.unwrapped.config)[1],
                                  scaled_flat({k: v[1] for k, v in dict_obs.items()}, gvenv.unwrapped.config))
