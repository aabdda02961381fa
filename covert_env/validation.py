"""One set of input checks for the whole package (configs, envs, predictors, controllers).

Every check names the parameter, the value received and what was expected, and
returns the value as a plain Python number, so numpy scalars (``np.float32(300.0)``,
``np.int64(4)``) are accepted as numbers while bools, strings, complex numbers and
non-finite values are refused. Nothing here imports Gymnasium, PettingZoo or torch.
"""

from __future__ import annotations

import difflib
import math
import numbers
from typing import Any, Sequence

import numpy as np

#: the longest forecast any predictor or environment accepts, in steps (1000 s at dt = 0.1 s)
MAX_HORIZON_STEPS = 10_000


def _describe(value: Any) -> str:
    return f"{value!r} ({type(value).__name__})"


def is_real_number(value: Any) -> bool:
    """A real number (Python or numpy), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def check_integer(name: str, value: Any, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """An integer (Python or numpy, not bool) within [minimum, maximum]; returned as int."""
    if not isinstance(value, numbers.Integral) or isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be an integer, got {_describe(value)}")
    value = int(value)
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{name} must be at most {maximum}, got {value!r}")
    return value


def check_real(
    name: str,
    value: Any,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    min_inclusive: bool = True,
    max_inclusive: bool = True,
    unit: str = "",
) -> float:
    """A finite real number within the given bounds; returned as float.

    ``-0.0`` compares equal to ``0.0`` and is returned as ``0.0``."""
    if not is_real_number(value):
        raise ValueError(f"{name} must be a finite real number, got {_describe(value)}")
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {value!r}")
    suffix = f" {unit}" if unit else ""
    if minimum is not None and (x < minimum or (not min_inclusive and x == minimum)):
        op = ">=" if min_inclusive else ">"
        raise ValueError(f"{name} must be {op} {minimum}{suffix}, got {value!r}")
    if maximum is not None and (x > maximum or (not max_inclusive and x == maximum)):
        op = "<=" if max_inclusive else "<"
        raise ValueError(f"{name} must be {op} {maximum}{suffix}, got {value!r}")
    return x + 0.0  # -0.0 -> 0.0


def check_positive(name: str, value: Any, *, maximum: float | None = None, unit: str = "") -> float:
    """A finite real number > 0 (and <= maximum)."""
    return check_real(name, value, minimum=0.0, min_inclusive=False, maximum=maximum, unit=unit)


def check_nonnegative(name: str, value: Any, *, maximum: float | None = None, unit: str = "") -> float:
    """A finite real number >= 0 (and <= maximum)."""
    return check_real(name, value, minimum=0.0, maximum=maximum, unit=unit)


def did_you_mean(value: Any, choices: Sequence[str]) -> str:
    """``"; did you mean 'x'?"`` naming the choices closest to ``value`` (difflib), or ``""``."""
    if not isinstance(value, str):
        return ""
    close = difflib.get_close_matches(value, [str(c) for c in choices], n=3, cutoff=0.7)
    return f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""


def unknown_name(kind: str, value: Any, choices: Sequence[str], *, prefix: str = "", hint: str = "") -> ValueError:
    """The error for a name that is not one of ``choices`` (a preset, controller, predictor, ...):
    ``"unknown KIND 'x'; expected one of [...]; did you mean 'y'?"``, after ``prefix`` (e.g.
    ``"--preset: "``), ending with ``hint``. Returned, for the caller to raise."""
    return ValueError(f"{prefix}unknown {kind} {value!r}; expected one of {list(choices)}{hint}"
                      f"{did_you_mean(value, choices)}")


def check_choice(name: str, value: Any, choices: Sequence[str]) -> str:
    """One of a fixed set of strings; a near miss gets a did-you-mean."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {list(choices)}, got {_describe(value)}{did_you_mean(value, choices)}")
    return value


def check_bool(name: str, value: Any) -> bool:
    """True or False (numpy bools accepted)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {_describe(value)}")
    return bool(value)


def check_horizon(value: Any, name: str = "horizon") -> int:
    """A forecast length in steps: 1 .. :data:`MAX_HORIZON_STEPS`."""
    return check_integer(name, value, minimum=1, maximum=MAX_HORIZON_STEPS)


def check_real_array(name: str, value: Any, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """A finite real numeric array (lists of numbers accepted), checked *before* any
    conversion: bool, complex, string, object, datetime and masked arrays are refused.
    Returned as float64."""
    if isinstance(value, np.ma.MaskedArray):
        raise TypeError(f"{name} must be a plain numeric array, got a masked array")
    arr = np.asarray(value)
    kind = arr.dtype.kind
    if kind not in "iuf":
        what = {"b": "bool", "c": "complex", "U": "string", "S": "bytes", "O": "object",
                "M": "datetime64", "m": "timedelta64", "V": "structured"}.get(kind, str(arr.dtype))
        raise TypeError(f"{name} must hold real numbers (int or float dtype), got {what} data (dtype {arr.dtype})")
    if shape is not None and arr.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got shape {arr.shape}")
    arr = arr.astype(np.float64, copy=False)
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0].tolist()
        raise ValueError(f"{name} must be finite, found {arr[tuple(bad)]!r} at index {bad}")
    return arr
