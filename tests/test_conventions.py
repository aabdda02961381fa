"""Gymnasium and PettingZoo conventions of the environment layers, and strict actions."""

from __future__ import annotations

import datetime

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import pprint_registry

import covert_env
from covert_env import CovertCommEnv, CovertCommVectorEnv
from covert_env.observation import CENTRAL_KEYS, WARDEN_CENTRAL_KEYS, WARDEN_NODE_COLUMNS, central_flat_layout, node_layout


@pytest.mark.parametrize("make", [CovertCommEnv, covert_env.parallel_env, CovertCommVectorEnv])
def test_unknown_keyword_is_a_type_error_with_a_suggestion(make):
    with pytest.raises(TypeError, match=r"unexpected keyword argument 'frameskip'") as err:
        make(frameskip=4)
    for name in ("preset", "predictor", "render_mode"):
        assert name in str(err.value)
    with pytest.raises(TypeError, match="did you mean 'uav_altitude_m'"):
        make(uav_altitude=100.0)


def test_parallel_env_lists_max_cycles_among_its_keywords():
    with pytest.raises(TypeError, match="max_cycles"):
        covert_env.parallel_env(max_cycle=5)


def test_registered_in_the_package_namespace():
    listing = pprint_registry(disable_print=True)
    section = listing.split("===== covert_env =====")[1].split("=====")[0]
    assert "CovertComm-v0" in section and "covert_env/CovertComm-v0" in section
    assert "===== gym_env =====" not in listing
    env = gym.make("covert_env/CovertComm-v0")
    assert isinstance(env.unwrapped, CovertCommEnv)


@pytest.mark.parametrize("bad, error", [
    (np.ones(25, dtype=bool), TypeError),
    (np.ones(25, dtype=complex), TypeError),
    (np.array(["0.5"] * 25), TypeError),
    (np.array([0.5] * 24 + [None], dtype=object), TypeError),
    (np.ma.masked_array(np.zeros(25), mask=True), TypeError),
    (np.array([datetime.datetime(2026, 1, 1)] * 25, dtype="datetime64[s]"), TypeError),
    ([2**70] * 25, TypeError),
    (None, TypeError),
    (np.zeros((5, 5)), ValueError),
    (np.zeros((1, 25)), ValueError),
    (np.zeros(24), ValueError),
    (np.full(25, np.nan), ValueError),
])
def test_strict_actions_refused_with_clear_errors(bad, error):
    env = CovertCommEnv()
    env.reset(seed=0)
    with pytest.raises(error, match="action"):
        env.step(bad)
    # a list of numbers is fine, and out-of-range values are clipped
    env.step([0.0] * 24 + [3.0])


def test_parallel_actions_are_strict_too():
    env = covert_env.parallel_env()
    env.reset(seed=0)
    good = {a: np.zeros(1, np.float32) for a in env.agents}
    for bad, error in [(np.array([True]), TypeError), (np.zeros(2), ValueError), (np.array([1 + 1j]), TypeError)]:
        with pytest.raises(error, match="node_3"):
            env.step({**good, "node_3": bad})
    env.step({**good, "node_3": 0.5})  # a plain number is one action


@pytest.mark.parametrize("warden_feedback", [False, True])
def test_flat_observation_is_a_finite_box_with_the_documented_layout(warden_feedback):
    flat = gym.make("covert_env:CovertComm-v0", flatten_observation=True, warden_feedback=warden_feedback)
    plain = gym.make("covert_env:CovertComm-v0", warden_feedback=warden_feedback)
    assert isinstance(flat.observation_space, gym.spaces.Box)
    assert np.isfinite(flat.observation_space.low).all() and np.isfinite(flat.observation_space.high).all()
    fo, _ = flat.reset(seed=3)
    po, _ = plain.reset(seed=3)
    layout = central_flat_layout(flat.unwrapped.config, warden_feedback)
    assert list(layout) == [k for k in CENTRAL_KEYS if warden_feedback or k not in WARDEN_CENTRAL_KEYS]
    assert set(po) == set(layout) and flat.observation_space.shape == (max(s.stop for s in layout.values()),)
    for _ in range(3):
        assert flat.observation_space.contains(fo)
        for key, cols in layout.items():
            np.testing.assert_array_equal(fo[cols], po[key].ravel())
        a = po["required_action"]
        fo, *_ = flat.step(a)
        po, *_ = plain.step(a)


