"""The environments: API conformance, the info contract, determinism, bad input."""

from __future__ import annotations

import types
import warnings

import gymnasium as gym
import numpy as np
import pytest

import covert_env
from covert_env import CovertCommEnv

INFO_KEYS = {
    "uav_positions": (4, 3),
    "node_positions": (25, 3),
    "tx_power": (25,),
    "received_power": (4,),
    "out_links": (25,),
}


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def check_info(info: dict, N: int = 25, L: int = 4) -> None:
    assert info["uav_positions"].shape == (L, 3)
    assert info["node_positions"].shape == (N, 3)
    assert info["tx_power"].shape == (N,)
    assert info["received_power"].shape == (L,)
    assert info["out_links"].shape == (N,)
    assert np.issubdtype(info["out_links"].dtype, np.integer)
    assert isinstance(info["detected"], bool)
    assert isinstance(info["connected"], bool)
    p_det = 0.5e-6
    assert info["rx_ratio"] == pytest.approx(info["received_power"].max() / p_det)
    assert info["detected"] == (info["rx_ratio"] > 1.0)


# ---------------------------------------------------------------- Gymnasium

def test_gymnasium_check_env_unwrapped():
    from gymnasium.utils.env_checker import check_env

    check_env(CovertCommEnv(render_mode="rgb_array"))


def test_sb3_check_env():
    from stable_baselines3.common.env_checker import check_env

    check_env(CovertCommEnv(), warn=False)


def test_registered_and_reachable_by_module_prefix():
    env = gym.make("covert_env:CovertComm-v0", preset="hard", num_nodes=12, required_links=3)
    assert env.spec.max_episode_steps == covert_env.DEFAULT_MAX_EPISODE_STEPS
    obs, info = env.reset(seed=0)
    assert obs["required_power_dbm"].shape == (12,)
    assert env.unwrapped.config.uav.uav_altitude_m == 150.0
    check_info(info, N=12)


def test_max_episode_steps_truncates():
    env = gym.make("covert_env:CovertComm-v0", max_episode_steps=7)
    env.reset(seed=1)
    for k in range(7):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert not terminated
    assert truncated


def test_info_contract_at_reset_and_every_step():
    env = CovertCommEnv()
    obs, info = env.reset(seed=3)
    check_info(info)
    assert not info["detected"] and info["tx_power"].sum() == 0.0
    for _ in range(100):  # crosses a sensing instant at step 80
        obs, _, _, _, info = env.step(obs["required_action"])
        check_info(info)
        assert obs in env.observation_space or env.observation_space.contains(obs)


def test_full_power_is_detected_and_silence_is_not():
    env = CovertCommEnv()
    env.reset(seed=0)
    _, r_full, _, _, info = env.step(np.ones(25))
    assert info["detected"] and info["connected"] and (info["out_links"] >= 5).all()
    _, r_silent, _, _, info = env.step(-np.ones(25))
    assert not info["detected"] and info["received_power"].max() == 0.0
    assert (info["out_links"] == 0).all() and not info["connected"] and env.sim.num_components() == 25
    assert r_silent == 0.0  # no satisfied node, no detection, no power
    assert r_full == pytest.approx(1.0 - 1.0 - 0.1)


def test_required_action_gives_every_node_c_links():
    """The float32 observation, passed back as the action, is enough for C links."""
    env = CovertCommEnv(predictor="oracle")
    obs, _ = env.reset(seed=5)
    for _ in range(200):
        obs, _, _, _, info = env.step(obs["required_action"])
        assert (info["out_links"] >= 5).all()
        assert info["link_satisfaction"] == 1.0


def test_bad_actions_raise_clear_errors():
    env = CovertCommEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"finite.*node index"):
        env.step(np.r_[np.nan, np.zeros(24)])
    with pytest.raises(ValueError, match="finite"):
        env.step(np.r_[np.zeros(24), np.inf])
    with pytest.raises(ValueError, match=r"shape \(25,\)"):
        env.step(np.zeros(3))
    _, _, _, _, info = env.step(np.full(25, 7.0))  # finite out of range: clipped to Pmax
    np.testing.assert_allclose(info["tx_power"], 0.1)


def _gym_episode(seed: int, steps: int, predictor: str = "constant_velocity", **kw):
    env = CovertCommEnv(predictor=predictor, **kw)
    env.action_space.seed(seed)
    obs, info = env.reset(seed=seed)
    trace = [info["uav_positions"], obs["link_threshold_dbm"]]
    for _ in range(steps):
        obs, reward, _, _, info = env.step(env.action_space.sample())
        trace += [reward, info["rx_ratio"], info["out_links"], info["uav_positions"], obs["uav_forecast"], obs["required_power_dbm"]]
    return trace


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("preset", ["paper", "patrol"])
def test_whole_episode_determinism(seed, preset):
    a = _gym_episode(seed, 200, preset=preset)
    b = _gym_episode(seed, 200, preset=preset)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    c = _gym_episode(seed + 100, 200, preset=preset)
    assert not np.array_equal(a[-3], c[-3])


