"""The compiled tracker (predictors.tracking.compiled) against the numpy reference Tracker: bit
for bit over whole tracked episodes (every state array, estimate and forecast at every instant),
its numpy-order helpers against numpy on edge cases, and the env paths it runs in (both
kernel backends give the same episodes; the single env's one-buffer observation and the
compiled node columns equal the numpy code's)."""

from __future__ import annotations

import numpy as np
import pytest

from covert_env import CovertCommEnv, kernels, parallel_env
from covert_env.observation import flatten_central
from predictors.tracking import _numpy_order as ops
from predictors.tracking.compiled import CompiledTracker, _kernels, available, new_tracker
from predictors.tracking.tracker import Tracker, TrackerConfig
from tools import episode_hashes

pytestmark = pytest.mark.skipif(not available(), reason="numba is not installed")

FIELDS = ("p", "v", "a", "b", "c", "logw", "z", "zcov", "broad", "_rss", "_dof")


def _same(x, y) -> bool:
    x, y = np.asarray(x).reshape(-1), np.asarray(y).reshape(-1)
    return x.shape == y.shape and x.dtype == y.dtype and np.array_equal(x.view(np.uint8), y.view(np.uint8))


def _flights(B, L, instants, noise, dropout, seed, H=10, gap=80):
    """Sensed tracks of turning, climbing UAVs at every instant: (tracks, visible, elapsed)."""
    rng = np.random.default_rng(seed)
    turn, speed = rng.uniform(-0.03, 0.03, (B, L)), rng.uniform(0.5, 3.0, (B, L))
    heading, pos = rng.uniform(0, 2 * np.pi, (B, L)), rng.uniform(0, 2000, (B, L, 3))
    traj = np.empty((B, H + gap * instants, L, 3))
    for t in range(traj.shape[1]):
        heading = heading + turn + rng.normal(0, 0.002, (B, L))
        pos = pos + np.stack([speed * np.cos(heading), speed * np.sin(heading), rng.normal(0.01, 0.05, (B, L))], -1)
        traj[:, t] = pos
    calls = []
    for s in range(instants):
        tracks = traj[:, gap * s : gap * s + H] + noise * rng.standard_normal((B, H, L, 3))
        visible = np.ones((B, L), bool) if s == 0 else rng.random((B, L)) >= dropout
        calls.append((np.where(visible[:, None, :, None], tracks, np.nan), visible, 0 if s == 0 else gap))
    return calls


@pytest.mark.parametrize("B, noise, dropout, config", [
    (1, 1.0, 0.0, TrackerConfig()),
    (3, 5.0, 0.3, TrackerConfig()),
    (2, 0.0, 0.0, TrackerConfig()),  # noise-free: the floor on the noise estimate
    (2, 2.0, 0.2, TrackerConfig(measurement_std_m=2.0)),
    (1, 1.0, 0.2, TrackerConfig(turn_grid=201, turn_range_radps=(-0.2, 0.3))),  # > 128 filters: halved sums
])
def test_compiled_tracker_equals_the_reference_over_whole_episodes(B, noise, dropout, config):
    calls = _flights(B, 4, 12, noise, dropout, seed=B + int(10 * noise))
    ref, fast = Tracker(config), CompiledTracker(config)
    for tracker in (ref, fast):
        tracker.reset(B)
    for i, (tracks, visible, elapsed) in enumerate(calls):
        want, got = ref.update(tracks, visible, elapsed), fast.update(tracks, visible, elapsed)
        for name in ("position", "velocity", "turn", "position_std", "turn_std"):
            assert _same(getattr(want, name), getattr(got, name)), (i, name)
        for name in FIELDS:
            assert _same(getattr(ref, name), getattr(fast, name)), (i, name)
        assert _same(ref.forecast(80), fast.forecast(80)), i
        assert _same(want.forecast(80, turning=False), got.forecast(80, turning=False)), i
    assert ref.broad.any() or not ref.broad.all()  # a real episode: both branches of the estimate are possible


def test_new_tracker_follows_the_backend():
    assert type(new_tracker(None, "numpy")) is Tracker
    assert type(new_tracker(None, "numba")) is CompiledTracker


