"""The fused per-step kernels (covert_env.kernels: power_argument, step): both backends give
the same numbers bit for bit, equal to the separate kernels and numpy functions they replace,
on hand-made edge cases; the environments' fast path (checked_power) equals the checked,
general path, and the flat observation is the Dict flattened."""

from __future__ import annotations

import numpy as np
import pytest

from covert_env import CovertCommEnv, CovertCommVectorEnv, kernels
from covert_env.actions import action_to_power, check_actions, checked_power
from covert_env.config import make_config
from covert_env.observation import flatten_central

NUMPY = kernels.get("numpy")
NUMBA = kernels.get("numba")
CONFIG = make_config("paper")


def test_power_argument_maps_actions_as_action_to_power_on_both_backends():
    raw = np.array([-1.0, -1.0 - 1e-9, -1.0 + 1e-6, -0.3, 0.0, -0.0, 0.3, 1.0, 1.0 + 1e-9, 7.0, -7.0, 1e30])
    half_span = CONFIG.power_decades * np.log(10.0) / 2.0
    offset = np.log(CONFIG.ground.max_power_w) - half_span
    expected = action_to_power(check_actions(raw, raw.shape), CONFIG)
    assert expected[0] == expected[1] == expected[10] == 0.0 and expected[2] > 0.0  # silence at -1 and below
    for actions in (raw, raw.astype(np.float32)):
        want = action_to_power(check_actions(actions, actions.shape), CONFIG)
        for k in (NUMPY, NUMBA):
            out = np.full(len(actions), np.nan)
            assert k.power_argument(actions, half_span, offset, out) is True
            np.testing.assert_array_equal(np.exp(out), want)
    for bad in (np.nan, np.inf, -np.inf):
        actions = raw.copy()
        actions[4] = bad
        for k in (NUMPY, NUMBA):
            assert not k.power_argument(actions, half_span, offset, np.zeros(len(actions)))


@pytest.mark.parametrize("backend", kernels.BACKENDS)
def test_checked_power_is_check_then_map_for_every_input_kind(backend):
    rng = np.random.default_rng(0)
    inputs = [rng.uniform(-1.5, 1.5, 25), rng.uniform(-1.5, 1.5, 25).astype(np.float32), np.arange(-12, 13),
              list(rng.uniform(-1, 1, 25)), rng.uniform(-1, 1, (3, 50))[:, ::2], rng.uniform(-1, 1, (3, 25))]
    for actions in inputs:
        shape = np.shape(actions)
        np.testing.assert_array_equal(checked_power(actions, shape, CONFIG, backend=backend),
                                      action_to_power(check_actions(actions, shape), CONFIG))
    bad = rng.uniform(-1, 1, (2, 25)).astype(np.float32)
    bad[1, 7] = np.nan
    with pytest.raises(ValueError, match=r"actions must be finite; got nan at \(env, node\) \[1, 7\]"):
        checked_power(bad, (2, 25), CONFIG, name="actions", backend=backend)
    with pytest.raises(ValueError, match=r"must have shape \(25,\)"):
        checked_power(np.zeros(24), (25,), CONFIG, backend=backend)
    with pytest.raises(TypeError, match="real numbers"):
        checked_power(np.zeros(25, bool), (25,), CONFIG, backend=backend)


def _both(name, *args, outputs):
    results = []
    for k in (NUMPY, NUMBA):
        outs = [o.copy() for o in outputs]
        getattr(k, name)(*[a.copy() if isinstance(a, np.ndarray) else a for a in args], *outs)
        results.append(outs)
    return results