def test_uav_motion_independent_of_actions_and_predictor():
    def flight(predictor, action):
        env = CovertCommEnv(predictor=predictor, preset="patrol")
        env.reset(seed=11)
        return np.stack([env.step(np.full(25, action))[4]["uav_positions"] for _ in range(170)])

    ref = flight("oracle", -1.0)
    np.testing.assert_array_equal(ref, flight("last_seen", 1.0))
    np.testing.assert_array_equal(ref, flight("constant_velocity", 0.0))


def test_oracle_forecast_is_the_true_next_position():
    env = CovertCommEnv(predictor="oracle")
    obs, _ = env.reset(seed=2)
    for _ in range(170):
        forecast = obs["uav_forecast"].astype(float).copy()
        obs, _, _, _, info = env.step(np.zeros(25))
        true_rel = info["uav_positions"].copy()
        true_rel[:, :2] -= env.sim.centre_xy
        np.testing.assert_allclose(forecast, true_rel, atol=1e-3)  # float32 observation


def test_sensing_refreshes_forecast_every_interval():
    env = CovertCommEnv(predictor="last_seen", sensing_interval=20, prediction_horizon=20)
    obs, info = env.reset(seed=4)
    sensed = info["uav_positions"].copy()
    for k in range(1, 41):
        forecast = obs["uav_forecast"].astype(float)
        expected = sensed.copy()
        expected[:, :2] -= env.sim.centre_xy
        np.testing.assert_allclose(forecast, expected, atol=1e-3)
        assert obs["forecast_age"][0] == pytest.approx(((k - 1) % 20) / 20)
        obs, _, _, _, info = env.step(np.zeros(25))
        if k % 20 == 0:
            sensed = info["uav_positions"].copy()


def test_hidden_fading_observes_outage_thresholds():
    env = CovertCommEnv(fading_known=False, outage_probability=0.1)
    obs, _ = env.reset(seed=0)
    first = obs["link_threshold_dbm"].copy()
    obs, _, _, _, _ = env.step(np.zeros(25))
    np.testing.assert_array_equal(first, obs["link_threshold_dbm"])  # no fading information leaks
    known = CovertCommEnv(fading_known=True)
    obs_known, _ = known.reset(seed=0)
    assert not np.array_equal(first, obs_known["link_threshold_dbm"])


def test_render_rgb_array():
    env = CovertCommEnv(render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.ones(25))
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.std() > 0
    env.close()


# ---------------------------------------------------------------- PettingZoo

def test_parallel_api():
    from pettingzoo.test import parallel_api_test

    parallel_api_test(covert_env.parallel_env(max_cycles=60), num_cycles=100)


def test_parallel_seed():
    from pettingzoo.test import parallel_seed_test

    parallel_seed_test(lambda: covert_env.parallel_env(max_cycles=60))


def test_aec_api_render_and_max_cycles():
    from pettingzoo.test import api_test, max_cycles_test, render_test

    api_test(covert_env.env(max_cycles=30), num_cycles=40)
    render_test(lambda render_mode=None: covert_env.env(render_mode=render_mode, max_cycles=15))
    max_cycles_test(types.SimpleNamespace(parallel_env=covert_env.parallel_env, env=covert_env.env))


def _pz_episode(seed: int, steps: int):
    env = covert_env.parallel_env(max_cycles=steps)
    obs, infos = env.reset(seed=seed)
    for agent in env.possible_agents:
        env.action_space(agent).seed(seed + int(agent.split("_")[1]))
    trace = []
    while env.agents:
        actions = {a: env.action_space(a).sample() for a in env.agents}
        obs, rewards, terms, truncs, infos = env.step(actions)
        trace += [obs["node_3"], rewards["node_0"], infos["node_0"]["rx_ratio"], env.state()]
    return trace


def test_parallel_whole_episode_determinism():
    a, b = _pz_episode(7, 180), _pz_episode(7, 180)
    assert len(a) == 4 * 180
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_parallel_matches_gymnasium_physics():
    """The same seed and powers give the same info in both environments."""
    pz = covert_env.parallel_env()
    ge = CovertCommEnv()
    _, infos = pz.reset(seed=9)
    _, info = ge.reset(seed=9)
    rng = np.random.default_rng(0)
    for _ in range(90):
        a = rng.uniform(-1, 1, 25)
        _, rewards, _, _, infos = pz.step({f"node_{i}": a[i : i + 1] for i in range(25)})
        _, reward, _, _, info = ge.step(a)
        assert rewards["node_0"] == reward
        for key in ("uav_positions", "tx_power", "received_power", "out_links"):
            np.testing.assert_array_equal(infos["node_4"][key], info[key])
        assert infos["node_0"] is not infos["node_24"]  # each agent its own dict, equal values
        np.testing.assert_array_equal(infos["node_0"]["out_links"], infos["node_24"]["out_links"])


def test_parallel_observation_layout():
    from covert_env.observation import node_layout

    env = covert_env.parallel_env(predictor="oracle")
    obs, _ = env.reset(seed=1)
    ge = CovertCommEnv(predictor="oracle")
    gobs, _ = ge.reset(seed=1)
    layout = node_layout(env.config)
    for i in (0, 13):
        row = obs[f"node_{i}"]
        assert row[layout["required_action"]][0] == pytest.approx(gobs["required_action"][i], abs=1e-6)
        np.testing.assert_allclose(row[layout["link_threshold_dbm_over_10"]] * 10, gobs["link_threshold_dbm"][i], atol=1e-4)
    assert env.state().shape == env.state_space.shape


