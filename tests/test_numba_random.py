"""The compiled fading draws (covert_env._numba_random) against numpy's own: tens of millions of
float32 exponential draws bit for bit across seeds and chunk shapes, the generator's state
equal afterwards and numpy's next draws equal (odd counts leave a kept half word), the rare
branches covered, the C library's expf/log1pf on every input they can get, the import check
able to fail, other bit generators left to numpy, and whole episodes through the envs equal
with the compiled draws on and off."""

from __future__ import annotations

import ctypes
import ctypes.util

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from numba import njit

from covert_env import CovertCommEnv, CovertCommVectorEnv, CovertSimulator, _numba_kernels, _numba_random, make_config
from covert_env import kernels

F32 = np.float32


def _numpy_draws(rng, n):
    return rng.standard_exponential(n, dtype=F32)


def _same(a, b):
    np.testing.assert_array_equal(np.asarray(a, dtype=F32).view(np.uint32), np.asarray(b, dtype=F32).view(np.uint32))


@pytest.mark.parametrize("seed", range(4))
def test_tens_of_millions_of_draws_are_numpys_and_leave_numpys_state(seed):
    """8 M draws per seed (32 M in all) in chunks of several shapes: (generators, draws each)."""
    branches = np.zeros(3, dtype=np.int64)
    mine = [np.random.default_rng([seed, b]) for b in range(16)]
    ref = [np.random.default_rng([seed, b]) for b in range(16)]
    addresses = _numba_random.state_addresses(mine)
    for rows, n in ((16, 1), (16, 7), (3, 300), (16, 2400), (1, 999_999), (16, 250_001), (5, 12_345)):
        out = np.empty((rows, n), dtype=F32)
        _numba_random.fill(addresses[:rows], out)
        for b in range(rows):
            _same(out[b], _numpy_draws(ref[b], n))
    for b in range(16):
        assert mine[b].bit_generator.state == ref[b].bit_generator.state
        _same(_numpy_draws(mine[b], 101), _numpy_draws(ref[b], 101))
    one = np.empty(2_000_001, dtype=F32)  # the rare branches, counted on the same code
    _numba_random.fill_counting(addresses[0], one, branches)
    _same(one, _numpy_draws(ref[0], len(one)))
    assert branches[1] >= 200 and branches[2] >= 5_000, branches  # the tail (about 1 in 2,200) and the wedge
    assert 0 < (one > _numba_random.R).sum() <= branches[1]  # only the tail goes beyond r


@pytest.mark.parametrize("count", [1, 2, 3, 5, 8, 999])
def test_odd_counts_then_numpys_other_draws_go_on_exactly(count):
    """A kept half word after an odd count: numpy's uint32 users take it, 64-bit users do not."""
    mine, ref = np.random.default_rng(count), np.random.default_rng(count)
    out = np.empty((1, count), dtype=F32)
    _numba_random.fill(_numba_random.state_addresses([mine]), out)
    _same(out[0], _numpy_draws(ref, count))
    assert mine.bit_generator.state == ref.bit_generator.state
    if count == 1:  # (accepted at once here: a half word is kept)
        assert mine.bit_generator.state["has_uint32"] == 1
    assert mine.random(dtype=F32) == ref.random(dtype=F32)  # a uint32 (the kept half first)
    np.testing.assert_array_equal(mine.integers(0, 2**40, 9), ref.integers(0, 2**40, 9))
    np.testing.assert_array_equal(mine.integers(0, 1000, 9, dtype=np.uint32), ref.integers(0, 1000, 9, dtype=np.uint32))
    assert mine.random() == ref.random()
    _same(_numpy_draws(mine, 3), _numpy_draws(ref, 3))
    assert mine.bit_generator.state == ref.bit_generator.state


