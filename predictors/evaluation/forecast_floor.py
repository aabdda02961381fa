"""The forecast floor: the error at each horizon that no forecaster can remove.

A swarm's future depends on draws its behaviour has not made yet (the next step of an
Ornstein-Uhlenbeck turn, a waypoint to come, a neighbour's reaction to them). A
forecaster that knew everything about a flight up to a sensing instant, every UAV's
exact state, the behaviour's hidden parameters and its controller's internal state,
still could not know those draws. In mean square its best forecast is the mean over the
futures the behaviour could fly from there, and its error the spread of those futures.
A forecaster that sees only the sensed past knows less, so it cannot do better on
average: that spread is a lower bound, the *floor*, on the RMSE of every forecaster at
every sensing-noise level, learned or not.

It is computed by branching. Flight ``i`` of a behaviour (flown from
``np.random.default_rng([seed, crc32(member), L, i])``, as
:func:`predictors.evaluation.family_sensed.fly_flights` flies it) is flown again
``branches`` times per sensing instant with the same random stream up to the instant and
a fresh one after it: the branch's rows up to the instant's are the flight's own, bit for
bit (checked), the rows after it are another future of the same flight. The switch comes
at the controller's call whose turn first moves the row after the instant, so the
branches know nothing the past does not fix (a later switch would only lower the floor).
At each instant and horizon step the truth and its branches are ``branches + 1``
exchangeable draws of the future given everything up to the instant; their sample
variance (3-D, ``ddof=1``) estimates the floor's mean-square error without bias.

The floor is a lower bound, not the error a forecaster should reach: at a UAV's first
noisy fix a forecaster does not know its turn rate, which the branches do. Where the
floor is near a reference forecaster's error no forecaster can beat that reference by
much; where it is far below, the gap is what the past does not tell, or what a forecaster
has not learned from it, and the floor alone cannot say which.

A behaviour can be branched when it draws every random number from the ``rng`` it is
given and flies once through :func:`predictors.training.families.fly_controlled` or
:func:`covert_env.mobility.simulate_trajectory` (a swarm of the env's own, stepped one step
at a time): every family member (the two covert_env presets, ``flocking`` and ``patrol``,
included) and every held-out model in ``benchmarks/heldout_swarms*.py``. Anything else is
refused by name.
"""

from __future__ import annotations

import zlib
from contextlib import contextmanager
from typing import Any, Callable, Iterator

import numpy as np

from covert_env.config import make_config
from covert_env.validation import check_integer

from predictors.evaluation.family_sensed import HORIZONS, REFERENCE, Fly, flight_picks, fly_flights, horizon_summary, sensed_runs

#: first word of the branches' seeds, so no branch shares a stream with a flight or with the sensing noise
BRANCH_SEED = 70_417


class _SwitchingGenerator:
    """A stand-in for a :class:`numpy.random.Generator` that draws from ``before`` until
    :meth:`switch`, then from ``after``."""

    def __init__(self, before: np.random.Generator, after: np.random.Generator):
        self._current, self._after = before, after

    def switch(self) -> None:
        self._current = self._after

    def __getattr__(self, name: str) -> Any:
        return getattr(self._current, name)


class _Done(Exception):
    """Raised inside a branch once its last needed row is recorded: the rest is not flown."""


@contextmanager
def _branching(fly: Fly, hooks: dict[str, Callable]) -> Iterator[dict[str, int]]:
    """While open, each flight function named in ``hooks`` (``fly_controlled`` and
    ``simulate_trajectory``, in the families module and in ``fly``'s own module) runs
    ``hooks[name](original, *args)`` instead; yields the number of calls of each."""
    from predictors.training import families

    calls = {name: 0 for name in hooks}
    saved: list[tuple[dict, str, Any]] = []
    own = getattr(getattr(fly, "__wrapped__", fly), "__globals__", None)  # a checked flight's own function
    for name, hook in hooks.items():
        original = families.__dict__[name]

        def patched(*args, name=name, hook=hook, original=original):
            calls[name] += 1
            return hook(original, *args)

        for space in [families.__dict__] + ([own] if own is not None and own is not families.__dict__ else []):
            if space.get(name) is original:
                saved.append((space, name, original))
                space[name] = patched
    try:
        yield calls
    finally:
        for space, name, original in saved:
            space[name] = original