def test_parallel_bad_actions():
    env = covert_env.parallel_env()
    env.reset(seed=0)
    actions = {a: np.zeros(1) for a in env.agents}
    with pytest.raises(ValueError, match="missing"):
        env.step({k: v for k, v in actions.items() if k != "node_2"})
    with pytest.raises(ValueError, match="node_5"):
        env.step({**actions, "node_5": np.array([np.nan])})
    with pytest.raises(ValueError, match="unknown agent"):
        env.step({**actions, "uav_0": np.zeros(1)})


def test_bad_configuration_through_the_envs():
    with pytest.raises(ValueError, match="max_power_w"):
        CovertCommEnv(max_power_w=-1.0)
    with pytest.raises(TypeError, match="unexpected keyword argument 'num_node'; did you mean 'num_nodes'"):
        covert_env.parallel_env(num_node=3)
    with pytest.raises(ValueError, match="max_cycles"):
        covert_env.parallel_env(max_cycles=0)
    with pytest.raises(ValueError, match="predictor"):
        CovertCommEnv(predictor="crystal_ball")


def test_make_without_importing_the_package_first():
    import subprocess
    import sys

    code = (
        "import gymnasium as gym, sys\n"
        "assert 'covert_env' not in sys.modules\n"
        "env = gym.make('covert_env:CovertComm-v0', uav_altitude_m=200.0)\n"
        "obs, info = env.reset(seed=0)\n"
        "print(env.spec.id, env.unwrapped.config.uav.uav_altitude_m)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["CovertComm-v0", "200.0"]


def test_simulate_command_writes_metrics_and_plot(tmp_path):
    import json

    from covert_uav.cli import main

    assert main(["simulate", "--steps", "30", "--out", str(tmp_path), "--predictor", "last_seen"]) == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert 0.0 <= metrics["detection_rate"] <= 1.0 and metrics["link_satisfaction"] == 1.0
    assert (tmp_path / "episode.png").stat().st_size > 10_000
    assert main(["simulate", "--steps", "0", "--out", str(tmp_path)]) == 2


def test_gym_reset_rejects_options():
    env = CovertCommEnv()
    env.reset(seed=0, options={})
    with pytest.raises(ValueError, match="uav_altitude_m"):
        env.reset(seed=0, options={"uav_altitude_m": 100.0})


# ------------------------------------------------------------- vector env

def test_vector_env_equals_single_envs_over_whole_episodes():
    """Sub-env i of make_vec(seed=s) is CovertCommEnv reset with seed s + i, across
    sensing windows, truncation and the NEXT_STEP autoreset."""
    B, T = 3, 170
    venv = gym.make_vec("covert_env:CovertComm-v0", num_envs=B, max_episode_steps=T, preset="hard")
    assert isinstance(venv, covert_env.CovertCommVectorEnv)
    obs, infos = venv.reset(seed=20)
    singles = [CovertCommEnv(preset="hard") for _ in range(B)]
    first = [e.reset(seed=20 + i) for i, e in enumerate(singles)]
    for i, (o, _) in enumerate(first):
        for key in o:
            np.testing.assert_array_equal(o[key], obs[key][i])
    rng = np.random.default_rng(1)
    for t in range(T):
        a = rng.uniform(-1, 1, (B, 25)).astype(np.float32)
        a[0] = obs["required_action"][0]  # one connected network among the random ones
        obs, rewards, terms, truncs, infos = venv.step(a)
        for i, env in enumerate(singles):
            o, r, _, _, info = env.step(a[i])
            assert r == pytest.approx(rewards[i], abs=1e-12)
            for key in o:
                np.testing.assert_array_equal(o[key], obs[key][i])
            for key in ("uav_positions", "tx_power", "rx_ratio", "detected", "out_links", "connected", "link_satisfaction"):
                np.testing.assert_allclose(np.asarray(info[key], float), np.asarray(infos[key][i], float), rtol=1e-12)
            np.testing.assert_allclose(info["received_power"], infos["received_power"][i], rtol=1e-12)
        assert not terms.any() and truncs.all() == (t == T - 1)
    obs, rewards, terms, truncs, infos = venv.step(np.zeros((B, 25)))  # autoreset step
    assert (rewards == 0).all() and not truncs.any() and (infos["tx_power"] == 0).all()
    assert venv.observation_space.contains(obs)


def test_vector_env_bad_input():
    venv = covert_env.CovertCommVectorEnv(num_envs=2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(2, 25\)"):
        venv.step(np.zeros(25))
    a = np.zeros((2, 25))
    a[1, 3] = np.nan
    with pytest.raises(ValueError, match=r"\(env, node\) \[1, 3\]"):
        venv.step(a)
    with pytest.raises(ValueError, match="num_envs"):
        covert_env.CovertCommVectorEnv(num_envs=0)