def test_draws_continue_a_generator_numpy_has_used_and_skip_is_numpys_discarded_draws():
    mine, ref = np.random.default_rng(5), np.random.default_rng(5)
    for g in (mine, ref):
        g.random(3)
        g.random(dtype=F32)  # a half word kept
        g.bit_generator.advance(12345)  # numpy's jump, then draws
    address = _numba_random.state_addresses([mine])
    out = np.empty((1, 10_001), dtype=F32)
    _numba_random.fill(address, out)
    _same(out[0], _numpy_draws(ref, 10_001))
    _numba_random.skip(address, 77_777)
    _numpy_draws(ref, 77_777)
    assert mine.bit_generator.state == ref.bit_generator.state
    _numba_random.skip(address, 0)
    assert mine.bit_generator.state == ref.bit_generator.state


def test_the_same_generator_twice_draws_one_stream_in_order():
    rng, ref = np.random.default_rng(9), np.random.default_rng(9)
    out = np.empty((2, 501), dtype=F32)
    _numba_random.fill(_numba_random.state_addresses([rng, rng]), out)
    _same(out.ravel(), _numpy_draws(ref, 1002))


def test_other_bit_generators_are_left_to_numpy():
    class Mine(np.random.PCG64):
        pass

    for bit_generator in (np.random.PCG64DXSM(1), np.random.Philox(1), np.random.MT19937(1), Mine(1)):
        assert _numba_random.state_addresses([np.random.default_rng(0), np.random.Generator(bit_generator)]) is None
    assert _numba_random.state_addresses([np.random.default_rng(0)]).dtype == np.int64
    assert _numba_random.state_addresses([]).shape == (0,)


def test_the_import_check_holds_here_and_fails_on_one_wrong_draw(monkeypatch):
    assert _numba_random.MATCHES_NUMPY and _numba_kernels.COMPILED_DRAWS == _numba_random.MATCHES_NUMPY
    assert _numba_random.matches_numpy()
    real = _numba_random.fill_counting

    def one_bit_off(address, out, branches):
        real(address, out, branches)
        if len(out) == 40_001:
            out[-1] = np.nextafter(out[-1], F32(np.inf))

    monkeypatch.setattr(_numba_random, "fill_counting", one_bit_off)
    assert not _numba_random.matches_numpy()
    monkeypatch.setattr(_numba_random, "fill_counting", real)
    assert not _numba_random.matches_numpy(counts=(3,))  # too few draws to reach the rare branches: not trusted


def _libm(name):
    fn = getattr(ctypes.CDLL(ctypes.util.find_library("m")), name)
    fn.restype, fn.argtypes = ctypes.c_float, [ctypes.c_float]
    return fn


_EXPF, _LOG1PF = _libm("expf"), _libm("log1pf")


@njit
def _rare_inputs_differ():
    """Every input of the rare branches: expf(-x) for every x a wedge test can see (layers
    1..255, ri >= ke[i]), log1pf(-u) for every u = k / 2^24. The number of values where
    numba's call (the kernel's) differs from the C library's through ctypes."""
    bad = 0
    for i in range(1, 256):
        for ri in range(_numba_random.KE[i], 1 << 23):
            x = np.float32(np.uint32(ri)) * _numba_random.WE[i]
            bad += np.exp(-x) != _EXPF(-x)
    for k in range(1 << 24):
        u = np.float32(np.uint32(k)) * np.float32(1.0 / 16777216.0)
        bad += np.log1p(-u) != _LOG1PF(-u)
    return bad


def test_the_rare_branches_call_the_c_librarys_expf_and_log1pf_on_every_input():
    """numpy's ``random_standard_exponential_f`` calls expf and log1pf from the C library (its
    extension imports them); the kernel's numba calls must be those functions."""
    assert _rare_inputs_differ() == 0


