"""Covertness first: the most satisfied nodes that the forecast UAVs cannot detect."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from covert_env.validation import check_nonnegative

from .base import OK, OVER_PMAX, Controller, ForecastMargin
from .milp import DEFAULT_NODE_LIMIT, check_limits, solve

#: status when some nodes are silenced to stay below P_det at the forecast
REDUCED = "reduced"
#: relative slack below P_det: an action in float32 can round a power up by about 4e-7
ROUNDING_SLACK = 1e-5


def most_satisfied(load: np.ndarray, limit: float | np.ndarray, network_limit: float, cost: np.ndarray, *,
                   node_limit: int | None, deadline: float | None, milp: bool = True) -> tuple[np.ndarray, bool]:
    """covert_first's knapsack: the most items (K,) to switch on so that no UAV's load (L, K) passes
    ``limit`` (per UAV, scalar or (L,)) and the sum over the UAVs stays within ``network_limit``;
    ``cost`` (K,) is each item's objective, minimised: -1 plus a tie-break among sets of one size
    (any feasible set's tie-breaks sum below 0.5). A mask (K,) and whether it is proven optimal.
    The MILP (HiGHS, ``node_limit`` nodes) unless ``milp=False`` or it finds nothing in time:
    then greedy, the item of least worst-case load first."""
    L, K = load.shape
    limit = np.broadcast_to(np.asarray(limit, float), (L,))
    total = load.sum(axis=1)
    if (total <= limit).all() and total.sum() <= network_limit:
        return np.ones(K, dtype=bool), True
    if milp:
        rows = [(dict(enumerate(load[l])), -np.inf, limit[l]) for l in range(L)]
        if np.isfinite(network_limit):
            rows.append((dict(enumerate(load.sum(axis=0))), -np.inf, network_limit))
        sol = solve(cost, rows, np.zeros(K), np.ones(K), np.ones(K, dtype=bool), mip_rel_gap=0.1 / K,
                    node_limit=node_limit, deadline=deadline)
        if sol.x is not None:
            return sol.x > 0.5, sol.optimal
    on, total = np.zeros(K, dtype=bool), np.zeros(L)
    for k in np.argsort(load.max(axis=0), kind="stable"):
        if (total + load[:, k] <= limit).all() and (total + load[:, k]).sum() <= network_limit:
            total += load[:, k]
            on[k] = True
    return on, False


class CovertFirst(Controller):
    """Maximise the number of nodes with C out-links subject to no detection at
    the forecast UAV positions, with a safety margin (docs/model.md section 6).

    With out-links a node is satisfied exactly when it sends at least
    tau_n(C), so each node either sends tau_n(C) or is silent (s_n binary);
    the MILP is: max sum_n s_n subject to, for every UAV l,
    ``sum_n g_ln tau_n s_n <= R_max * 10^(-margin_db/10)`` (aggregate and
    radiometer detectors; per node under ``detector="per_node"``); among sets
    of the same size, the least worst-case power summed over the UAVs. R_max
    is :attr:`uav_limit_w`: P_det, or under the radiometer the largest R with
    p_l <= epsilon (P_det too under the default nominal noise). With
    ``covertness="network"`` (radiometer) one more row holds the network:
    ``sum_l sum_n g_ln tau_n s_n <= network_limit_w * 10^(-margin_db/10)``.

    The margin covers forecast error. Each UAV may be anywhere within a
    horizontal radius r of its forecast, and g_ln is the gain at the closest
    such point (conservative for the aggregate: each node's worst case is
    taken separately). The radius grows with the forecast's age, since errors
    grow with the horizon::

        r = margin_m + margin_rate_mps * age_steps * dt_s

    with age_steps = forecast_age * sensing_interval. Defaults: 10 m + 2.5 m/s
    (10 m at a sensing instant, 30 m after 8 s), about the error of the
    learned predictors at 80 steps; size them from a predictor's measured RMSE
    (``covert-uav eval-predictors``). Set both to 0 to trust the forecast
    exactly (right for the oracle).

    ``calibrated="NAME"`` sizes the radius from the predictor's calibrated error
    radius instead (:mod:`predictors.tracking.radii`): r is the radius, at
    ``coverage``, of the forecast step in use (age_steps + sensing delay + 1),
    looked up once at construction for this config's swarm motion and sensing
    noise; ``margin_m`` and ``margin_rate_mps`` are then unused. Beyond the
    table's last step the radius is extended linearly. The controller sees only
    the observation, so it must be told which predictor produced the forecast.
    ``radii`` (p,) m gives the table directly instead (e.g. calibrated on demand for a
    scenario the shipped table does not cover:
    ``predictors.evaluation.radius_cache.radius_for``).

    ``margin_scale`` multiplies the radius, whichever way it is sized: 0 trusts the
    forecast, 1 is the radius as sized; sweeping it traces the controller's frontier
    of detection against links (:mod:`covert_uav.frontier`).

    ``last_status``: ``"ok"`` when every node is satisfied, ``"reduced"``
    when some are silenced to stay covert, ``"over_pmax"`` when some node
    needs more than Pmax (it stays silent). ``last_silenced`` counts the
    nodes that could have been satisfied within Pmax but were silenced.
    """

    name = "covert_first"

    def __init__(
        self,
        config,
        margin_m: float = 10.0,
        margin_rate_mps: float = 2.5,
        margin_db: float = 0.0,
        time_limit_s: float | None = None,
        node_limit: int | None = DEFAULT_NODE_LIMIT,
        covertness: str = "per_uav",
        calibrated: str | None = None,
        coverage: float = 0.95,
        radii: np.ndarray | None = None,
        margin_scale: float = 1.0,
    ):
        super().__init__(config, covertness)
        self.margin = ForecastMargin(config, margin_m, margin_rate_mps, calibrated, coverage, radii, margin_scale)
        self.margin_m, self.margin_rate_mps = self.margin.margin_m, self.margin.margin_rate_mps
        self.margin_db = check_nonnegative("margin_db", margin_db, maximum=100.0, unit="dB")
        self.time_limit_s, self.node_limit = check_limits(time_limit_s, node_limit)
        self.last_silenced = 0
        self.last_optimal = True
        self.calibrated = calibrated
        self.coverage = coverage
        self.margin_scale = self.margin.margin_scale
        self.radius_table_m = self.margin.radius_table_m

    def margin_radius_m(self, obs: Mapping[str, np.ndarray]) -> float:
        """Horizontal uncertainty radius r (m) for this observation's forecast age."""
        return self.margin.radius_m(obs)

    def powers(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        need = self.required_power_w(obs)
        N = len(need)
        feasible = need <= self.max_power_w
        # allowed worst-case R_l / uav_limit_w, less a sliver for float32 actions rounding powers up
        limit = 10.0 ** (-self.margin_db / 10.0) * (1.0 - ROUNDING_SLACK)
        # and of sum_l R_l / uav_limit_w (inf unless covertness="network" under the radiometer)
        self._network_limit = limit * self.network_limit_w / self.uav_limit_w
        # per unit s_n: node n's worst-case contribution to R_l / uav_limit_w, (L, N)
        load = self.worst_case_gain(obs, self.margin_radius_m(obs)) * need[None, :] / self.uav_limit_w
        per_node = self.config.detection.detector == "per_node"
        if per_node:
            feasible &= (load <= limit).all(axis=0)
        load = np.where(feasible[None, :], load, 0.0)
        candidates = np.flatnonzero(feasible)
        if per_node:  # every candidate is within its limit on its own: no sum to hold
            on, self.last_optimal = candidates, True
        else:
            sub = load[:, candidates]  # a covert set loads every UAV by <= limit: the tie-break sums to < 0.5
            cost = -1.0 + 0.5 * sub.sum(axis=0) / (len(sub) * limit)
            chosen, self.last_optimal = most_satisfied(sub, limit, self._network_limit, cost, node_limit=self.node_limit,
                                                       deadline=self.deadline(self.time_limit_s))
            on = candidates[chosen]
        power = np.zeros(N)
        power[on] = need[on]
        self.last_silenced = int(np.count_nonzero(need <= self.max_power_w)) - len(on)
        if (need > self.max_power_w).any():
            self.last_status = OVER_PMAX
        elif self.last_silenced:
            self.last_status = REDUCED
        else:
            self.last_status = OK
        return power

    def __repr__(self) -> str:
        scale = "" if self.margin_scale == 1.0 else f", margin_scale={self.margin_scale}"
        if self.radius_table_m is not None:
            sized = f"calibrated={self.calibrated!r}, coverage={self.coverage}" if self.calibrated else "radii=..."
            return f"CovertFirst({sized}{scale}, margin_db={self.margin_db}, covertness={self.covertness!r})"
        return (
            f"CovertFirst(margin_m={self.margin_m}, margin_rate_mps={self.margin_rate_mps}{scale}, "
            f"margin_db={self.margin_db}, covertness={self.covertness!r})"
        )
