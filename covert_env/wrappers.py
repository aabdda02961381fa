"""Gymnasium wrappers for outside RL libraries: a scaled observation and two structured actions.

Each wrapper works on :class:`covert_env.CovertCommEnv` (``gymnasium.make``)
and, as its ``Vector`` twin, on :class:`covert_env.CovertCommVectorEnv`
(``gymnasium.make_vec``), so SB3, CleanRL, Tianshou, TorchRL or RLlib take
them as they take any Gymnasium env::

    import gymnasium as gym
    from covert_env.wrappers import ScaledObservation, ResidualAction

    env = ResidualAction(ScaledObservation(gym.make("covert_env:CovertComm-v0", preset="hard_flocking")))

* :class:`ScaledObservation`: the central Dict observation as one flat ``Box``
  with a **fixed physical scaling** (:func:`scale_central`), so typical values
  are of order one and the scaling never drifts as running statistics do
  (``VecNormalize``); its bounds are the raw space's bounds mapped the same way.
* :class:`GateAction`: per node, keep the closed-form power tau_n(C) (the
  observation's ``required_action``) or stay silent; ``MultiBinary(N)``
  (1 = keep) or, with ``discrete=False``, ``Box(-1, 1, (N,))`` kept where > 0.
* :class:`ResidualAction`: ``Box(-1, 1, (N,))``, an offset on the closed form:
  the env gets ``clip(required_action + scale * a, -1, 1)`` (a = 0 is the
  per-node closed form, -1 at the env is silence).

The scaling (pmax_dbm, pdet_dbm: Pmax and P_det in dBm):

====================  ============================================  ============
key                   scaled value                                  typical
====================  ============================================  ============
required_power_dbm    (x - pmax_dbm) / 10: decades below Pmax       -1.5 .. 0
required_action       unchanged                                     -0.5 .. 0.5
link_threshold_dbm    (x - pmax_dbm) / 10                           -3 .. 4
node_xy               x / cluster_side_m                            -0.5 .. 0.5
uav_forecast          x / 1000 m (km)                               -1 .. 1
uav_gain_db           (x + pmax_dbm - pdet_dbm) / 10: dB over P_det -2 .. 3
                      at a UAV if the node sent Pmax, / 10
forecast_age          unchanged                                     0 .. 1
last_rx_ratio_log10   unchanged (only with ``warden_feedback=True``) -3 .. 1
====================  ============================================  ============

Flat order: :data:`covert_env.observation.CENTRAL_KEYS` (the same slices as
:func:`covert_env.observation.central_flat_layout`).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import RecordConstructorArgs
from gymnasium.vector import VectorActionWrapper, VectorObservationWrapper
from gymnasium.vector.utils import batch_space

from .config import ScenarioConfig
from .observation import central_keys, central_space, required_action
from .validation import check_real

_F32 = np.float32
#: metres per unit of the scaled UAV positions
UAV_LENGTH_SCALE_M = 1000.0


def scaling(config: ScenarioConfig) -> dict[str, tuple[float, float]]:
    """(offset, scale) per key: scaled = (x - offset) / scale."""
    pmax_dbm = 10.0 * math.log10(config.ground.max_power_w) + 30.0
    pdet_dbm = 10.0 * math.log10(config.detection.detection_threshold_w) + 30.0
    return {
        "required_power_dbm": (pmax_dbm, 10.0),
        "required_action": (0.0, 1.0),
        "link_threshold_dbm": (pmax_dbm, 10.0),
        "node_xy": (0.0, config.ground.cluster_side_m),
        "uav_forecast": (0.0, UAV_LENGTH_SCALE_M),
        "uav_gain_db": (pdet_dbm - pmax_dbm, 10.0),
        "forecast_age": (0.0, 1.0),
        "last_rx_ratio_log10": (0.0, 1.0),
    }


def scale_central(obs: Mapping[str, np.ndarray], config: ScenarioConfig) -> dict[str, np.ndarray]:
    """The central Dict observation (leading batch axes allowed) with each key scaled, float32."""
    out = {}
    for key, (offset, scale) in scaling(config).items():
        if key in obs:
            value = np.asarray(obs[key], dtype=_F32) - _F32(offset)
            value *= _F32(1.0 / scale)
            out[key] = value
    return out


def _flatten(scaled: Mapping[str, np.ndarray], keys: tuple[str, ...], batch_shape: tuple[int, ...]) -> np.ndarray:
    return np.concatenate([scaled[k].reshape(batch_shape + (-1,)) for k in keys], axis=-1)


def scaled_flat(obs: Mapping[str, np.ndarray], config: ScenarioConfig) -> np.ndarray:
    """The flat scaled observation (what :class:`ScaledObservation` gives) of a Dict observation,
    leading batch axes allowed: (..., D) float32."""
    keys = tuple(k for k in central_keys(True) if k in obs)
    batch = np.shape(obs["forecast_age"])[:-1]
    return _flatten(scale_central(obs, config), keys, batch)


def scaled_space(config: ScenarioConfig, warden_feedback: bool = False) -> spaces.Box:
    """The flat scaled observation's Box: the raw bounds mapped by :func:`scaling`."""
    raw = central_space(config, warden_feedback).spaces
    keys = central_keys(warden_feedback)
    low = scale_central({k: np.broadcast_to(raw[k].low, raw[k].shape) for k in keys}, config)
    high = scale_central({k: np.broadcast_to(raw[k].high, raw[k].shape) for k in keys}, config)
    return spaces.Box(_flatten(low, keys, ()), _flatten(high, keys, ()), dtype=_F32)