def branch_futures(fly: Fly, member: str, num_uavs: int, length: int, flight_seed: Any, row: int, horizon: int,
                   branches: int, branch_seed: Any, truth: np.ndarray | None = None) -> np.ndarray:
    """Positions (branches, horizon + 1, L, 3) m at rows ``row .. row + horizon`` of ``branches``
    re-flights of one flight of ``length`` rows (drawn from ``default_rng(flight_seed)``), each
    with the flight's own stream up to ``row`` and ``default_rng([*branch_seed, b])`` after it.
    ``truth`` (length, L, 3): the flight itself, to check the branches share its past."""
    branches = check_integer("branches", branches, minimum=1)
    horizon = check_integer("horizon", horizon, minimum=1)
    if not 1 <= row or row + horizon >= length:
        raise ValueError(f"row must be in 1 .. length - horizon - 1 = {length - horizon - 1}, got row={row}")
    out = np.empty((branches, horizon + 1, num_uavs, 3))

    for b in range(branches):
        rng = _SwitchingGenerator(np.random.default_rng(flight_seed), np.random.default_rng([*branch_seed, b]))

        def at(j: int, x: np.ndarray, y: np.ndarray, b=b, rng=rng) -> None:
            """The flight's row ``row + j`` is (x, y) as the next turn is computed."""
            if j == -1:  # this call's turn first moves row + 1
                rng.switch()
            if 0 <= j <= horizon:
                out[b, j, :, 0], out[b, j, :, 1] = x, y
                if j == horizon:
                    raise _Done

        def on_fly(original, cfg, state, steps, control, b=b):
            first = steps - length  # the iteration of row 0 (after the behaviour's warm-up)
            out[b, :, :, 2] = cfg.uav.uav_altitude_m

            def switching(state, t):
                at(t - first - row, state.x, state.y)  # fly_controlled's row t is the state this call sees
                return control(state, t)

            return original(cfg, state, steps, switching)

        def on_trajectory(original, config, num_steps, generator, centre_xy=None, b=b):
            from covert_env import mobility

            first, done, step = num_steps - length, [0], mobility.SwarmBatch.step
            out[b, :, :, 2] = config.uav.uav_altitude_m

            def stepping(batch, idx=slice(None)):
                if batch._closed_form:
                    raise ValueError(f"behaviour {member!r} is flown in closed form between steps: its futures cannot be branched")
                done[0] += 1
                at(done[0] - 1 - first - row, batch.x[0], batch.y[0])  # the state before step c is row c
                return step(batch, idx)

            mobility.SwarmBatch.step = stepping
            try:
                return original(config, num_steps, generator, centre_xy)
            finally:
                mobility.SwarmBatch.step = step

        finished = False
        with _branching(fly, {"fly_controlled": on_fly, "simulate_trajectory": on_trajectory}) as calls:
            try:
                fly(member, num_uavs, length, rng)
            except _Done:
                finished = True
        if sum(calls.values()) != 1 or not finished:
            raise ValueError(f"behaviour {member!r} is not flown once through predictors.training.families.fly_controlled "
                             f"or covert_env.mobility.simulate_trajectory (calls: {calls}): its futures cannot be branched")
        if truth is not None and not np.array_equal(out[b, 0], truth[row]):
            raise ValueError(f"behaviour {member!r}: a branch's row {row} differs from the flight's: its draws do not "
                             f"all come from the rng it is given, so its futures cannot be branched")
    return out


