"""Seeded fuzzing of the package's inputs: configurations, actions, controller
inputs and predictor inputs, each case judged by one rule.

Every case knows, from how it was built, whether its input is valid. A valid
input must be accepted and give finite outputs; an invalid one must raise
``ValueError`` or ``TypeError`` whose message names the parameter. Outcomes:

``accepted``  valid, accepted, every output finite (and inside its space)
``refused``   invalid, refused with a clear error
``silent``    invalid but accepted: a silent wrong answer
``unclear``   another exception type, or a message that does not name the parameter
``nonfinite`` accepted, but an output is NaN/inf or outside its space
``rejected``  valid, but refused

Configurations are fuzzed here; actions, controller inputs and predictor
inputs in :mod:`tools.fuzzing_arrays`. Used by ``tests/test_fuzz.py`` (a
few hundred cases) and ``python -m tools.fuzz`` (thousands, with a table). The ranges fuzzed are the ones the configuration
declares (:func:`covert_env.config.field_ranges`); whether an accepted
scenario then runs with finite outputs is checked by running it.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, fields
from fractions import Fraction
from typing import Any, Callable, Iterator

import numpy as np

OUTCOMES = ("accepted", "refused", "silent", "unclear", "nonfinite", "rejected")
#: outcomes that count as failures
FAILURES = ("silent", "unclear", "nonfinite", "rejected")

VALID, INVALID, EITHER = "valid", "invalid", "either"


@dataclass(frozen=True)
class Case:
    """One input: ``run()`` does the call and returns its outputs; an error must
    name one of ``names``. ``expect`` is VALID, INVALID or EITHER (a valid input
    that a check between parameters may still refuse)."""

    kind: str
    label: str
    expect: str
    names: tuple[str, ...]
    run: Callable[[], Any]


def _expect(ok: bool | None) -> str:
    return EITHER if ok is None else (VALID if ok else INVALID)


def judge(case: Case) -> tuple[str, str]:
    """(outcome, detail) of running one case."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)  # an overflow downstream is a failure too
            outputs = case.run()
    except (ValueError, TypeError) as err:
        message = str(err)
        if not any(name in message for name in case.names):
            return "unclear", f"{type(err).__name__}: {message[:160]}"
        return ("rejected", message[:160]) if case.expect == VALID else ("refused", "")
    except Exception as err:  # noqa: BLE001 - classifying every failure is the point
        return "unclear", f"{type(err).__name__}: {str(err)[:160]}"
    if case.expect == INVALID:
        return "silent", "accepted"
    bad = _first_nonfinite(outputs)
    if bad:
        return "nonfinite", bad
    return "accepted", ""


def _first_nonfinite(outputs: Any, where: str = "output") -> str:
    if isinstance(outputs, dict):
        for key, value in outputs.items():
            bad = _first_nonfinite(value, f"{where}[{key!r}]")
            if bad:
                return bad
        return ""
    if isinstance(outputs, (list, tuple)):
        for k, value in enumerate(outputs):
            bad = _first_nonfinite(value, f"{where}[{k}]")
            if bad:
                return bad
        return ""
    if isinstance(outputs, str) and outputs.startswith("outside:"):
        return f"{where} {outputs}"
    arr = np.asarray(outputs)
    if arr.dtype.kind in "fc" and not np.isfinite(arr).all():
        return f"{where} is not finite"
    return ""


def run_cases(cases: Iterator[Case]) -> list[tuple[Case, str, str]]:
    return [(case, *judge(case)) for case in cases]


def table(results: list[tuple[Case, str, str]]) -> list[dict[str, Any]]:
    """One row per kind: the count of each outcome."""
    rows: dict[str, dict[str, Any]] = {}
    for case, outcome, _ in results:
        row = rows.setdefault(case.kind, {"kind": case.kind, "cases": 0, **{o: 0 for o in OUTCOMES}})
        row["cases"] += 1
        row[outcome] += 1
    return list(rows.values())


# ----------------------------------------------------------------- values

def _real_bounds(f) -> tuple[float, float, bool, bool]:
    check = f.metadata["check"]
    kw = check.keywords["check"].keywords if f.metadata.get("optional") else check.keywords
    return kw["minimum"], kw["maximum"], kw["min_inclusive"], kw["max_inclusive"]


def _in_range(x: float, lo: float, hi: float, lo_in: bool, hi_in: bool) -> bool:
    return (x > lo or (lo_in and x == lo)) and (x < hi or (hi_in and x == hi))