@pytest.mark.parametrize("N", [2, 25, 70])
@pytest.mark.parametrize("detector", [0, 1, 2])
@pytest.mark.parametrize("compute_gain", [True, False])
def test_fused_step_agrees_with_the_separate_kernels(N, detector, compute_gain):
    rng = np.random.default_rng(N + 10 * detector + compute_gain)
    B, S, L, P = 5, 3, 4, N * (N - 1) // 2
    threshold = np.full((S, B, P + 1), np.inf, np.float32)
    threshold[..., :P] = rng.uniform(-20.0, 20.0, (S, B, P))
    power = rng.uniform(0, 0.1, (B, N)) * (rng.uniform(size=(B, N)) < 0.7)
    log10_power = np.log10(np.maximum(power, 1e-300))
    uav = rng.uniform(0, 2000, (B, S + 2, L, 3))[:, 1:2]  # a strided view, as the window's
    uav[..., 2] = 100.0
    nodes = rng.uniform(0, 2000, (B, N, 3))
    gain = rng.uniform(1e-9, 1e-6, (B, 1, L, N))  # used as it is when compute_gain is False
    weights = np.array([1.0, 2.0, 0.5, float(N), N * 0.1])
    sinks = np.array([0, N - 1], np.int64)
    d2 = np.zeros((B, 1, L, N))
    NUMPY.squared_distance(uav, nodes, d2)
    g = 1.0 / d2 if compute_gain else gain
    contribution = g[:, 0] * power[:, None]
    level = contribution.max(axis=-1) if detector == 1 else contribution.sum(axis=-1)
    threshold_w = float(np.median(level.max(axis=1)))  # about half the networks detected
    outputs = [gain, np.zeros((B, N), np.intp), np.zeros(B, np.intp), np.zeros(B), np.zeros(B), np.zeros(B),
               np.zeros(B, bool), np.zeros((B, L)), np.zeros(B), np.zeros(B), np.zeros((B, L)), np.zeros(B),
               np.zeros(B, bool), np.zeros(B)]
    args = (threshold, 2, log10_power, power, 3, sinks, uav, nodes)
    results = []
    for k in (NUMPY, NUMBA):
        outs = [o.copy() for o in outputs]
        k.step(*args, outs[0], compute_gain, detector, threshold_w, weights, *outs[1:])
        results.append(outs)
    for x, y in zip(*results):
        np.testing.assert_array_equal(x, y)
    # the separate kernels, as the step ran before they were fused
    out_links, satisfied, pairs, largest, reach = (np.zeros((B, N), np.intp), np.zeros(B, np.intp), np.zeros(B),
                                                   np.zeros(B), np.zeros(B))
    NUMPY.links(threshold, 2, log10_power, 3, sinks, out_links, satisfied, pairs, largest, reach)
    detection = [np.zeros((B, L)), np.zeros(B), np.zeros(B), np.zeros((B, L)), np.zeros(B), np.zeros(B, bool)]
    NUMPY.detect(g, 0, power, detector, threshold_w, *detection)
    got = results[1]
    for x, y in zip([g, out_links, satisfied, pairs, largest, reach, largest == 1.0, *detection], got[:13]):
        np.testing.assert_array_equal(x, y)
    if detector != 2:
        assert 0 < got[12].sum() < B or N == 2
        want = np.zeros(B)
        NUMPY.reward(satisfied, detection[4], detection[2], weights, want)
        np.testing.assert_array_equal(got[13], want)


@pytest.mark.parametrize("backend", kernels.BACKENDS)
def test_the_flat_observation_is_the_dict_flattened(backend):
    flat_env, env = (CovertCommEnv(flatten_observation=f, backend=backend) for f in (True, False))
    flat_venv, venv = (CovertCommVectorEnv(num_envs=2, flatten_observation=f, backend=backend) for f in (True, False))
    pairs = [(flat_env.reset(seed=1)[0], env.reset(seed=1)[0]), (flat_venv.reset(seed=1)[0], venv.reset(seed=1)[0])]
    rng = np.random.default_rng(0)
    for t in range(85):
        a = rng.uniform(-1, 1, (2, 25)).astype(np.float32)
        pairs.append((flat_env.step(a[0])[0], env.step(a[0])[0]))
        pairs.append((flat_venv.step(a)[0], venv.step(a)[0]))
    for i, (flat, obs) in enumerate(pairs):
        np.testing.assert_array_equal(flat, flatten_central(obs, batched=i % 2 == 1))
        assert flat.dtype == np.float32 and all(v.flags.c_contiguous for v in obs.values())