def floor_mse(fly: Fly, member: str, num_uavs: int, flights: int = 20, steps: int = 800, branches: int = 8,
              seed: int = 0, config=None, horizon: int = 80, truth: np.ndarray | None = None) -> np.ndarray:
    """The floor's mean-square error (flights, horizon) m^2 per flight, over every sensing instant of
    ``steps`` and every UAV, of the flights :func:`~predictors.evaluation.family_sensed.evaluate_behaviour`
    scores (the same seeds, track length, interval and length)."""
    branches = check_integer("branches", branches, minimum=1)
    cfg = make_config(make_config("paper") if config is None else config, num_uavs=num_uavs)
    s = cfg.sensing
    length = s.track_length - 1 + steps + s.prediction_horizon
    horizon = check_integer("horizon", horizon, minimum=1, maximum=s.prediction_horizon)
    if truth is None:
        truth = fly_flights(fly, member, num_uavs, flights, length, seed)
    code = zlib.crc32(member.encode())
    per = np.zeros((flights, horizon))
    instants = range(0, steps, s.sensing_interval)
    for f in range(flights):
        for i, t in enumerate(instants):
            k = s.track_length - 1 + t  # the row of the instant
            futures = branch_futures(fly, member, num_uavs, length, [seed, code, num_uavs, f], k, horizon, branches,
                                     [BRANCH_SEED, seed, code, num_uavs, f, i], truth[f])
            draws = np.concatenate([truth[f, None, k + 1 : k + 1 + horizon], futures[:, 1:]])  # (branches + 1, horizon, L, 3)
            draws = draws - draws[0]  # the same variance, exactly zero where every future is the truth's
            per[f] += draws.var(axis=0, ddof=1).sum(axis=-1).mean(axis=-1)
    return per / len(instants)


def floor_rows(fly: Fly, member: str, num_uavs: int, noise_levels, max_turn_rate_radps: float, flights: int = 20,
               steps: int = 800, branches: int = 8, horizons=HORIZONS, seed: int = 0, resamples: int = 1000,
               info: dict[str, Any] | None = None, config=None) -> list[dict[str, Any]]:
    """One row per noise level: the floor's RMSE (m) at ``horizons`` with its 95% bootstrap interval
    over flights, constant turn's (through its tracker, as ``eval-family`` scores it) and the floor's
    ratio to it with a paired interval: the smallest ratio to constant turn any forecaster can reach
    on these flights, on average."""
    import predictors

    cfg = make_config(make_config("paper") if config is None else config, num_uavs=num_uavs)
    s = cfg.sensing
    truth = fly_flights(fly, member, num_uavs, flights, s.track_length - 1 + steps + s.prediction_horizon, seed)
    floor = floor_mse(fly, member, num_uavs, flights, steps, branches, seed, cfg, max(horizons), truth)
    picks = flight_picks(seed, flights, resamples)  # the flights' resamples of eval-family's rows
    scenario = (info or {}).get("scenario")  # a covert_env preset's member: its scenario binds the reference
    rows = []
    for noise_m in noise_levels:
        run = sensed_runs({REFERENCE: predictors.get(REFERENCE)}, fly, member, num_uavs, noise_m, max_turn_rate_radps,
                          flights, steps, seed, cfg, scenario, 0.0, truth)[REFERENCE]
        ref = (run.errors ** 2).mean(axis=(1, 3))  # (F, horizon)
        row = {"member": member, "num_uavs": num_uavs, "noise_m": float(noise_m), "flights": flights,
               "branches": branches, **{k: v for k, v in (info or {}).items() if k != "scenario"},
               "floor_m": {}, "floor_ci95_m": {}, "reference_m": {},
               "floor_ratio": {}, "floor_ratio_ci95": {}}
        for h in horizons:
            k = str(h)
            row["floor_m"][k], row["floor_ci95_m"][k], row["floor_ratio"][k], row["floor_ratio_ci95"][k] = horizon_summary(
                floor[:, h - 1], ref[:, h - 1], picks)
            row["reference_m"][k] = float(np.sqrt(ref[:, h - 1].mean()))
        rows.append(row)
    return rows
