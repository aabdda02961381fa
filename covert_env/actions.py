"""The action mapping: one number in [-1, 1] per node -> transmit power (W).

Powers span several decades (microwatts to 0.1 W), so the mapping is
logarithmic: ``P = Pmax * 10 ** (-decades * (1 - a) / 2)`` for ``a`` in
(-1, 1], and ``a = -1`` is silence (``P = 0``). With the defaults
(Pmax = 0.1 W, 5 decades) a = 1 is 0.1 W, a = 0 is 0.32 mW and a -> -1 is 1 uW.
Finite out-of-range actions are clipped to [-1, 1]; NaN or inf raise.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import kernels
from .config import ScenarioConfig


#: the smallest action that transmits: about Pmax * 10^-decades
LOWEST_ACTION = -1.0 + 1e-6  # representable in float32


def check_actions(actions: Any, shape: tuple[int, ...], name: str = "action") -> np.ndarray:
    """Validate actions of exactly ``shape`` ((N,) for one env, (B, N) for a batch; a list of
    numbers is fine); return them clipped to [-1, 1] as float64. Bool, complex, string,
    object, masked and datetime input is a TypeError; a wrong shape or NaN/inf a ValueError
    naming where it is."""
    if isinstance(actions, np.ma.MaskedArray):
        raise TypeError(f"{name} must be a plain numeric array of shape {shape}, got a masked array")
    try:
        arr = np.asarray(actions)
    except (TypeError, ValueError) as err:  # ragged lists and the like
        raise TypeError(f"{name} must be a numeric array of shape {shape}, got {type(actions).__name__}: {err}") from None
    if arr.dtype.kind not in "iuf":
        raise TypeError(
            f"{name} must hold real numbers (int or float), got dtype {arr.dtype} "
            f"({type(actions).__name__}); expected shape {shape} in [-1, 1]"
        )
    if arr.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got shape {arr.shape}")
    a = arr.astype(np.float64)
    # NaN or inf anywhere makes the largest or the smallest non-finite (reductions that never overflow)
    if not (math.isfinite(np.maximum.reduce(a, axis=None, initial=0.0))
            and math.isfinite(np.minimum.reduce(a, axis=None, initial=0.0))):
        bad = np.argwhere(~np.isfinite(a))
        where = "node index(es)" if a.ndim == 1 else "(env, node)"
        listed = bad[:, 0].tolist() if a.ndim == 1 else bad[0].tolist()
        raise ValueError(f"{name} must be finite; got {float(a[tuple(bad[0])])!r} at {where} {listed}")
    return np.minimum(np.maximum(a, -1.0), 1.0)


def check_action(action: Any, num_nodes: int) -> np.ndarray:
    """Validate one env's action (N,); see :func:`check_actions`."""
    return check_actions(action, (num_nodes,))


def action_to_power(action: np.ndarray, config: ScenarioConfig) -> np.ndarray:
    """Actions in [-1, 1] (already checked) -> powers in W; -1 is silence."""
    half_span = config.power_decades * math.log(10.0) / 2.0
    power = np.exp(half_span * action + (math.log(config.ground.max_power_w) - half_span))
    power[action <= -1.0] = 0.0
    return power


def checked_power(actions: Any, shape: tuple[int, ...], config: ScenarioConfig, name: str = "action",
                  backend: str | None = None) -> np.ndarray:
    """``action_to_power(check_actions(actions, shape, name), config)``, the same numbers: a
    float32 or float64 array of ``shape`` goes through one kernel (``backend``'s, see
    :mod:`covert_env.kernels`) and numpy's ``exp``; anything else, and any error, through
    :func:`check_actions` (which raises, naming where)."""
    if (type(actions) is np.ndarray and actions.shape == shape and actions.dtype in _FLOATS
            and actions.flags.c_contiguous):
        half_span = config.power_decades * math.log(10.0) / 2.0
        argument = np.empty(shape)
        if kernels.get(backend).power_argument(actions.reshape(-1), half_span,
                                               math.log(config.ground.max_power_w) - half_span, argument.reshape(-1)):
            return np.exp(argument, out=argument)  # exp(-inf) = 0 W: silence
    return action_to_power(check_actions(actions, shape, name), config)


_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))


def power_to_action(power: np.ndarray, config: ScenarioConfig, checked: bool = False) -> np.ndarray:
    """Inverse mapping, for controllers that compute powers in W. Zero maps to
    -1 (silence); a positive power below the lowest level Pmax*10^-decades is
    rounded up to that level (a link is never lost to rounding); above Pmax, 1.
    ``checked=True`` skips the input check (for powers already known finite and >= 0)."""
    p = np.asarray(power, dtype=float)
    if not checked and (not np.isfinite(p).all() or (p < 0).any()):
        raise ValueError(f"power must be finite and >= 0 W, got {p.tolist()}")
    pmax = config.ground.max_power_w
    a = np.log10(np.maximum(p, 1e-300) / pmax)
    a *= 2.0 / config.power_decades
    a += 1.0
    np.maximum(a, LOWEST_ACTION, out=a)
    np.minimum(a, 1.0, out=a)
    a[p <= 0.0] = -1.0
    return a
