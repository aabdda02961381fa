"""The batch-first core through the vector env: sub-env i equals the single env reset with
seed + i over whole episodes, for every preset, every autoreset mode and both action forms."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import covert_env
from covert_env import CovertCommEnv, CovertCommVectorEnv
from covert_env.config import PRESETS


def _assert_same(single_obs, batch_obs, i):
    if isinstance(single_obs, dict):
        for key in single_obs:
            np.testing.assert_array_equal(single_obs[key], batch_obs[key][i], err_msg=key)
    else:
        np.testing.assert_array_equal(single_obs, batch_obs[i])


def _assert_info_same(info, infos, i):
    for key, value in info.items():
        np.testing.assert_array_equal(np.asarray(value), np.asarray(infos[key][i]), err_msg=key)
        assert infos[f"_{key}"][i]


def _actions(policy, rng, obs, B, N, flat, config):
    if policy == "random":
        return rng.uniform(-1.2, 1.2, (B, N)).astype(np.float32)  # out of range is clipped
    if flat:
        sl = covert_env.observation.central_flat_layout(config)["required_action"]
        return obs[:, sl]
    return obs["required_action"]


@pytest.mark.parametrize("preset", sorted(PRESETS))
@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_vector_env_equals_single_envs_over_whole_episodes(preset, mode):
    B, T = 3, 85  # one sensing window boundary per episode, then the autoreset
    policy = "random" if mode != AutoresetMode.SAME_STEP else "required"
    flat = mode == AutoresetMode.DISABLED  # the flat observation too, in one of the modes
    venv = gym.make_vec("covert_env:CovertComm-v0", num_envs=B, max_episode_steps=T, preset=preset,
                        autoreset_mode=mode, flatten_observation=flat)
    assert venv.metadata["autoreset_mode"] == mode and venv.autoreset_mode == mode
    singles = [gym.make("covert_env:CovertComm-v0", max_episode_steps=T, preset=preset, flatten_observation=flat)
               for _ in range(B)]
    obs, infos = venv.reset(seed=100)
    single = [env.reset(seed=100 + i) for i, env in enumerate(singles)]
    for i, (o, info) in enumerate(single):
        _assert_same(o, obs, i)
        _assert_info_same(info, infos, i)
    rng = np.random.default_rng(1)
    N = venv.unwrapped.config.ground.num_nodes
    for episode in range(2):
        for t in range(T):
            a = _actions(policy, rng, obs, B, N, flat, venv.unwrapped.config)
            obs, rewards, terms, truncs, infos = venv.step(a)
            for i, env in enumerate(singles):
                o, r, term, trunc, info = env.step(a[i])
                assert r == rewards[i] and term == terms[i] and trunc == truncs[i]
                if trunc and mode == AutoresetMode.SAME_STEP:
                    _assert_same(o, infos["final_obs"], i)
                    _assert_info_same(info, infos["final_info"], i)
                    o, info = env.reset()
                _assert_same(o, obs, i)
                _assert_info_same(info, infos, i)
        assert truncs.all()
        if mode == AutoresetMode.NEXT_STEP:
            obs, rewards, terms, truncs, infos = venv.step(np.zeros((B, N)))  # this step only resets
            assert (rewards == 0).all() and not truncs.any() and (infos["tx_power"] == 0).all()
            for i, env in enumerate(singles):
                o, info = env.reset()
                _assert_same(o, obs, i)
        elif mode == AutoresetMode.DISABLED:
            with pytest.raises(RuntimeError, match="reset"):
                venv.step(np.zeros((B, N)))
            obs, infos = venv.reset(options={"reset_mask": np.ones(B, dtype=bool)})
            for i, env in enumerate(singles):
                o, info = env.reset()
                _assert_same(o, obs, i)
    assert venv.observation_space.contains(obs)


def test_a_batch_of_one_is_the_gymnasium_env():
    venv = CovertCommVectorEnv(num_envs=1, preset="hard_flocking", max_episode_steps=None)
    env = CovertCommEnv(preset="hard_flocking")
    vo, _ = venv.reset(seed=7)
    o, _ = env.reset(seed=7)
    rng = np.random.default_rng(0)
    for _ in range(200):
        a = rng.uniform(-1, 1, 25)
        vo, vr, _, _, vi = venv.step(a[None])
        o, r, _, _, info = env.step(a)
        _assert_same(o, vo, 0)
        _assert_info_same(info, vi, 0)
        assert r == vr[0]


def test_wrong_shape_or_nan_in_one_sub_env_changes_nothing():
    venv = CovertCommVectorEnv(num_envs=3, max_episode_steps=None)
    ref = CovertCommVectorEnv(num_envs=3, max_episode_steps=None)
    venv.reset(seed=0)
    ref.reset(seed=0)
    a = np.zeros((3, 25))
    for bad, error, match in [
        (np.zeros(25), ValueError, r"shape \(3, 25\), got shape \(25,\)"),
        (np.zeros((3, 24)), ValueError, r"shape \(3, 25\)"),
        (np.where(np.arange(3)[:, None] == 2, np.nan, a), ValueError, r"\(env, node\) \[2, 0\]"),
        (np.where((np.arange(3)[:, None] == 1) & (np.arange(25) == 7), np.inf, a), ValueError, r"\(env, node\) \[1, 7\]"),
        (a.astype(bool), TypeError, "real numbers"),
    ]:
        with pytest.raises(error, match=match):
            venv.step(bad)
    # nothing moved: the next valid step equals that of an untouched env
    o1, r1, *_ = venv.step(a)
    o2, r2, *_ = ref.step(a)
    np.testing.assert_array_equal(r1, r2)
    for key in o1:
        np.testing.assert_array_equal(o1[key], o2[key])


def test_reset_mask_must_cover_every_sub_env():
    venv = CovertCommVectorEnv(num_envs=2, autoreset_mode="disabled")
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(seed=0, options={"reset_mask": np.array([True, False])})
    with pytest.raises(ValueError, match="autoreset_mode"):
        CovertCommVectorEnv(num_envs=2, autoreset_mode="sometimes")


def test_vector_render_shows_sub_env_zero():
    venv = CovertCommVectorEnv(num_envs=2, render_mode="rgb_array")
    venv.reset(seed=0)
    venv.step(np.ones((2, 25)))
    frame = venv.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    venv.close()


def test_memory_per_sub_env_is_small_and_windows_are_held_once():
    venv = CovertCommVectorEnv(num_envs=64, max_episode_steps=None)
    venv.reset(seed=0)
    assert venv.nbytes_per_env <= 0.3e6
    w = venv.sim.window
    assert w.threshold_dbm.dtype == np.float32
    assert w.known_buffer is w.threshold_buffer  # fading known: one array, not two


def test_sub_env_independent_of_batch_size_and_neighbours():
    """Sub-env 2 of a batch of 5 equals sub-env 0 of a batch of 1 with the same seed."""
    big = CovertCommVectorEnv(num_envs=5, preset="flocking", max_episode_steps=None)
    one = CovertCommVectorEnv(num_envs=1, preset="flocking", max_episode_steps=None)
    ob, _ = big.reset(seed=[3, 4, 9, 5, 6])
    oo, _ = one.reset(seed=[9])
    rng = np.random.default_rng(0)
    for _ in range(170):
        a = rng.uniform(-1, 1, (5, 25))
        ob, rb, *_ = big.step(a)
        oo, ro, *_ = one.step(a[2:3])
        assert rb[2] == ro[0]
        for key in ob:
            np.testing.assert_array_equal(ob[key][2], oo[key][0])
