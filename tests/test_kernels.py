"""The two kernel backends (covert_env.kernels): the compiled (numba) and the numpy reference
give the same numbers bit for bit, kernel by kernel on hand-made edge cases and through the
environments over whole episodes, for every preset and autoreset mode; the switch, the
fallback without numba, and the on-disk cache that spares a second process the compile."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import covert_env
from covert_env import CovertCommEnv, CovertCommVectorEnv, kernels
from covert_env.channel import dense_pair_index
from covert_env.config import PRESETS

NUMPY = kernels.get("numpy")
NUMBA = kernels.get("numba")


def test_the_compiled_backend_is_numba():
    assert NUMBA.NAME == "numba" and NUMPY.NAME == "numpy"  # numba is a dependency: no silent fallback here


# ------------------------------------------------------------------ kernel by kernel

def _both(name, *args, outputs):
    """Run kernel ``name`` of both backends on copies of ``outputs``; return both results."""
    results = []
    for k in (NUMPY, NUMBA):
        outs = [o.copy() for o in outputs]
        getattr(k, name)(*[a.copy() if isinstance(a, np.ndarray) else a for a in args], *outs)
        results.append(outs)
    return results


def _assert_same(a, b):
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
        assert x.dtype == y.dtype


@pytest.mark.parametrize("N,C", [(2, 1), (3, 2), (25, 5), (25, 24), (64, 3), (65, 64), (100, 8)])
def test_window_thresholds_and_required_power_agree(N, C):
    rng = np.random.default_rng(N * 100 + C)
    n, S, P = 3, 7, N * (N - 1) // 2
    # ln of fading draws with repeats (ties) and the float32 floor of a zero draw
    log_nu = np.log(np.maximum(rng.standard_exponential((n, S, P), dtype=np.float32), np.float32(1e-30)))
    log_nu[:, 0, : P // 2] = np.round(log_nu[:, 0, : P // 2])
    log_nu[:, 1, 0] = np.log(np.float32(1e-30))
    mean = rng.uniform(-30.0, 10.0, (n, P)).astype(np.float32)
    results = []
    for k in (NUMPY, NUMBA):  # sub-envs 1 .. n of n + 2, stored step-major, in blocks of steps 0-3, 4-6
        threshold = np.full((S, n + 2, P + 1), np.inf, dtype=np.float32)
        required = np.zeros((n, S, N), dtype=np.float32)
        for lo, hi in ((0, 4), (4, S)):
            k.window_thresholds(np.ascontiguousarray(log_nu[:, lo:hi]), mean, C, threshold, 1, lo, False, required)
        results.append((threshold, required))
        one_block = np.full_like(threshold, np.inf)  # steps 2-4 alone: the other rows untouched
        one_required = np.zeros_like(required)
        k.window_thresholds(np.ascontiguousarray(log_nu[:, 2:5]), mean, C, one_block, 1, 2, False, one_required)
        np.testing.assert_array_equal(one_block[2:5], threshold[2:5])
        np.testing.assert_array_equal(one_required[:, 2:5], required[:, 2:5])
        assert np.isinf(one_block[[0, 1, 5, 6]]).all() and not one_required[:, [0, 1, 5, 6]].any()
    _assert_same(*results)
    threshold, required = results[0]
    assert np.isinf(threshold[:, [0, n + 1]]).all()  # the other sub-envs untouched
    thr = threshold[:, 1 : n + 1].transpose(1, 0, 2)  # (n, S, P+1)
    np.testing.assert_array_equal(thr[..., :P], log_nu * kernels.DB_PER_NEPER + mean[:, None])
    by_hand = np.sort(thr[..., dense_pair_index(N)], axis=-1)[..., C - 1]  # the C-th smallest per row
    np.testing.assert_array_equal(required, by_hand)
    _assert_same(*_both("required_power", np.ascontiguousarray(threshold[:, 1 : n + 1]), C, outputs=[required]))


@pytest.mark.parametrize("N,C", [(2, 1), (25, 5), (100, 8)])
def test_window_thresholds_from_the_draws_take_numpys_log(N, C):
    """With ``take_log`` the kernels take ln(max(nu, 1e-30)) of the draws themselves: numpy's
    log on the numpy path, the compiled one (numpy's operations) where FUSED_LOG holds."""
    rng = np.random.default_rng(N + C)
    n, S, P = 4, 9, N * (N - 1) // 2
    draws = rng.standard_exponential((n, S, P), dtype=np.float32)
    draws[0, :3, 0] = [0.0, np.float32(1e-30), np.float32(1e-31)]  # a zero draw is floored
    draws[1, 2, : P // 2] = np.float32(1.0)
    mean = rng.uniform(-30.0, 10.0, (n, P)).astype(np.float32)
    logged = np.log(np.maximum(draws, np.float32(1e-30)))
    results = []
    for k, values, take_log in ((NUMPY, logged, False), (NUMPY, draws, True), (NUMBA, draws, NUMBA.FUSED_LOG)):
        threshold = np.full((S, n, P + 1), np.inf, dtype=np.float32)
        required = np.zeros((n, S, N), dtype=np.float32)
        v = values.copy() if take_log else logged.copy()
        k.window_thresholds(v, mean, C, threshold, 0, 0, take_log, required)
        results.append((threshold, required))
    _assert_same(*results[:2])
    _assert_same(results[0], results[2])


def test_the_compiled_log_is_numpys_on_the_float32_values_of_the_draws():
    """Every 97th float32 from the floor 1e-30 to 64 (about 9 million): the compiled log gives
    numpy's bits wherever the import check said so (and the check agrees with this one)."""
    from covert_env import _numba_log

    lo, hi = (int(np.array(v, np.float32).view(np.uint32)) for v in (1e-30, 64.0))
    x = np.arange(lo, hi + 1, 97, dtype=np.uint32).view(np.float32)
    out = np.empty_like(x)
    _numba_log.log_array(x, out)
    same = np.array_equal(out.view(np.uint32), np.log(x).view(np.uint32))
    assert same == _numba_log.MATCHES_NUMPY == NUMBA.FUSED_LOG
    assert _numba_log.matches_numpy(x[:1000]) == same
    assert np.isclose(out, np.log(x.astype(np.float64)), rtol=3e-7, atol=0).all()  # a log in any case


def _log10_power_at(dbm: float, below: bool) -> float:
    """An x with ``10 x + 30`` (float64) exactly ``dbm`` or, with ``below``, the largest x whose
    ``10 x + 30`` is below it: powers at a link threshold and one rounding step under it."""
    x = (dbm - 30.0) / 10.0
    for _ in range(8):
        x = np.nextafter(x, np.inf)
    while x * 10.0 + 30.0 >= dbm:
        x = np.nextafter(x, -np.inf)
    return x if below else float(np.nextafter(x, np.inf))


@pytest.mark.parametrize("N", [2, 25, 63, 64, 65, 130])
def test_links_and_components_agree(N):
    rng = np.random.default_rng(N)
    B, S, P = 12, 3, N * (N - 1) // 2
    threshold = np.full((B, S, P + 1), np.inf, dtype=np.float32)
    threshold[..., :P] = rng.uniform(-20.0, 20.0, (B, S, P))
    # log10 of the powers in W: dBm = 10 x + 30, sparse to dense graphs
    log10_power = (rng.uniform(-45.0, -5.0, (B, N)) + rng.uniform(-10, 10, (B, 1))) / 10.0
    log10_power[0] = -300.0  # silence: no links
    log10_power[1] = 100.0  # every link
    # node 0 exactly at the float32 threshold of the pair (0, 1), then just under it
    k = dense_pair_index(N)[0, 1]
    threshold[3], log10_power[3] = threshold[2], log10_power[2]
    at = float(threshold[2, 1, k])
    log10_power[2, 0], log10_power[3, 0] = _log10_power_at(at, below=False), _log10_power_at(at, below=True)
    assert log10_power[2, 0] * 10.0 + 30.0 == at > log10_power[3, 0] * 10.0 + 30.0
    outputs = [np.zeros((B, N), np.intp), np.zeros(B, np.intp), np.zeros(B), np.zeros(B), np.zeros(B)]
    by_step = np.ascontiguousarray(threshold.transpose(1, 0, 2))  # as the window stores them
    for sinks in ([], [0], sorted({0, N // 2, N - 1})):
        a, b = _both("links", by_step, 1, log10_power, min(5, N - 1), np.array(sinks, np.int64), outputs=outputs)
        _assert_same(a, b)
        assert a[0][0].sum() == 0 and a[2][0] == 0.0 and a[3][0] == 1.0 / N
        assert (a[0][1] == N - 1).all() and a[2][1] == 1.0 and a[3][1] == 1.0
        assert a[0][2, 0] >= 1 and a[0][3, 0] == a[0][2, 0] - 1  # the pair (0, 1) counts exactly at its threshold
        # sink reach: silence leaves each sink alone, every link joins all; no sink: the largest component
        assert a[4][0] == (len(sinks) / N if sinks else 1.0 / N) and a[4][1] == 1.0
        if not sinks:
            np.testing.assert_array_equal(a[4], a[3])


@pytest.mark.parametrize("N", [2, 7, 8, 9, 25, 128, 129, 300, 1000])
@pytest.mark.parametrize("detector", [0, 1, 2])
def test_detection_agrees_with_numpys_pairwise_sums(N, detector):
    rng = np.random.default_rng(N + detector)
    B, S, L = 6, 2, 3
    gain = rng.exponential(size=(B, S, L, N)) * 10.0 ** rng.uniform(-12, -6, (B, S, L, N))
    power = rng.uniform(0, 0.1, (B, N)) * (rng.uniform(size=(B, N)) < 0.7)
    contribution = gain[:, 1] * power[:, None]
    level = contribution.max(axis=-1) if detector == 1 else contribution.sum(axis=-1)
    threshold_w = float(np.median(level.max(axis=1)))  # about half the networks detected
    outputs = [np.zeros((B, L)), np.zeros(B), np.zeros(B), np.zeros((B, L)), np.zeros(B), np.zeros(B, bool)]
    a, b = _both("detect", gain, 1, power, detector, threshold_w, outputs=outputs)
    _assert_same(a, b)
    np.testing.assert_array_equal(a[2], power.sum(axis=1))
    if detector != 2:
        assert 0 < a[5].sum() < B  # some detected, some not


def test_dense_pairs_and_squared_distance_agree():
    rng = np.random.default_rng(3)
    N, B, S = 30, 4, 3
    pairs = rng.uniform(-200.0, 100.0, (S, B, N * (N - 1) // 2 + 1)).astype(np.float32)  # step-major
    pairs[..., -1] = np.inf
    for low, high, divisor in ((-120.0, 60.0, 1.0), (-120.0, 60.0, 10.0)):
        out = np.zeros((B, N, N), np.float32)
        args = (pairs, 2, 0, np.float32(low), np.float32(high), np.float32(divisor))
        a, b = _both("dense_pairs", *args, outputs=[out])
        _assert_same(a, b)
        assert (np.diagonal(a[0], axis1=1, axis2=2) == np.float32(high) / np.float32(divisor)).all()
        by_hand = np.minimum(np.maximum(pairs[2][:, dense_pair_index(N)], np.float32(low)), np.float32(high))
        np.testing.assert_array_equal(a[0], by_hand / np.float32(divisor))
    for k in (NUMPY, NUMBA):  # sub-env 3 alone, into a strided view, as the node observation does
        rows = np.zeros((1, N, 7 + N), np.float32)
        k.dense_pairs(pairs, 2, 3, np.float32(-120), np.float32(60), np.float32(10), rows[..., 7:])
        np.testing.assert_array_equal(rows[0, :, 7:], a[0][3])
        assert (rows[..., :7] == 0).all()
    uav = rng.uniform(0, 2000, (B, S + 2, 4, 3))[:, 1:-1]  # a strided view, as the window's
    nodes = rng.uniform(0, 2000, (B, N, 3))
    _assert_same(*_both("squared_distance", uav, nodes, outputs=[np.zeros((B, S, 4, N))]))


def test_window_observation_kernels_agree_on_ties_nan_and_signed_zeros():
    """The observation's window blocks: clips at a tie give the bound (numpy's maximum and
    minimum), NaN stays NaN, -0.0 clipped at 0 is +0.0; gains of a zero distance and of huge ones."""
    rng = np.random.default_rng(8)
    n, S, N, L = 3, 5, 7, 2
    required = rng.uniform(-150.0, 90.0, (n, S, N)).astype(np.float32)
    required.flat[:6] = [-120.0, 60.0, np.nan, -0.0, 0.0, 30.0 + 10.0 * np.log10(0.1)]
    forecast = rng.uniform(-5000.0, 9000.0, (n, S + 1, L, 3))[:, 1:]  # a strided view
    forecast.flat[:3] = [np.nan, 1000.0, -0.0]
    centre, span = np.array([1000.0, 1000.0], np.float32), np.float32(4000.0)
    outputs = [np.zeros((n, S, N), np.float32), np.zeros((n, S, N), np.float32), np.zeros((n, S, L, 3), np.float32)]
    args = (required, forecast, centre, span, np.float32(-120), np.float32(60), -1.0000043, 2.0 / 5.0, -1.0 + 1e-6)
    a, b = _both("window_observation", *args, outputs=outputs)
    _assert_same(a, b)
    assert np.isnan(a[0].flat[2]) and np.isnan(a[1].flat[2]) and a[0].flat[0] == -120 and a[2][0, 0, 0, 1] == 0.0
    assert np.nanmax(a[1]) == 1.0 and np.nanmin(a[1]) == np.float32(-1.0 + 1e-6)
    d2 = rng.uniform(1e4, 1e8, (n, S, L, N))
    d2.flat[:3] = [0.0, 1e-30, 1e300]
    for squared in (True, False):
        _assert_same(*_both("gain_db_argument", d2, squared, outputs=[np.zeros((n, S, L, N), np.float32)]))
    x = rng.uniform(-50.0, 50.0, (n, S, L, N)).astype(np.float32)
    x.flat[:4] = [0.0, np.nan, np.inf, -np.inf]  # 0 * factor (< 0) is -0.0: clipped at 0 to +0.0
    clipped = [x.copy(), x.copy()]
    for k, y in zip((NUMPY, NUMBA), clipped):
        k.scale_clip(y, kernels.DB_PER_NEPER, np.float32(-200), np.float32(0.0))
    _assert_same(*clipped)
    y = clipped[0]
    assert not np.signbit(y.flat[0]) and np.isnan(y.flat[1]) and y.flat[2] == -200 and y.flat[3] == 0


@pytest.mark.parametrize("exponent", [2.0, 2.5])
def test_the_window_kernels_give_the_observation_helpers_numbers(exponent):
    """The observer's kernels are :func:`observation.gain_db` and :func:`observation.required_action`."""
    import math

    from covert_env import channel, observation

    config = CovertCommEnv(air_path_loss_exponent=exponent).config
    d2 = np.random.default_rng(9).uniform(1e4, 4e6, (2, 3, 4, 25))
    for k in (NUMPY, NUMBA):
        values = channel.gain_of_squared_distance(config, d2.copy()) if exponent != 2.0 else d2.copy()
        db = np.empty(d2.shape, np.float32)
        k.gain_db_argument(values, exponent == 2.0, db)
        np.log(db, out=db)
        k.scale_clip(db, kernels.DB_PER_NEPER, np.float32(observation.GAIN_DB_LOW), np.float32(0.0))
        np.testing.assert_array_equal(db, observation.gain_db(config, d2.copy()))
    required = np.random.default_rng(10).uniform(-150.0, 90.0, (2, 3, 25)).astype(np.float32)
    outputs = [np.empty((2, 3, 25), np.float32), np.empty((2, 3, 25), np.float32), np.empty((2, 3, 4, 3), np.float32)]
    offset = math.log10((1.0 + observation.REQUIRED_HEADROOM) / config.ground.max_power_w)
    k_args = (required, d2[..., :3].copy(), np.zeros(2, np.float32), np.float32(1e4), np.float32(-120), np.float32(60),
              float(offset), 2.0 / config.power_decades, observation.LOWEST_ACTION)
    for result in _both("window_observation", *k_args, outputs=outputs):
        np.testing.assert_array_equal(result[1], observation.required_action(required, config))


# ------------------------------------------------------- through the environments

def _policy(obs, flat, config, rng, step):
    """Near-threshold actions (each node's required action, nudged) or random ones."""
    if step % 3 == 0:
        return rng.uniform(-1.2, 1.2, (len(obs) if flat else len(obs["required_action"]), config.ground.num_nodes))
    required = obs[:, covert_env.observation.central_flat_layout(config)["required_action"]] if flat \
        else obs["required_action"]
    return required + rng.choice([-1e-6, 0.0, 0.0, 1e-3], size=required.shape)


def _episodes(backend, num_episodes=2, B=2, T=85, mode=AutoresetMode.NEXT_STEP, flat=False, **kwargs):
    venv = CovertCommVectorEnv(num_envs=B, max_episode_steps=T, autoreset_mode=mode, flatten_observation=flat,
                               backend=backend, **kwargs)
    assert venv.sim.backend == backend
    config = venv.unwrapped.config
    rng = np.random.default_rng(0)
    obs, infos = venv.reset(seed=11)
    trace = [(obs, infos)]
    for _ in range(num_episodes):
        for t in range(T):
            obs, *rest = venv.step(_policy(obs, flat, config, rng, t))
            trace.append((obs, *rest))
        if mode == AutoresetMode.NEXT_STEP:
            obs, *rest = venv.step(np.zeros((B, config.ground.num_nodes)))
            trace.append((obs, *rest))
        elif mode == AutoresetMode.DISABLED:
            obs, infos = venv.reset()
            trace.append((obs, infos))
    return trace


def _assert_traces_equal(a, b):
    assert len(a) == len(b)
    for step, (x, y) in enumerate(zip(a, b)):
        for u, v in zip(x, y):
            if isinstance(u, dict):
                assert u.keys() == v.keys()
                for key in u:
                    if isinstance(u[key], dict):
                        _assert_traces_equal([(u[key],)], [(v[key],)])
                    else:
                        np.testing.assert_array_equal(u[key], v[key], err_msg=f"step {step}, {key}")
            else:
                np.testing.assert_array_equal(u, v, err_msg=f"step {step}")


@pytest.mark.parametrize("preset", sorted(PRESETS))
@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_both_backends_give_the_same_episodes(preset, mode):
    flat = mode == AutoresetMode.DISABLED
    _assert_traces_equal(_episodes("numpy", preset=preset, mode=mode, flat=flat),
                         _episodes("numba", preset=preset, mode=mode, flat=flat))


@pytest.mark.parametrize("kwargs", [
    {"detector": "radiometer"},
    {"detector": "radiometer", "radiometer_samples": 16},
    {"detector": "per_node"},
    {"fading_known": False},
    {"fading": "none"},
    {"num_nodes": 70, "num_uavs": 2, "required_links": 1},  # two words per bit set
    {"num_nodes": 2, "required_links": 1, "air_path_loss_exponent": 2.5},
    {"sensing_interval": 1, "prediction_horizon": 3},
    {"sink_nodes": (0, 5, 24)},
], ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()))
def test_both_backends_agree_on_edge_configurations(kwargs):
    _assert_traces_equal(_episodes("numpy", num_episodes=1, **kwargs),
                         _episodes("numba", num_episodes=1, **kwargs))


@pytest.mark.parametrize("backend", kernels.BACKENDS)
def test_sub_env_i_is_the_single_env_seeded_seed_plus_i_and_a_batch_of_one_is_one(backend):
    B, T = 3, 90
    venv = CovertCommVectorEnv(num_envs=B, preset="hard_flocking_noisy", max_episode_steps=None, backend=backend)
    one = CovertCommVectorEnv(num_envs=1, preset="hard_flocking_noisy", max_episode_steps=None, backend=backend)
    singles = [CovertCommEnv(preset="hard_flocking_noisy", backend=backend) for _ in range(B)]
    obs, _ = venv.reset(seed=40)
    one_obs, _ = one.reset(seed=42)
    single = [env.reset(seed=40 + i)[0] for i, env in enumerate(singles)]
    rng = np.random.default_rng(5)
    for t in range(T):
        a = rng.uniform(-1, 1, (B, 25)) if t % 2 else obs["required_action"]
        obs, rewards, _, _, infos = venv.step(a)
        one_obs, one_rewards, _, _, one_infos = one.step(a[2:])
        for i, env in enumerate(singles):
            o, r, _, _, info = env.step(a[i])
            assert r == rewards[i]
            for key in o:
                np.testing.assert_array_equal(o[key], obs[key][i], err_msg=key)
            for key, value in info.items():
                np.testing.assert_array_equal(value, infos[key][i], err_msg=key)
        assert one_rewards[0] == rewards[2]
        for key in one_obs:
            np.testing.assert_array_equal(one_obs[key][0], obs[key][2], err_msg=key)


# ------------------------------------------------------------- choosing, falling back

def test_backend_is_checked_by_name():
    with pytest.raises(ValueError, match=r"backend must be one of \['numba', 'numpy'\], got 'cuda'"):
        CovertCommEnv(backend="cuda")
    with pytest.raises(ValueError, match="backend must be one of"):
        covert_env.parallel_env(backend=3)


def test_module_switch_picks_the_default(monkeypatch):
    monkeypatch.setattr(kernels, "BACKEND", "numpy")
    assert CovertCommEnv().sim.backend == "numpy"
    assert CovertCommVectorEnv(num_envs=2, backend="numba").sim.backend == "numba"
    monkeypatch.setattr(kernels, "BACKEND", "fortran")
    with pytest.raises(ValueError, match=r"COVERT_BACKEND\) must be one of"):
        CovertCommEnv()


def test_without_numba_the_numpy_kernels_run_with_one_warning(monkeypatch):
    monkeypatch.setattr(kernels, "_loaded", {})
    monkeypatch.setitem(sys.modules, "covert_env._numba_kernels", None)  # import fails as if not installed
    with pytest.warns(RuntimeWarning, match="numba is not available"):
        assert kernels.get("numba").NAME == "numpy"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = CovertCommEnv(backend="numba")  # no second warning
    env.reset(seed=0)
    env.step(np.zeros(25, np.float32))


_CACHE_PROBE = """
import json
from covert_env import _numba_kernels as k
stats = {name: [sum(f.stats.cache_hits.values()), sum(f.stats.cache_misses.values())]
         for name, f in vars(k).items() if hasattr(f, "stats")}
print(json.dumps(stats))
"""


def test_a_second_process_loads_the_compiled_kernels_from_the_cache():
    # this process has imported the kernels (compiled or loaded them); a new one only loads
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([os.getcwd(), os.environ.get("PYTHONPATH", "")])}
    result = subprocess.run([sys.executable, "-c", _CACHE_PROBE], capture_output=True, text=True, check=True, env=env)
    stats = json.loads(result.stdout.strip().splitlines()[-1])
    assert {"links", "detect", "window_thresholds", "required_power", "dense_pairs", "squared_distance"} <= set(stats)
    for name, (hits, misses) in stats.items():
        assert misses == 0 and hits >= 1, f"{name} was compiled again: {hits} cache hits, {misses} misses"


def test_known_answer_physics_tests_pass_on_the_numpy_backend():
    """The physics and pinned-physics files, again, with COVERT_BACKEND=numpy (this run uses numba)."""
    files = ["tests/test_physics.py", "tests/test_pinned_physics.py", "tests/test_radiometer_env.py"]
    env = {**os.environ, "COVERT_BACKEND": "numpy"}
    probe = "import covert_env; print(covert_env.CovertCommEnv().sim.backend)"
    assert subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env,
                          check=True).stdout.split() == ["numpy"]
    result = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *files],
                            capture_output=True, text=True, env=env)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    assert " passed" in result.stdout and "failed" not in result.stdout