def _vector_trace(B=3, T=85, episodes=3, **kwargs):
    venv = CovertCommVectorEnv(num_envs=B, max_episode_steps=T, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
    rng = np.random.default_rng(0)
    obs, infos = venv.reset(seed=21)
    trace = [obs, infos]
    for t in range(T * episodes):  # every reset abandons a window part-way and continues the generators
        action = rng.uniform(-1.2, 1.2, (B, venv.config.ground.num_nodes)) if t % 2 else obs["required_action"]
        trace.extend(venv.step(action))
    return trace, [g.bit_generator.state for g in venv.sim._rngs]


def _flat(trace):
    out = []
    for x in trace:
        out.extend(_flat([x[k] for k in sorted(x)]) if isinstance(x, dict) else [np.asarray(x)])
    return out


@pytest.mark.parametrize("kwargs", [{}, {"fading_known": False}, {"num_nodes": 70, "num_uavs": 2},
                                    {"preset": "hard_flocking_noisy", "sensing_interval": 20}],
                         ids=["paper", "hidden", "N70", "noisy_S20"])
def test_whole_episodes_with_compiled_draws_equal_numpys_draws(monkeypatch, kwargs):
    """The vector env with same-step autoreset (abandoned windows, continued generators): the
    compiled draws, numpy's draws through the same kernels, and the numpy backend agree."""
    runs = [_vector_trace(backend="numba", **kwargs)]
    with monkeypatch.context() as m:
        m.setattr(_numba_kernels, "COMPILED_DRAWS", False)
        runs.append(_vector_trace(backend="numba", **kwargs))
    with monkeypatch.context() as m:
        m.setattr(_numba_kernels, "FUSED_LOG", False)  # compiled draws, numpy's log
        runs.append(_vector_trace(backend="numba", **kwargs))
    runs.append(_vector_trace(backend="numpy", **kwargs))
    first, states = _flat(runs[0][0]), runs[0][1]
    for trace, end in runs[1:]:
        assert end == states
        for x, y in zip(first, _flat(trace), strict=True):
            np.testing.assert_array_equal(x, y)


def test_the_window_builder_draws_compiled_only_where_it_can(monkeypatch):
    config = make_config("paper")
    sim = CovertSimulator(config, "oracle", num_envs=2, backend="numba")
    sim.reset([np.random.default_rng(1), np.random.default_rng(2)])
    assert sim._windows._state_addresses(sim._rngs) is not None
    sim.reset([np.random.default_rng(1), np.random.Generator(np.random.Philox(2))])
    assert sim._windows._state_addresses(sim._rngs) is None
    ref = CovertSimulator(config, "oracle", num_envs=2, backend="numpy")
    ref.reset([np.random.default_rng(1), np.random.Generator(np.random.Philox(2))])
    assert ref._windows._state_addresses(ref._rngs) is None
    np.testing.assert_array_equal(sim.window.threshold_dbm, ref.window.threshold_dbm)
    none = CovertSimulator(make_config("paper", fading="none"), "oracle", num_envs=1, backend="numba")
    none.reset([np.random.default_rng(1)])
    assert none._windows._state_addresses(none._rngs) is None


def test_the_single_env_episode_is_the_numpy_backends():
    traces = []
    for backend in kernels.BACKENDS:
        env = CovertCommEnv(backend=backend)
        obs, _ = env.reset(seed=4)
        trace = [obs]
        actions = np.random.default_rng(1).uniform(-1, 1, (170, 25)).astype(F32)
        for a in actions:
            trace.extend(env.step(a)[:2])
        traces.append(_flat(trace))
    for x, y in zip(*traces, strict=True):
        np.testing.assert_array_equal(x, y)


def test_the_tables_are_numpys_by_their_hash_and_an_edit_is_refused(monkeypatch):
    assert _numba_random.KE.shape == _numba_random.WE.shape == _numba_random.FE.shape == (256,)
    assert _numba_random.KE[1] == 0 and _numba_random.FE[0] == 1.0  # ke_float[1] and fe_float[0] as in numpy's header
    monkeypatch.setattr(_numba_random, "_TABLES_SHA256", "0" * 64)
    with pytest.raises(RuntimeError, match="SHA-256"):
        _numba_random._tables()
