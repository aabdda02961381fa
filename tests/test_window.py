"""The lazily built window (covert_env.window): built in blocks of steps, it gives the episodes
a build of the whole window at once gives, bit for bit: over whole episodes whose resets
abandon a window part-way and continue the same generators, for several block sizes, both
backends and the configurations whose windows differ (hidden fading, radiometer, another
air path-loss exponent, two words of bit sets); reading a whole-window field completes the
build without changing the episode; a reset with new generators leaves the old ones alone."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from covert_env import CovertCommEnv, CovertCommVectorEnv, CovertSimulator, kernels, make_config, window

S = 80  # the default sensing interval


def _episodes(monkeypatch, block_steps, backend="numba", B=3, T=85, num_episodes=3, read_window=False, **kwargs):
    """Obs, rewards and infos of ``num_episodes`` same-step-autoreset episodes of T steps (each
    reset abandons a window part-way and continues the generators), with windows built in
    blocks of ``block_steps`` (None: the whole window at once, as a build before the blocks)."""
    if block_steps is None:
        monkeypatch.setattr(window, "EAGER_BYTES", 2**62)
    else:
        monkeypatch.setattr(window, "EAGER_BYTES", 0)
        monkeypatch.setattr(window, "BLOCK_STEPS", block_steps)
    venv = CovertCommVectorEnv(num_envs=B, max_episode_steps=T, autoreset_mode=AutoresetMode.SAME_STEP,
                               backend=backend, **kwargs)
    interval = venv.config.sensing.sensing_interval
    assert venv.sim._windows.block_steps == (interval if block_steps is None else min(block_steps, interval))
    rng = np.random.default_rng(0)
    obs, infos = venv.reset(seed=21)
    trace = [obs, infos]
    for t in range(T * num_episodes):
        if read_window and t % 29 == 3:
            trace.append(venv.sim.window.threshold_dbm.copy())  # completes the build now
        action = rng.uniform(-1.2, 1.2, (B, venv.config.ground.num_nodes)) if t % 2 else obs["required_action"]
        trace.extend(venv.step(action))
    return trace


def _assert_same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        if isinstance(x, dict):
            assert x.keys() == y.keys()
            _assert_same([x[k] for k in x], [y[k] for k in x])
        else:
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("block_steps", [1, 7, 8])
@pytest.mark.parametrize("backend", kernels.BACKENDS)
def test_blocks_give_the_episodes_of_a_whole_window_build(monkeypatch, block_steps, backend):
    _assert_same(_episodes(monkeypatch, None, backend), _episodes(monkeypatch, block_steps, backend))


@pytest.mark.parametrize("kwargs", [
    {"fading_known": False},
    {"detector": "radiometer"},
    {"air_path_loss_exponent": 2.5, "preset": "hard_flocking_noisy"},
    {"num_nodes": 70, "num_uavs": 2, "required_links": 1},
    {"sensing_interval": 7},
], ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()))
def test_blocks_agree_on_the_configurations_whose_windows_differ(monkeypatch, kwargs):
    T = 20 if kwargs.get("sensing_interval") else 85
    _assert_same(_episodes(monkeypatch, None, T=T, **kwargs), _episodes(monkeypatch, 3, T=T, **kwargs))


def test_reading_the_whole_window_completes_it_and_changes_nothing(monkeypatch):
    eager = _episodes(monkeypatch, None, read_window=True)
    lazy = _episodes(monkeypatch, 8, read_window=True)
    _assert_same(eager, lazy)


def test_a_reset_continues_each_generator_where_a_whole_window_build_leaves_it(monkeypatch):
    """Sub-env generators after an abandoned window and a reset: the same state both ways; a
    reset with new generators does not draw from the old ones (they stay where the built
    blocks left them)."""
    config = make_config("paper")
    states = []
    for block_steps in (S, 8):
        sim = CovertSimulator(config, "oracle", num_envs=2, block_steps=block_steps)
        rngs = [np.random.default_rng(s) for s in (1, 2)]
        sim.reset(rngs)
        for _ in range(S + 3):  # into the second window's first block
            sim.step(np.full((2, 25), 1e-3))
        assert sim.window.built == (S if block_steps == S else 8)
        fresh = np.random.default_rng(7)
        sim.reset([rngs[0], fresh])  # sub-env 0 goes on, sub-env 1 starts afresh
        sim.window.complete()  # the new window's draws made, both ways
        states.append((rngs[0].bit_generator.state, rngs[1].bit_generator.state, sim.node_positions.copy(),
                       fresh.bit_generator.state))
    (eager0, eager1, eager_nodes, eager_fresh), (lazy0, lazy1, lazy_nodes, lazy_fresh) = states
    assert eager0 == lazy0 and eager_fresh == lazy_fresh  # the continued one: the rest of the window drawn first
    np.testing.assert_array_equal(eager_nodes, lazy_nodes)
    assert eager1 != lazy1  # the abandoned one: left where the lazy build stopped, 72 steps earlier


def test_a_batch_of_one_builds_its_window_whole_and_a_large_batch_in_two_blocks():
    one = CovertCommEnv()
    one.reset(seed=0)
    assert one.sim.window.built == S and one.sim.window.builder is None
    big = CovertSimulator(make_config("paper"), "oracle", num_envs=512)
    big.reset([np.random.default_rng(i) for i in range(512)])
    w = big.window
    assert w.built == window.BLOCK_STEPS and w.builder is not None
    for _ in range(window.BLOCK_STEPS):
        big.step(np.zeros((512, 25)))
    assert w.built == S and w.builder is None  # the step that entered the rest built the rest


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "8"])
def test_block_steps_is_checked(bad):
    with pytest.raises(ValueError, match="block_steps must be a positive int"):
        CovertSimulator(make_config("paper"), "oracle", num_envs=2, block_steps=bad)
