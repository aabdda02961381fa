"""The two trivial bounds: everyone at Pmax (best links, loudest) and silence."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .base import DETECTED_AT_FORECAST, OK, Controller


class FullPower(Controller):
    """Every node at Pmax: the most links any controller can get, and the most
    power at the UAVs. ``last_status`` says whether the forecast UAVs would detect it."""

    name = "full_power"

    def powers(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        power = np.full(self.config.ground.num_nodes, self.max_power_w)
        self.last_status = DETECTED_AT_FORECAST if self.forecast_detected(obs, power) else OK
        return power


class Silence(Controller):
    """Every node silent: never detected, never connected."""

    name = "silence"

    def powers(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        self.last_status = OK
        return np.zeros(self.config.ground.num_nodes)