def test_numpy_order_helpers_match_numpy_on_edge_cases():
    k, fused = _kernels()
    rng = np.random.default_rng(7)
    special = np.array([0.0, -0.0, 1.0, -1.0, 1e-300, 1e300, 3.0, np.inf, -np.inf, np.nan])
    x = np.concatenate([rng.standard_normal(300) * 10.0 ** rng.uniform(-8, 8, 300), special])
    y = rng.permutation(np.concatenate([rng.standard_normal(300), special]))
    with np.errstate(all="ignore"):
        a, b = x + 1j * rng.permutation(x), y + 1j * rng.permutation(y)
        out = np.empty(len(a), complex)
        k.complex_products(a.real.copy(), a.imag.copy(), b.real.copy(), b.imag.copy(), fused, out)
        want = a * b
        finite = np.isfinite(want)
        assert _same(out[finite], want[finite])  # inf/nan products may differ only in NaN payloads
        assert np.array_equal(np.isnan(out), np.isnan(want))
        for d in (9.0, -3.0, 2.0, 0.0, 1e-310, np.inf):
            got = np.array([complex(*ops._cdiv.py_func(z.real, z.imag, d, 0.0)) for z in a[:50]])
            assert np.array_equal(got, a[:50] / d, equal_nan=True), d
    for n in (1, 2, 7, 8, 9, 16, 25, 127, 128, 129, 300):
        v = rng.standard_normal(n) * 10.0 ** rng.uniform(-6, 6, n)
        assert _same(0.0 + ops._psum(v, 0, n), v.sum())
        w = v + 1j * rng.standard_normal(n)
        rr, ri = ops._cpsum(w.real.copy(), w.imag.copy(), 0, n)
        assert _same(complex(0.0 + rr, 0.0 + ri), w.sum())
    for v in ([1.0, 3.0, 3.0, 2.0], [np.nan, 1.0], [1.0, np.nan, 5.0, np.nan], [-np.inf, -np.inf], [2.0]):
        v = np.array(v)
        assert ops._argmax(v) == np.argmax(v)
        assert _same(ops._rowmax(v), v.max())
    for p, q in ((1.0, np.nan), (np.nan, 1.0), (2.0, 1.0), (-1.0, 3.0)):
        assert _same(ops._maximum(p, q), np.maximum(p, q)) and _same(ops._minimum(p, q), np.minimum(p, q))


@pytest.mark.parametrize("case", ["hard_flocking_noisy", "noisy_dropout", "oracle_radiometer"])
def test_both_backends_give_the_same_episodes(case, monkeypatch):
    """The core of tools/episode_hashes.py (which compares two checkouts): numpy kernels and the
    reference tracker against numba kernels and the compiled tracker, over whole episodes."""
    digests = {}
    for backend in kernels.BACKENDS:
        monkeypatch.setattr(kernels, "BACKEND", backend)
        digests[backend] = (episode_hashes.gym_hash(case, backend, 180), episode_hashes.gym_hash(case, backend, 180, flat=True),
                            episode_hashes.parallel_hash(case, backend, 180))
    assert digests["numpy"] == digests["numba"]


def test_single_env_flat_observation_is_the_dict_flattened():
    for flat in (False, True):
        env = CovertCommEnv(preset="hard_flocking_noisy", warden_feedback=True, flatten_observation=flat)
        obs, _ = env.reset(seed=1)
        for step in range(90):
            want = env._observer.observe(env.sim, 0)
            assert _same(obs, flatten_central(want, batched=False)) if flat else all(
                _same(obs[key], want[key]) for key in want) and list(obs) == list(want)
            obs = env.step(env.action_space.sample())[0]


@pytest.mark.parametrize("overrides", [{}, {"fading_known": False, "num_uavs": 6}])
def test_compiled_node_columns_and_rows_equal_the_numpy_code(overrides):
    blocks, rows = {}, {}
    for backend in kernels.BACKENDS:
        env = parallel_env(preset="patrol", warden_feedback=True, backend=backend, **overrides)
        env.reset(seed=4)
        env._observer._convert(env.sim)
        lay = env._observer._layout
        cols = np.r_[lay["required_action"], lay["required_power_dbm_over_10"], lay["own_xy_over_cluster_side"],
                     lay["forecast_age"], lay["uav_offset_km"], lay["uav_margin_db_over_10"]]
        blocks[backend] = env._observer._block[..., cols]
        actions = np.random.default_rng(1).uniform(-1, 1, (100, 25, 1)).astype(np.float32)
        seen = []
        for k in range(100):
            env.step(dict(zip(env.agents, actions[k])))
            seen += [env._observer.observe(env.sim), env._observer.observe(env.sim, 0)]
        rows[backend] = seen
    assert _same(blocks["numpy"], blocks["numba"])
    assert all(_same(x, y) for x, y in zip(rows["numpy"], rows["numba"]))


def test_small_env_speed_script_runs_on_a_tiny_budget(tmp_path):
    """benchmarks/small_env_speed.py with another checkout (here this one again): every row, both columns."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    out = tmp_path / "speed.json"
    run = subprocess.run([sys.executable, str(root / "benchmarks/small_env_speed.py"), "--repeats", "1", "--steps", "20",
                          "--base", str(root), "--label", "again", "--json", str(out)],
                         capture_output=True, text=True, check=True)
    rows = json.loads(out.read_text())["rows"]
    assert [r["env"] for r in rows] == ["gym.make, Dict obs", "gym.make, flat obs", "parallel_env"]
    assert all(r["cpu_steps_per_s_again"] > 0 and r["cpu_steps_per_s_this"] > 0 and r["ratio"] > 0 for r in rows)
    assert "parallel_env" in run.stdout and "ratio" in run.stdout
