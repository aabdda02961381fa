"""The last input holes, closed: each bad input is refused at the call that is wrong, with a
ValueError or TypeError naming the parameter, and nothing changes (the env then steps
bit-identically to a twin that never saw it); observations do not alias internal state."""

from __future__ import annotations

import numpy as np
import pytest

import covert_env
import predictors
from covert_env.config import make_config
from covert_env.mobility import simulate_trajectory

N = 25


def _same(a, b) -> None:
    """Bit-identical observations / infos (dicts of arrays or arrays)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            _same(a[k], b[k])
    else:
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_huge_finite_actions_are_clipped_and_nan_is_refused_without_change():
    env, twin = covert_env.CovertCommEnv(), covert_env.CovertCommEnv()
    env.reset(seed=0)
    twin.reset(seed=0)
    for huge, clipped in ((1e308, 1.0), (-1e308, -1.0), (3e38, 1.0)):  # 25 x 1e308 overflows a sum
        got, want = env.step(np.full(N, huge)), twin.step(np.full(N, clipped))
        for g, w in zip(got, want):
            _same(g, w)
    bad = np.full(N, 1e308)
    bad[7] = np.nan
    with pytest.raises(ValueError, match=r"action must be finite; got .*nan.* at node index\(es\) \[7\]"):
        env.step(bad)
    bad[7] = -np.inf
    with pytest.raises(ValueError, match=r"action must be finite; got .*-inf.* \[7\]"):
        env.step(bad)
    for g, w in zip(env.step(np.zeros(N)), twin.step(np.zeros(N))):
        _same(g, w)


def test_vector_env_clips_huge_actions_and_names_the_bad_entry():
    env = covert_env.CovertCommVectorEnv(num_envs=3)
    twin = covert_env.CovertCommVectorEnv(num_envs=3)
    env.reset(seed=4)
    twin.reset(seed=4)
    huge = np.full((3, N), 1e308)
    huge[2] = -1e308
    want = np.ones((3, N))
    want[2] = -1.0
    for g, w in zip(env.step(huge), twin.step(want)):
        _same(g, w)
    huge[1, 3] = np.inf
    with pytest.raises(ValueError, match=r"actions must be finite; got .*inf at \(env, node\) \[1, 3\]"):
        env.step(huge)
    for g, w in zip(env.step(np.zeros((3, N))), twin.step(np.zeros((3, N)))):
        _same(g, w)


def _aec_cycle(env, action=0.25):
    for _ in range(len(env.agents)):
        env.step(np.array([action], dtype=np.float32))


def test_aec_env_checks_each_action_at_its_own_turn_and_never_jams():
    env, twin = covert_env.env(), covert_env.env()
    env.reset(seed=0)
    twin.reset(seed=0)
    with pytest.raises(ValueError, match=r"action of node_0 must be finite"):
        env.step(np.array([np.nan]))
    assert env.agent_selection == "node_0"  # refused at node_0's turn; node_0 acts again
    for agent in twin.agents[:-1]:
        env.step(np.array([0.25], dtype=np.float32))
        twin.step(np.array([0.25], dtype=np.float32))
    assert env.agent_selection == twin.agent_selection == f"node_{N - 1}"
    for bad, err, pattern in ((np.array([np.inf]), ValueError, "finite"), (np.zeros(2), ValueError, "one number"),
                              ("loud", TypeError, "real numbers"), (None, TypeError, "real numbers")):
        with pytest.raises(err, match=rf"action of node_{N - 1} .*{pattern}"):
            env.step(bad)
        assert env.agent_selection == f"node_{N - 1}"
    env.step(np.array([1e308]))  # huge but finite: clipped to 1
    twin.step(np.array([1.0], dtype=np.float32))
    _same(env.observe("node_0"), twin.observe("node_0"))
    assert env.rewards == twin.rewards
    _aec_cycle(env)  # and the next cycle runs as the twin's
    _aec_cycle(twin)
    _same(env.observe("node_3"), twin.observe("node_3"))
    _same(env.state(), twin.state())


def test_parallel_env_observations_do_not_alias_its_state():
    env, twin = covert_env.parallel_env(), covert_env.parallel_env()
    obs, _ = env.reset(seed=1)
    twin.reset(seed=1)
    state = env.state().copy()
    for value in obs.values():
        value[:] = 99.0
    _same(env.state(), state)
    actions = {a: np.array([0.1], dtype=np.float32) for a in env.agents}
    got, want = env.step(actions), twin.step(actions)
    obs = got[0]
    for g, w in zip(got, want):
        _same(g, w)
    obs["node_0"][0] = -5.0
    _same(env.state(), twin.state())
    assert obs["node_1"][0] == want[0]["node_1"][0]  # one agent's observation is not another's


@pytest.mark.parametrize("make", [covert_env.CovertCommEnv, covert_env.parallel_env,
                                  lambda **kw: covert_env.CovertCommVectorEnv(num_envs=2, **kw)],
                         ids=["gym", "parallel", "vector"])
def test_a_track_length_too_short_for_the_predictor_is_refused_at_construction(make):
    with pytest.raises(ValueError, match=r"track_length=5 is too short for predictor 'gkae'.*at least 9.*gkae\+tracker"):
        make(predictor="gkae", track_length=5)
    env = make(predictor="gkae+tracker", track_length=5)  # a tracker accepts short tracks
    env.reset(seed=0)


def test_a_short_track_sensed_directly_names_track_length():
    p = predictors.get("gkae")
    tracks = simulate_trajectory(make_config("paper"), 5, np.random.default_rng(0))[None]
    with pytest.raises(ValueError, match=r"at least 9, got H=5.*set track_length >= 9"):
        p.sense(tracks, 20)


@pytest.mark.parametrize("name", ["gkae", "kae", "gru", "transformer"])
def test_learned_predictors_refuse_huge_tracks_naming_the_tracks(name):
    p = predictors.get(name)
    track = simulate_trajectory(make_config("paper"), 10, np.random.default_rng(0))
    for scale in (1e300, 1e50):
        with pytest.raises(ValueError, match=r"^tracks: .*coordinates reach") as err:
            p.predict(track * scale, 20)
        assert "horizon" not in str(err.value)
    assert np.isfinite(p.predict(track, 20)).all()  # the same tracks at their own scale forecast


@pytest.mark.parametrize("make", [covert_env.CovertCommEnv, covert_env.parallel_env, covert_env.CovertCommVectorEnv])
def test_a_preset_and_a_config_together_are_refused_naming_both(make):
    with pytest.raises(ValueError, match=r"give preset or config, not both \(got preset='hard' and a config"):
        make(preset="hard", config=make_config("paper"))
    env = make(config=make_config("hard"))  # the config alone (the default preset is not "given")
    assert env.config == make_config("hard")


def test_the_parallel_env_refuses_the_spaces_of_an_unknown_agent():
    env = covert_env.parallel_env()
    assert env.action_space("node_24") is env.action_space("node_0")
    for space in (env.action_space, env.observation_space):
        with pytest.raises(ValueError, match=r"unknown agent 'node_25'; agents are node_0..node_24"):
            space("node_25")