def test_default_observations_hold_no_warden_side_value():
    """last step's received power at the UAVs and the detection flag are the warden's: a central
    unit or a node does not measure them, so they are in no default observation and change no
    default value; warden_feedback=True adds them (the same values as the state says) and nothing else."""
    assert set(WARDEN_CENTRAL_KEYS) == {"last_rx_ratio_log10"}
    assert set(WARDEN_NODE_COLUMNS) == {"last_rx_ratio_log10", "last_detected"}
    central, central_wf = CovertCommEnv(preset="hard"), CovertCommEnv(preset="hard", warden_feedback=True)
    nodes, nodes_wf = covert_env.parallel_env(preset="hard"), covert_env.parallel_env(preset="hard", warden_feedback=True)
    assert not set(WARDEN_CENTRAL_KEYS) & set(central.observation_space.spaces)
    lay, lay_wf = node_layout(nodes.config), node_layout(nodes.config, warden_feedback=True)
    assert not set(WARDEN_NODE_COLUMNS) & set(lay) and set(lay_wf) - set(lay) == set(WARDEN_NODE_COLUMNS)
    assert nodes.observation_space("node_0").shape[0] + 2 == nodes_wf.observation_space("node_0").shape[0]
    co, _ = central.reset(seed=2)
    cw, _ = central_wf.reset(seed=2)
    no, _ = nodes.reset(seed=2)
    nw, _ = nodes_wf.reset(seed=2)
    full = np.ones(25, np.float32)  # full power: detected, so the feedback is not all zeros
    for _ in range(3):
        co, *_ = central.step(full)
        cw, _, _, _, info = central_wf.step(full)
        no, *_ = nodes.step({a: full[:1] for a in nodes.agents})
        nw, *_ = nodes_wf.step({a: full[:1] for a in nodes_wf.agents})
        for key in co:
            np.testing.assert_array_equal(co[key], cw[key])
        assert cw["last_rx_ratio_log10"][0] == pytest.approx(np.log10(info["rx_ratio"]), abs=1e-5)
        row, row_wf = no["node_7"], nw["node_7"]
        for name, cols in lay.items():
            np.testing.assert_array_equal(row[cols], row_wf[lay_wf[name]])
        assert row_wf[lay_wf["last_detected"]][0] == float(info["detected"]) == 1.0
        assert covert_env.parallel_env(preset="hard").state_space.shape[0] + 2 * 25 == nodes_wf.state_space.shape[0]


def test_every_observation_space_is_finite():
    env = covert_env.parallel_env()
    space = env.observation_space("node_0")
    assert np.isfinite(space.low).all() and np.isfinite(space.high).all()
    assert np.isfinite(env.state_space.low).all() and np.isfinite(env.state_space.high).all()
    for box in CovertCommEnv().observation_space.spaces.values():
        assert np.isfinite(box.low).all() and np.isfinite(box.high).all()
    obs, _ = env.reset(seed=0)
    for _ in range(100):
        obs, *_ = env.step({a: np.ones(1, np.float32) for a in env.agents})
        assert all(space.contains(o) for o in obs.values())
    assert env.state_space.contains(env.state())


def test_parallel_env_has_np_random_and_state_needs_reset():
    env = covert_env.parallel_env()
    with pytest.raises(RuntimeError, match="reset"):
        env.state()
    env.reset(seed=5)
    first = env.np_random.random()
    env.reset(seed=5)
    assert env.np_random.random() == first


def test_step_after_the_episode_returns_empty_dicts_and_infos_are_separate():
    env = covert_env.parallel_env(max_cycles=2)
    _, infos = env.reset(seed=0)
    assert infos["node_0"] is not infos["node_1"]
    actions = {a: np.zeros(1, np.float32) for a in env.possible_agents}
    env.step(actions)
    *_, truncs, infos = env.step(actions)
    assert all(truncs.values()) and env.agents == []
    assert env.step(actions) == ({}, {}, {}, {}, {})


def test_aec_dead_agent_takes_none_and_a_real_action_changes_nothing():
    env = covert_env.env(max_cycles=1)
    env.reset(seed=0)
    for agent in list(env.agents):  # one cycle: everyone truncated
        env.step(np.zeros(1, np.float32))
    agent = env.agent_selection
    assert env.truncations[agent]
    with pytest.raises(ValueError, match="only valid action is None"):
        env.step(np.zeros(1, np.float32))
    assert env.agent_selection == agent  # unchanged, and stepping with None still works
    while env.agents:
        env.step(None)
