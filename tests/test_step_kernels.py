"""The compiled step's kernels that have no loop in common with the numpy reference (links and
components by a union-find of bit sets, dense threshold matrices written two ways, the
observation's gains in one pass) give the reference's numbers bit for bit: kernel by kernel
on many random graphs and edge values, and through the vector env over whole episodes at
N = 100."""

from __future__ import annotations

import numpy as np
import pytest

from covert_env import CovertCommVectorEnv, _numba_dense, _numba_gain, kernels, observation
from covert_env.channel import components, dense_pair_index
from covert_env.config import ScenarioConfig
from tests.test_kernels import _assert_traces_equal, _episodes

NUMPY = kernels.get("numpy")
NUMBA = kernels.get("numba")


def _links(k, by_step, log10_power, C, sinks):
    B, N = log10_power.shape
    out = [np.zeros((B, N), np.intp), np.zeros(B, np.intp), np.zeros(B), np.zeros(B), np.zeros(B)]
    k.links(by_step, 0, log10_power, C, np.array(sinks, np.int64), *out)
    return out


@pytest.mark.parametrize("N", [3, 25, 64, 100, 130])
def test_links_and_components_agree_on_many_random_graphs(N):
    rng = np.random.default_rng(1000 + N)
    B, P = 240, N * (N - 1) // 2
    by_step = np.full((1, B, P + 1), np.inf, dtype=np.float32)
    by_step[0, :, :P] = rng.uniform(-20.0, 20.0, (B, P))
    # from nearly silent to nearly complete graphs: many components, one, and all between
    log10_power = (rng.uniform(-10.0, 10.0, (B, N)) + np.linspace(-25.0, 15.0, B)[:, None] - 30.0) / 10.0
    log10_power[::7, ::3] = -300.0  # some silent nodes in every kind of graph
    sizes = set()
    for sinks in ([], [N - 1], sorted({0, N // 3, N - 1})):
        a, b = (_links(k, by_step, log10_power, min(3, N - 1), sinks) for k in (NUMPY, NUMBA))
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
        sizes |= set(a[3].tolist())
    assert len(sizes) >= min(N, 10)  # the graphs span many largest-component sizes
    # one graph by hand: its components from the dense two-way matrix
    thr = by_step[0, 5][dense_pair_index(N)]
    power_dbm = log10_power[5] * 10.0 + 30.0
    reach = power_dbm[:, None] >= thr.astype(np.float64)
    count, labels = components(reach & reach.T)
    largest = np.bincount(labels).max()
    assert b[3][5] == largest / N and b[0][5].tolist() == reach.sum(axis=1).tolist()


def test_links_count_a_power_exactly_at_a_threshold_on_both_sides_of_float32():
    N = 100
    P = N * (N - 1) // 2
    by_step = np.full((1, 3, P + 1), np.inf, dtype=np.float32)
    by_step[0, :, :P] = 1000.0  # no link but the pair (0, 1)
    t = np.float32(-17.3)
    by_step[0, :, dense_pair_index(N)[0, 1]] = t
    # at the threshold, a float32 below it, and a hair below it (rounds to it in float32)
    dbm = np.array([float(t), float(np.nextafter(t, np.float32(-np.inf))), float(t) - 1e-12])
    log10_power = np.full((3, N), -300.0)
    log10_power[:, 0] = log10_power[:, 1] = (dbm - 30.0) / 10.0
    x = log10_power[:, 0] * 10.0 + 30.0
    a, b = (_links(k, by_step, log10_power, 1, []) for k in (NUMPY, NUMBA))
    for u, v in zip(a, b):
        np.testing.assert_array_equal(u, v)
    np.testing.assert_array_equal(b[0][:, 0], (x >= np.float64(t)).astype(np.intp))


@pytest.mark.parametrize("N", [2, 25, 80, 81, 100])
@pytest.mark.parametrize("divisor", [1.0, 10.0])
def test_dense_pairs_agree_on_both_sides_of_the_scatter_bound(N, divisor):
    assert _numba_dense._SCATTER_NODES == 80
    rng = np.random.default_rng(N)
    B, P = 5, N * (N - 1) // 2
    pairs = rng.uniform(-200.0, 100.0, (2, B + 1, P + 1)).astype(np.float32)
    pairs[..., -1] = np.inf
    pairs[1, 2, : P // 3] = np.nan  # NaN stays NaN through the clip
    args = (pairs, 1, 1, np.float32(-120), np.float32(60), np.float32(divisor))
    dense = [np.zeros((B, N, N), np.float32) for _ in range(2)]
    strided = [np.zeros((B, N, N + 9), np.float32) for _ in range(2)]
    for k, out, rows in zip((NUMPY, NUMBA), dense, strided):
        k.dense_pairs(*args, out)
        k.dense_pairs(*args, rows[..., 9:])
    np.testing.assert_array_equal(dense[0], dense[1])
    np.testing.assert_array_equal(strided[1][..., 9:], dense[1])
    assert not strided[1][..., :9].any()
    np.testing.assert_array_equal(dense[1], dense[1].transpose(0, 2, 1))


def test_the_gain_block_is_the_numpy_ordered_gain_db():
    config = ScenarioConfig()
    rng = np.random.default_rng(5)
    B, S, L, N = 3, 6, 4, 50
    nodes = rng.uniform(0.0, 2000.0, (B, N, 3))
    forecast = rng.uniform(-3000.0, 5000.0, (B, S, L, 3))
    forecast[0, 1, 2] = nodes[0, 7]  # a UAV on a node: 0 dB
    forecast[1, 2, 0] = nodes[1, 3] + np.array([0.0, 0.0, 1e-3])  # 1 mm above a node
    forecast[2, 3, 1] = [1e11, -1e11, 500.0]  # beyond 1e10 m: the argument's 1e20 cap
    steps = np.full((S, B, L, N), 7.0, np.float32)  # the block is stored step-major
    out = steps.transpose(1, 0, 2, 3)  # (B, S, L, N), as the observation reads it
    assert _numba_gain.USABLE  # this machine's numpy log is matched on the gains' range
    forecast_steps = np.ascontiguousarray(forecast.swapaxes(0, 1))
    assert _numba_gain.gain_db_block(forecast_steps, nodes, 1, 5, np.float32(observation.GAIN_DB_LOW), np.float32(0.0),
                                     steps)
    d2 = np.empty((B, S, L, N))
    NUMPY.squared_distance(forecast, nodes, d2)
    expected = observation.gain_db(config, d2)
    np.testing.assert_array_equal(out[:, 1:5], expected[:, 1:5])
    assert (out[:, [0, 5]] == 7.0).all()  # the other rows untouched
    capped = out[2, 3, 1]  # every node at the cap: ln(float32(1e20)) in dB, about -200
    assert out[0, 1, 2, 7] == 0.0 and (capped == capped[0]).all() and abs(capped[0] + 200.0) < 1e-4
    nodes[1, 3], forecast_steps[2, 1, 0] = 0.0, [0.0, 0.0, 1e-20]  # d^2 = 1e-40, a subnormal argument: left to numpy
    assert not _numba_gain.gain_db_block(forecast_steps, nodes, 0, S, np.float32(-200.0), np.float32(0.0), steps)


@pytest.mark.parametrize("kwargs", [
    {"num_nodes": 100, "num_uavs": 8},
    {"num_nodes": 100, "num_uavs": 8, "preset": "hard", "sink_nodes": (0, 50, 99)},
    {"num_nodes": 90, "num_uavs": 3, "required_links": 2, "fading_known": False},
], ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()))
def test_both_backends_give_the_same_episodes_with_many_nodes(kwargs):
    _assert_traces_equal(_episodes("numpy", num_episodes=1, **kwargs), _episodes("numba", num_episodes=1, **kwargs))


def test_the_one_pass_gains_run_in_the_compiled_env_and_fall_back_off_it():
    compiled = CovertCommVectorEnv(num_envs=2, num_nodes=30, backend="numba")
    assert observation._fused_gains(compiled.sim._kernels.NAME, compiled.config) is _numba_gain.gain_db_block
    assert observation._fused_gains("numpy", compiled.config) is None
    bent = CovertCommVectorEnv(num_envs=2, num_nodes=30, backend="numba", air_path_loss_exponent=2.5)
    assert observation._fused_gains("numba", bent.config) is None