def real_value(rng: np.random.Generator, lo: float, hi: float, lo_in: bool, hi_in: bool) -> tuple[Any, bool]:
    """A value for a real field with its validity, judged independently of the config code."""
    pick = rng.integers(14)
    if pick < 5:  # inside the range: log-uniform over wide positive ranges
        if lo >= 0 and hi > 1e3 * max(lo, 1e-300):
            x = float(np.exp(rng.uniform(np.log(max(lo, hi * 1e-12)), np.log(hi))))
        else:
            x = float(rng.uniform(lo, hi))
        wrap = [float, np.float32, np.float64, lambda v: v, lambda v: Fraction(v).limit_denominator(10**6)][rng.integers(5)]
        value = wrap(x)
        return value, _in_range(float(value), lo, hi, lo_in, hi_in)
    if pick == 5:
        return lo, lo_in
    if pick == 6:
        return hi, hi_in
    if pick == 7:
        return -0.0, _in_range(0.0, lo, hi, lo_in, hi_in)
    if pick == 8:  # just outside
        return (float(np.nextafter(lo, -np.inf)) if lo_in else lo), False
    if pick == 9:
        return (float(np.nextafter(hi, np.inf)) if hi_in else hi), False
    extremes = [np.nan, np.inf, -np.inf, 1e308, -1e308, 5e-324, 4000.0, 1e39, 2**63, -1.0]
    if pick == 10:
        x = extremes[rng.integers(len(extremes))]
        return x, bool(np.isfinite(x)) and _in_range(float(x), lo, hi, lo_in, hi_in)
    wrong = ["1.0", None, 1 + 0j, True, [1.0], np.array([1.0]), np.array(1.0), np.float64("nan"), "nan", b"1"]
    return wrong[rng.integers(len(wrong))], False


def integer_value(rng: np.random.Generator, lo: int, hi: int) -> tuple[Any, bool]:
    pick = rng.integers(10)
    if pick < 5:
        k = int(np.exp(rng.uniform(np.log(max(lo, 1)), np.log(max(hi, 1) + 1))))
        k = min(max(k, lo), hi)
        wrap = [int, np.int64, np.int32, np.uint16 if k < 65536 else int, int][rng.integers(5)]
        return wrap(k), True
    if pick == 5:
        return [lo, hi][rng.integers(2)], True
    if pick == 6:
        return [lo - 1, hi + 1][rng.integers(2)], False
    wrong = [2**63, -(2**63), 2**100, 2.0, 2.5, np.nan, "4", True, None, np.float64(3.0), [3]]
    return wrong[rng.integers(len(wrong))], False


def choice_value(rng: np.random.Generator, choices: tuple[str, ...]) -> tuple[Any, bool]:
    pick = rng.integers(6)
    name = choices[rng.integers(len(choices))]
    if pick < 3:
        return (np.str_(name) if pick == 2 else name), True
    return [name.upper(), "", None, 1, [name], name + " "][rng.integers(6)], False


def bool_value(rng: np.random.Generator) -> tuple[Any, bool]:
    options = [(True, True), (False, True), (np.True_, True), (1, False), (0, False), ("True", False), (None, False), (1.0, False)]
    return options[rng.integers(len(options))]


def indices_value(rng: np.random.Generator, maximum: int) -> tuple[Any, bool | None]:
    """A value for a tuple-of-indices field: valid by itself, or None when only the
    relation to num_nodes decides (an index may exceed the scenario's nodes)."""
    pick = rng.integers(8)
    if pick < 4:
        k = rng.choice(30, size=rng.integers(0, 4), replace=False)
        wrap = [tuple, list, np.array, lambda v: tuple(np.int64(x) for x in v)][rng.integers(4)]
        return wrap([int(x) for x in k]), None
    wrong = [3, "0", (1, 1), (-1,), (maximum + 1,), (True,), (0.0,), np.zeros((1, 1), int), {0: 1}, None]
    return wrong[rng.integers(len(wrong))], False


def field_value(rng: np.random.Generator, f) -> tuple[Any, bool | None]:
    check = f.metadata["check"]
    optional = bool(f.metadata.get("optional"))
    if optional:
        if rng.integers(4) == 0:
            return None, True
        check = check.keywords["check"]
    from covert_env.config import check_index_tuple

    kw = getattr(check, "keywords", {})
    if getattr(check, "func", None) is check_index_tuple:
        return indices_value(rng, kw["maximum"])
    if "choices" in kw:
        value, ok = choice_value(rng, kw["choices"])
    elif "min_inclusive" in kw:
        value, ok = real_value(rng, *_real_bounds(f))
    elif "minimum" in kw:
        value, ok = integer_value(rng, kw["minimum"], kw["maximum"])
    else:
        value, ok = bool_value(rng)
    return value, ok or (optional and value is None)  # None is valid for an optional field


def config_fields() -> list:
    """Every declared flat field of the scenario configuration."""
    from covert_env.config import _COMPONENTS, ScenarioConfig

    out = [f for f in fields(ScenarioConfig) if "check" in f.metadata]
    for cls in _COMPONENTS.values():
        out.extend(f for f in fields(cls) if "check" in f.metadata)
    return out


# ----------------------------------------------------------------- config cases

#: an accepted scenario is run only when this small (seconds for thousands of cases)
RUN_LIMIT = {"num_nodes": 60, "num_uavs": 16, "window_bytes": 8 * 2**20, "horizon": 400}


