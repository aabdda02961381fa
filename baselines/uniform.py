"""P2' of the paper: one transmit power for every node, in closed form."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .base import Controller


class UniformPower(Controller):
    """The paper's uniform power: ``P = max_n tau_n(C)``, the smallest common power
    that gives every node C out-links (docs/model.md section 6), capped at Pmax.

    The UAV forecast does not change P (it cannot lower it); it decides only
    feasibility, reported in ``last_status``: ``"over_pmax"`` when some node
    needs more than Pmax (P is then Pmax and that node stays short of C links),
    else ``"detected_at_forecast"`` when the forecast UAVs would detect P,
    else ``"ok"``. The power is sent in every case: P2' has no better answer.
    """

    name = "uniform"

    def powers(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        need = float(self.required_power_w(obs).max())
        power = np.full(self.config.ground.num_nodes, min(need, self.max_power_w))
        self.report(obs, power, over_pmax=need > self.max_power_w)
        return power
