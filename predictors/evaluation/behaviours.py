"""Swarm models of one's own: a behaviours file, checked where it is read.

A behaviours file is a Python file that defines

* ``MEMBERS``: a non-empty dict of name -> a record with ``coupled`` and ``constant_turn_exact``
  (booleans: do the UAVs steer each other; is constant turn the true model), and optionally
  ``drift`` (turn rates that drift slowly); a :class:`predictors.training.families.Member` or a
  dict with those keys;
* ``simulate_flight(member, L, steps, rng)``: the positions of one flight of ``L`` UAVs,
  an array (steps, L, 3) in metres, every draw taken from the ``numpy.random.Generator`` ``rng``;
* optionally ``MAX_TURN_RATE_RADPS``, the turn-rate bound its UAVs keep (default: the paper
  preset's), which the forecasters' physical limits use.

``covert-uav eval-family --behaviours FILE`` and the scripts that take ``--behaviours``
(``benchmarks/forecast_floor.py``, ``instant_errors.py``, ``first_instant_tradeoff.py``) read it
through :func:`load_behaviours`, which refuses a file without these names, and whose flights
are checked as they are flown: a flight of another shape, or with a NaN or infinite position,
is refused naming the file, the member and what came back.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

#: the fields each member's record must have (``drift`` is optional)
MEMBER_FIELDS = ("coupled", "constant_turn_exact")


class CheckedFlight:
    """``simulate_flight`` of a behaviours file, whose every flight is checked for shape and finiteness."""

    def __init__(self, fly: Callable[..., Any], path: Path):
        self.fly, self.path = fly, path
        self.__wrapped__ = fly  # the file's own function (the forecast floor patches its module's names)

    def __call__(self, member: str, num_uavs: int, steps: int, rng: np.random.Generator) -> np.ndarray:
        got = self.fly(member, num_uavs, steps, rng)
        call = f"{self.path}: simulate_flight({member!r}, {num_uavs}, {steps}, rng)"
        try:
            if got is None or np.ndim(got) == 0:
                raise TypeError
            out = np.asarray(got, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{call} must return positions (steps, L, 3) in metres, got {type(got).__name__}") from None
        if out.shape != (steps, num_uavs, 3):
            raise ValueError(f"{call} must return positions of shape ({steps}, {num_uavs}, 3) in metres, "
                             f"got shape {out.shape}")
        if not np.isfinite(out).all():
            bad = np.argwhere(~np.isfinite(out))[0]
            raise ValueError(f"{call} returned a non-finite position ({out[tuple(bad)]} at step {bad[0]}, UAV {bad[1]})")
        return out


def _field(record: Any, key: str) -> Any:
    return record[key] if isinstance(record, Mapping) else getattr(record, key)


def _has(record: Any, key: str) -> bool:
    return key in record if isinstance(record, Mapping) else hasattr(record, key)


def load_behaviours(path: str | Path | None) -> tuple[dict[str, dict[str, Any]], Callable[..., np.ndarray]]:
    """(members, fly) of the training family (``path`` None), or of the behaviours file at ``path``:
    ``members[name]`` holds ``max_turn_rate_radps``, ``coupled``, ``constant_turn_exact`` and ``drift``;
    ``fly(member, L, steps, rng)`` flies one flight."""
    from predictors.evaluation.family_sensed import family_fly, family_members

    if path is None:
        return family_members(), family_fly
    from covert_env.config import make_config

    path = Path(path)
    spec = importlib.util.spec_from_file_location("behaviours", path)
    if spec is None or not path.is_file():
        raise ValueError(f"--behaviours: {path} is not a Python file")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up by name
    spec.loader.exec_module(module)
    records, fly = getattr(module, "MEMBERS", None), getattr(module, "simulate_flight", None)
    if not isinstance(records, Mapping) or not records:
        raise ValueError(f"--behaviours: {path} must define MEMBERS, a non-empty dict of name -> a record with "
                         f"{' and '.join(MEMBER_FIELDS)} (e.g. predictors.training.families.Member); got "
                         f"{type(records).__name__ if records is not None else 'none'}")
    if not callable(fly):
        raise ValueError(f"--behaviours: {path} must define simulate_flight(member, L, steps, rng), returning "
                         "positions (steps, L, 3) in metres")
    for name, record in records.items():
        missing = [k for k in MEMBER_FIELDS if not _has(record, k)]
        if not isinstance(name, str) or missing:
            raise ValueError(f"--behaviours: {path}: MEMBERS[{name!r}] must be a record with {list(MEMBER_FIELDS)} "
                             f"under a str name; it lacks {missing}")
    bound = float(getattr(module, "MAX_TURN_RATE_RADPS", make_config("paper").uav.max_turn_rate_radps))
    if not np.isfinite(bound) or bound <= 0:
        raise ValueError(f"--behaviours: {path}: MAX_TURN_RATE_RADPS must be a positive number, got {bound!r}")
    members = {name: {"max_turn_rate_radps": bound, "coupled": bool(_field(m, "coupled")),
                      "constant_turn_exact": bool(_field(m, "constant_turn_exact")),
                      "drift": bool(_field(m, "drift")) if _has(m, "drift") else False}
               for name, m in records.items()}
    return members, CheckedFlight(fly, path)