def config_cases(rng: np.random.Generator, count: int, run_env: bool = True) -> Iterator[Case]:
    """Random overrides of 1-3 fields on a preset; accepted ones are stepped."""
    from covert_env.config import PRESETS

    all_fields = config_fields()
    presets = sorted(PRESETS)
    for _ in range(count):
        chosen = rng.choice(len(all_fields), size=rng.integers(1, 4), replace=False)
        overrides, invalid, names = {}, [], []
        for k in chosen:
            f = all_fields[k]
            value, ok = field_value(rng, f)
            overrides[f.name] = value
            names.append(f.name)
            if ok is False:
                invalid.append(f.name)
        preset = presets[rng.integers(len(presets))]
        seed = int(rng.integers(2**31))
        expect = INVALID if invalid else EITHER
        label = ", ".join(f"{k}={v!r}" for k, v in overrides.items())
        yield Case("config", f"{preset}: {label}", expect, tuple(names),
                   _config_run(preset, overrides, seed, run_env))


def _config_run(preset: str, overrides: dict[str, Any], seed: int, run_env: bool) -> Callable[[], Any]:
    def run() -> Any:
        from covert_env.config import make_config, window_memory_bytes

        config = make_config(preset, **overrides)
        flat = config.to_dict()
        for key, value in overrides.items():  # stored as the plain number given
            stored = flat[key]
            if stored is None and value is None:  # an optional field left to be derived
                continue
            if isinstance(stored, tuple) and all(type(k) is int for k in stored):  # a tuple of indices
                continue
            if type(stored) not in (int, float, bool, str):
                return f"outside: {key} stored as {type(stored).__name__}"
            if isinstance(stored, float) and stored != float(value):
                return f"outside: {key} stored as {stored!r}, given {value!r}"
        small = (
            config.ground.num_nodes <= RUN_LIMIT["num_nodes"] and config.uav.num_uavs <= RUN_LIMIT["num_uavs"]
            and window_memory_bytes(config) <= RUN_LIMIT["window_bytes"]
            and config.sensing.prediction_horizon <= RUN_LIMIT["horizon"]
        )
        return run_scenario(config, seed, steps=3) if (run_env and small) else {}
    return run


def run_scenario(config, seed: int, steps: int) -> dict[str, Any]:
    """Reset and step a scenario with random and extreme actions, and let two
    controllers plan on its observations; every output, checked."""
    import gymnasium as gym

    import baselines

    env = gym.make("covert_env:CovertComm-v0", config=config, predictor="constant_velocity",
                   disable_env_checker=True)
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    out: dict[str, Any] = {"reset_obs": dict(obs), "reset_info": _numeric(info)}
    controllers = [baselines.get("per_node", config)]
    if config.ground.num_nodes <= 30:
        controllers.append(baselines.get("covert_first", config))
    N = config.ground.num_nodes
    for t in range(steps):
        if not env.observation_space.contains(obs):
            return {"obs": "outside: observation_space"}
        kind = t % 3
        if kind == 0:
            action = rng.uniform(-1, 1, N).astype(np.float32)
        elif kind == 1:
            action = rng.choice(np.array([-1.0, -1.0 + 1e-6, 0.0, 1.0], dtype=np.float32), N)
        else:
            action = controllers[t % len(controllers)].predict(obs)[0]
            if not (action.shape == (N,) and np.all(np.abs(action) <= 1.0)):
                return {"controller": "outside: action space"}
        obs, reward, _, _, info = env.step(action)
        out[f"step{t}"] = {"obs": dict(obs), "reward": reward, "info": _numeric(info)}
    return out


def _numeric(info: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in info.items() if np.asarray(v).dtype.kind in "fcib"}


def corner_cases(rng: np.random.Generator, count: int) -> Iterator[Case]:
    """Scenarios with every real field at a random end of its range (the open end
    nudged inside), sizes kept small: where overflow would show if the ranges allowed it."""
    from covert_env.config import _COMPONENTS, ScenarioConfig

    for _ in range(count):
        overrides: dict[str, Any] = {}
        for f in config_fields():
            kw = getattr(f.metadata["check"], "keywords", {})
            if "min_inclusive" not in kw:  # integers, names, flags and optional fields keep their defaults
                continue
            lo, hi, lo_in, hi_in = _real_bounds(f)
            end = [lo if lo_in else float(np.nextafter(lo, hi)) * (1 + 1e-9) + 1e-300,
                   hi if hi_in else float(np.nextafter(hi, lo))][rng.integers(2)]
            overrides[f.name] = end
        overrides.update(num_nodes=int(rng.integers(6, 30)), required_links=int(rng.integers(1, 6)),
                         num_uavs=int(rng.integers(1, 5)), sensing_interval=int(rng.integers(1, 40)))
        overrides["prediction_horizon"] = overrides["sensing_interval"] + int(rng.integers(0, 40))
        overrides["cluster_side_m"] = min(overrides["cluster_side_m"], overrides["area_m"])
        seed = int(rng.integers(2**31))
        yield Case("corner", f"{overrides}", EITHER, tuple(overrides),
                   _config_run("paper", overrides, seed, True))
