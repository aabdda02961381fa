"""Malformed arrays and the fuzz cases built from them: actions (single and
vector env), controller options and observations, predictor tracks and
horizons. Judged by :func:`tools.fuzzing.judge`."""

from __future__ import annotations

from typing import Any, Iterator

import numpy as np

from tools.fuzzing import Case, _expect

__all__ = ["action_cases", "controller_cases", "malformed_array", "predictor_cases"]


# ----------------------------------------------------------------- arrays

def malformed_array(rng: np.random.Generator, shape: tuple[int, ...], low: float = -1.0, high: float = 1.0) -> tuple[Any, bool | None, str]:
    """An array-like for a parameter of ``shape`` real numbers: (value, valid, label).
    Valid: real ints or floats of exactly that shape (lists too), finite; None: either."""
    good = rng.uniform(low, high, shape)
    n = int(np.prod(shape))
    pick = int(rng.integers(30))
    if pick < 8:
        forms = [
            ("float32", lambda: good.astype(np.float32)), ("float64", lambda: good),
            ("list", lambda: good.tolist()), ("float16", lambda: good.astype(np.float16)),
            ("int64", lambda: np.clip(np.round(good), -1, 1).astype(np.int64)),
            ("int8", lambda: np.clip(np.round(good), -1, 1).astype(np.int8)),
            ("out of range", lambda: 10.0 * good), ("huge finite", lambda: np.where(good > 0, 3e38, -3e38)),
        ]
        label, make = forms[pick]
        return make(), True, label
    wrong_shapes = [(n + 1,), (max(n - 1, 0),), (1, n), (n, 1), (n, 2), (), (0,), (1, 1, n)]
    if n == 25:
        wrong_shapes.append((5, 5))
    if len(shape) == 2:
        wrong_shapes += [(shape[1],), (n,), (shape[0], shape[1] + 1)]
    if pick < 14:
        s = wrong_shapes[int(rng.integers(len(wrong_shapes)))]
        return rng.uniform(low, high, s), False, f"shape {s}"
    flat = good.reshape(shape)
    if pick < 22:
        forms = [
            ("bool", lambda: flat > 0), ("complex", lambda: flat + 1j),
            ("numeric strings", lambda: flat.astype(str)), ("bytes", lambda: flat.astype("S8")),
            ("object", lambda: flat.astype(object)), ("masked", lambda: np.ma.masked_array(flat, mask=flat > 0)),
            ("datetime64", lambda: np.zeros(shape, dtype="datetime64[s]")),
            ("timedelta64", lambda: np.zeros(shape, dtype="timedelta64[s]")),
        ]
        label, make = forms[pick - 14]
        return make(), False, label
    if pick < 25:
        bad = flat.copy()
        bad.flat[int(rng.integers(n))] = [np.nan, np.inf, -np.inf][pick - 22]
        return bad, False, ["nan", "inf", "-inf"][pick - 22]
    forms = [
        ("None", lambda: None), ("string", lambda: "0.5"), ("dict", lambda: {"a": 1}),
        ("list with None", lambda: [None] * n),
        ("huge ints", lambda: np.full(shape, 10**30, dtype=object).tolist()),  # numbers: clip or refuse
    ]
    label, make = forms[pick - 25]
    return make(), (None if label == "huge ints" else False), label


# ----------------------------------------------------------------- action cases

def action_cases(rng: np.random.Generator, count: int, vector: bool = False) -> Iterator[Case]:
    """Malformed actions against one env (or a vector env of 2), stepped in turn."""
    import gymnasium as gym

    N = 25
    if vector:
        env = gym.make_vec("covert_env:CovertComm-v0", num_envs=2, predictor="constant_velocity")
        shape: tuple[int, ...] = (2, N)
    else:
        env = gym.make("covert_env:CovertComm-v0", predictor="constant_velocity")
        shape = (N,)
    env.reset(seed=int(rng.integers(2**31)))
    kind = "vector action" if vector else "action"
    for _ in range(count):
        value, ok, label = malformed_array(rng, shape)

        def run(value=value) -> Any:
            obs, reward, _, _, info = env.step(value)
            if not env.observation_space.contains(obs):
                return "outside: observation_space"
            return {"obs": dict(obs), "reward": reward}
        yield Case(kind, label, _expect(ok), ("action",), run)


# ----------------------------------------------------------------- controller cases

#: option -> (valid value makers, invalid values) for the controllers' constructors
_OPTIONS: dict[str, dict[str, tuple[list[Any], list[Any]]]] = {
    "covert_first": {
        "margin_m": ([0.0, 10.0, np.float32(5.0), 3], [-1.0, np.nan, np.inf, "10", None, True, 1j]),
        "margin_rate_mps": ([0.0, 2.5, np.float64(1.0)], [-0.1, np.nan, "2.5", None]),
        "margin_db": ([0.0, 3.0], [-3.0, np.inf, "3"]),
        "time_limit_s": ([None, 5.0], [0.0, -1.0, np.nan, np.inf, "1", True]),
        "node_limit": ([None, 1, 500, np.int64(50)], [0, -5, 2.5, "100", True, 10**12]),
    },
    "two_way": {
        "objective": (["max_received", "total_power"], ["max", None, 1]),
        "max_partners": ([None, 5, 8, np.int64(7)], [4, 0, 2.5, "6", True]),
        "time_limit_s": ([None, 5.0], [0.0, -1.0, np.nan, "1"]),
        "node_limit": ([None, 100], [0, 1.5, "x"]),
    },
}