def _base(env: Any) -> Any:
    """The covert env under any wrappers (its ``config``, ``sim`` and options)."""
    base = env.unwrapped
    if not hasattr(base, "sim") or not hasattr(base, "config"):
        raise TypeError(f"these wrappers take a covert_env environment (CovertComm-v0), got {type(base).__name__}")
    return base


def _check_dict_observation(base: Any) -> None:
    if getattr(base, "flatten_observation", False):
        raise ValueError("ScaledObservation takes the Dict observation: build the env with flatten_observation=False "
                         "(the wrapper flattens it, scaled)")


def closed_form_action(env: Any) -> np.ndarray:
    """The observation's ``required_action`` now: (N,) for a single env, (B, N) for a vector env."""
    base = _base(env)
    action = required_action(base.sim.required_power_dbm_next, base.config)
    return action if hasattr(base, "num_envs") else action[0]


class ScaledObservation(gym.ObservationWrapper, RecordConstructorArgs):
    """The central observation, flat and scaled by :func:`scale_central` (see the module docstring)."""

    def __init__(self, env: gym.Env):
        RecordConstructorArgs.__init__(self)
        super().__init__(env)
        base = _base(env)
        _check_dict_observation(base)
        self._config, self._keys = base.config, central_keys(base.warden_feedback)
        self.observation_space = scaled_space(self._config, base.warden_feedback)

    def observation(self, observation: Mapping[str, np.ndarray]) -> np.ndarray:
        return _flatten(scale_central(observation, self._config), self._keys, ())


