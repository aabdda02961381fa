"""P2 of the paper with out-links: each node's own smallest power, in closed form."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .base import Controller


class PerNodePower(Controller):
    """Per-node power ``P_n = tau_n(C)`` (docs/model.md section 6).

    With out-links a node's links depend on its own power only, and the
    paper's objective (max over UAVs of the received power) never decreases
    in any P_n, so the componentwise smallest powers that satisfy every node
    are optimal whatever the UAV positions. A node that needs more than Pmax
    is capped at Pmax (``last_status = "over_pmax"``); otherwise
    ``"detected_at_forecast"`` says the forecast UAVs would detect even this
    optimum (P2 is infeasible), and ``"ok"`` that it is feasible.
    """

    name = "per_node"

    def powers(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        need = self.required_power_w(obs)
        power = np.minimum(need, self.max_power_w)
        self.report(obs, power, over_pmax=(need > self.max_power_w).any())
        return power