def controller_cases(rng: np.random.Generator, count: int) -> Iterator[Case]:
    """Controller options and malformed observations, on a scenario's real observations."""
    import gymnasium as gym

    import baselines

    env = gym.make("covert_env:CovertComm-v0", preset="hard", predictor="constant_velocity")
    config = env.unwrapped.config
    obs, _ = env.reset(seed=int(rng.integers(2**31)))
    observations = [obs]
    for _ in range(5):
        obs = env.step(env.action_space.sample())[0]
        observations.append(obs)
    names = sorted(_OPTIONS)
    for k in range(count):
        name = names[int(rng.integers(len(names)))]
        obs = observations[int(rng.integers(len(observations)))]
        if k % 2 == 0:  # a constructor option
            option = sorted(_OPTIONS[name])[int(rng.integers(len(_OPTIONS[name])))]
            good, bad = _OPTIONS[name][option]
            ok = bool(rng.integers(2))
            value = (good if ok else bad)[int(rng.integers(len(good if ok else bad)))]

            def run(name=name, option=option, value=value, obs=obs) -> Any:
                ctrl = baselines.get(name, config, **{option: value})
                return _controller_output(ctrl, obs, config)
            yield Case("controller option", f"{name}({option}={value!r})", _expect(ok), (option,), run)
        else:  # one key of the observation malformed
            key = sorted(obs)[int(rng.integers(len(obs)))]
            space = env.observation_space[key]
            value, ok, label = malformed_array(rng, space.shape, float(space.low.min()), float(space.high.max()))
            if ok:
                value = np.clip(np.asarray(value, dtype=float), space.low, space.high)  # a valid value stays in the space
            bad_obs = {**obs, key: value}
            if label == "None" and rng.integers(2):
                bad_obs.pop(key)
                label = "missing"

            def run(name=name, bad_obs=bad_obs) -> Any:
                return _controller_output(baselines.get(name, config), bad_obs, config)
            yield Case("controller observation", f"{name}: observation[{key!r}] {label}", _expect(ok), (key,), run)


def _controller_output(ctrl, obs, config) -> Any:
    action, _ = ctrl.predict(obs)
    if action.shape != (config.ground.num_nodes,) or not np.all(np.abs(action) <= 1.0):
        return "outside: action space"
    return action


# ----------------------------------------------------------------- predictor cases

def predictor_cases(rng: np.random.Generator, count: int, names: tuple[str, ...], kind: str = "predictor") -> Iterator[Case]:
    """Malformed tracks and horizons for the named predictors."""
    import predictors

    from covert_env.validation import MAX_HORIZON_STEPS

    models = {name: predictors.get(name) for name in names}
    for k in range(count):
        name = names[int(rng.integers(len(names)))]
        shortest = models[name].min_track_length
        H, L = int(rng.integers(shortest, shortest + 12)), int(rng.integers(1, 6))
        horizon: Any = int(rng.integers(1, 200))
        if k % 3 == 0:  # a malformed horizon, a valid track
            options = [(0, False), (-1, False), (2.5, False), (True, False), (1e9, False), (10**9, False),
                       ("5", False), (None, False), (MAX_HORIZON_STEPS + 1, False), (np.int64(40), True),
                       (MAX_HORIZON_STEPS, True), (1, True)]
            horizon, ok = options[int(rng.integers(len(options)))]
            value: Any = _track(rng, H, L)
            label, names_ = f"horizon={horizon!r}", ("horizon",)
        else:
            value, ok, label = malformed_array(rng, (H, L, 3), -500.0, 500.0)
            if ok:
                value = _track(rng, H, L, dtype=np.asarray(value).dtype, as_list=isinstance(value, list))
            names_ = ("track",)

        def run(model=models[name], value=value, horizon=horizon) -> Any:
            out = model.predict(value, horizon)
            if out.shape != (horizon, np.asarray(value).shape[1], 3):
                return "outside: forecast shape"
            return out
        yield Case(kind, f"{name}: {label}", _expect(ok), names_, run)


def _track(rng: np.random.Generator, H: int, L: int, dtype: Any = np.float64, as_list: bool = False) -> Any:
    """A plausible track: UAVs at 20 m/s, 0.1 s steps, 300 m up."""
    start = np.concatenate([rng.uniform(2000, 3000, (L, 2)), np.full((L, 1), 300.0)], axis=1)
    heading = rng.uniform(0, 2 * np.pi, L)
    step = np.stack([2.0 * np.cos(heading), 2.0 * np.sin(heading), np.zeros(L)], axis=1)
    track = start[None] + np.arange(H)[:, None, None] * step[None]
    if np.dtype(dtype).kind not in "f":
        dtype = np.float64
    track = track.astype(dtype)
    return track.tolist() if as_list else track
