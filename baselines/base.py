"""The controller interface: every way of setting transmit powers.

A controller maps the central unit's observation (the Dict observation of
``CovertComm-v0``, see :class:`covert_env.CovertCommEnv`) to an action, with
Stable-Baselines3's signature, so a trained SB3 policy and an optimiser run in
the same loop::

    action, _ = controller.predict(obs, deterministic=True)

Controllers work in watts internally and convert with
:func:`covert_env.power_to_action`. The UAV positions a controller plans
against are the observation's ``uav_forecast``: which predictor produced
them is the environment's ``predictor=`` option, so any controller runs with
any predictor (or the oracle).

A new controller is one file with a subclass implementing :meth:`powers`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, Mapping

import numpy as np

from covert_env.actions import power_to_action
from covert_env.config import ScenarioConfig
from covert_env.observation import central_space

#: relative headroom added to every planned link power, so that float32
#: observations and actions never round a needed power just below its threshold
LINK_HEADROOM = 1e-3


class Controller(ABC):
    """Sets all N transmit powers from the central unit's observation."""

    name: str = ""

    def __init__(self, config: ScenarioConfig):
        self.config = config
        self._space = central_space(config)

    def predict(
        self,
        observation: Mapping[str, np.ndarray],
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """SB3-style: (action (N,) float32 in [-1, 1], None)."""
        obs = self.check_observation(observation)
        power = np.asarray(self.powers(obs), dtype=float)
        return power_to_action(power, self.config).astype(np.float32), None

    @abstractmethod
    def powers(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Transmit powers (N,) W for the next step from a checked observation."""

    def check_observation(self, observation: Any) -> dict[str, np.ndarray]:
        """Reject anything that is not this scenario's Dict observation, naming the problem."""
        if not isinstance(observation, Mapping):
            raise ValueError(
                f"{type(self).__name__} expects the Dict observation of CovertComm-v0, got {type(observation).__name__}"
            )
        missing = [k for k in self._space.spaces if k not in observation]
        if missing:
            raise ValueError(f"observation is missing key(s) {missing}; expected keys {list(self._space.spaces)}")
        out = {}
        for key, space in self._space.spaces.items():
            value = np.asarray(observation[key])
            if value.shape != space.shape:
                raise ValueError(f"observation[{key!r}] must have shape {space.shape}, got {value.shape}")
            if not np.isfinite(value).all():
                raise ValueError(f"observation[{key!r}] must be finite, got non-finite values")
            out[key] = value.astype(float)
        return out

    # --- helpers shared by the optimisers ------------------------------------------------

    def link_thresholds_w(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """(N, N) W with headroom; unreachable or self entries are inf."""
        thr = 10.0 ** ((obs["link_threshold_dbm"] - 30.0) / 10.0) * (1.0 + LINK_HEADROOM)
        thr[obs["link_threshold_dbm"] >= 60.0] = np.inf
        np.fill_diagonal(thr, np.inf)
        return thr

    def required_power_w(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """tau_i(C) (N,) W with headroom."""
        return 10.0 ** ((obs["required_power_dbm"] - 30.0) / 10.0) * (1.0 + LINK_HEADROOM)

    def air_gain(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """(L, N) linear gains from each node to each forecast UAV position."""
        return 10.0 ** (obs["uav_gain_db"] / 10.0)

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