class ScaledVectorObservation(VectorObservationWrapper, RecordConstructorArgs):
    """:class:`ScaledObservation` for the vector env: (B, D)."""

    def __init__(self, env: Any):
        RecordConstructorArgs.__init__(self)
        super().__init__(env)
        base = _base(env)
        _check_dict_observation(base)
        self._config, self._keys = base.config, central_keys(base.warden_feedback)
        self.single_observation_space = scaled_space(self._config, base.warden_feedback)
        self.observation_space = batch_space(self.single_observation_space, base.num_envs)

    def observations(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        return _flatten(scale_central(observations, self._config), self._keys, (self.num_envs,))


def _gate(env: Any, keep: np.ndarray) -> np.ndarray:
    return np.where(keep, closed_form_action(env), -1.0).astype(_F32)


def _gate_space(n: int, discrete: bool) -> spaces.Space:
    return spaces.MultiBinary(n) if discrete else spaces.Box(-1.0, 1.0, (n,), _F32)


def _keep(action: Any, shape: tuple[int, ...], discrete: bool) -> np.ndarray:
    a = np.asarray(action)
    if a.shape != shape:
        raise ValueError(f"gate action must have shape {shape}, got shape {a.shape}")
    if discrete:
        if not np.isin(a, (0, 1)).all():
            raise ValueError(f"gate action must hold 0 (silent) or 1 (keep), got values {np.unique(a)[:5].tolist()}")
        return a.astype(bool)
    if a.dtype.kind not in "iuf" or not np.isfinite(a).all():
        raise ValueError(f"gate action must be finite real numbers (kept where > 0), got {a.dtype}")
    return a > 0


class GateAction(gym.ActionWrapper, RecordConstructorArgs):
    """Per node: keep its closed-form power tau_n(C) or stay silent (see the module docstring)."""

    def __init__(self, env: gym.Env, discrete: bool = True):
        RecordConstructorArgs.__init__(self, discrete=discrete)
        super().__init__(env)
        self._n = _base(env).config.ground.num_nodes
        self._discrete = bool(discrete)
        self.action_space = _gate_space(self._n, self._discrete)

    def action(self, action: Any) -> np.ndarray:
        return _gate(self, _keep(action, (self._n,), self._discrete))


class GateVectorAction(VectorActionWrapper, RecordConstructorArgs):
    """:class:`GateAction` for the vector env: actions (B, N)."""

    def __init__(self, env: Any, discrete: bool = True):
        RecordConstructorArgs.__init__(self, discrete=discrete)
        super().__init__(env)
        base = _base(env)
        self._n, self._discrete = base.config.ground.num_nodes, bool(discrete)
        self.single_action_space = _gate_space(self._n, self._discrete)
        self.action_space = batch_space(self.single_action_space, base.num_envs)

    def actions(self, actions: Any) -> np.ndarray:
        return _gate(self, _keep(actions, (self.num_envs, self._n), self._discrete))


def _residual(env: Any, action: Any, shape: tuple[int, ...], scale: float) -> np.ndarray:
    from .actions import check_actions

    a = check_actions(action, shape, name="residual action")  # clipped to [-1, 1]
    return np.clip(closed_form_action(env) + scale * a, -1.0, 1.0).astype(_F32)


class ResidualAction(gym.ActionWrapper, RecordConstructorArgs):
    """An offset on the closed form: the env gets ``clip(required_action + scale * a, -1, 1)``.
    ``scale`` in action units (default 1.0: a = -1 lowers the power by 2.5 decades with the
    default 5-decade action scale)."""

    def __init__(self, env: gym.Env, scale: float = 1.0):
        RecordConstructorArgs.__init__(self, scale=scale)
        super().__init__(env)
        self.scale = check_real("scale", scale, minimum=0.0, min_inclusive=False, maximum=2.0)
        self._n = _base(env).config.ground.num_nodes
        self.action_space = spaces.Box(-1.0, 1.0, (self._n,), _F32)

    def action(self, action: Any) -> np.ndarray:
        return _residual(self, action, (self._n,), self.scale)


class ResidualVectorAction(VectorActionWrapper, RecordConstructorArgs):
    """:class:`ResidualAction` for the vector env: actions (B, N)."""

    def __init__(self, env: Any, scale: float = 1.0):
        RecordConstructorArgs.__init__(self, scale=scale)
        super().__init__(env)
        base = _base(env)
        self.scale = check_real("scale", scale, minimum=0.0, min_inclusive=False, maximum=2.0)
        self._n = base.config.ground.num_nodes
        self.single_action_space = spaces.Box(-1.0, 1.0, (self._n,), _F32)
        self.action_space = batch_space(self.single_action_space, base.num_envs)

    def actions(self, actions: Any) -> np.ndarray:
        return _residual(self, actions, (self.num_envs, self._n), self.scale)


__all__ = ["GateAction", "GateVectorAction", "ResidualAction", "ResidualVectorAction", "ScaledObservation",
           "ScaledVectorObservation", "closed_form_action", "scale_central", "scaled_flat", "scaled_space", "scaling"]
