"""P2 with two-way links: a mixed-integer program over which links to keep."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .base import Controller
from .milp import solve

OBJECTIVES = ("max_received", "total_power")


class TwoWayPower(Controller):
    """Each node keeps at least C *two-way* links (i reaches j and j reaches i),
    which couples the nodes: a true MILP, solved with HiGHS (DESIGN.md section 6).

    Variables (power levels, see :meth:`_solve`): for each node, binaries
    z_nk = "n reaches its k-th cheapest partner", so P_n is a linear function
    of them; a link y_ij in [0, 1] per pair both ends can reach within Pmax,
    y_ij <= both ends' levels; sum_j y_ij >= C for every node. ``objective``:

    * ``"max_received"`` (default, the paper's P2): minimise t, the largest
      ``R_l / P_det`` over the forecast UAV positions (the strongest single
      node's power under ``detector="per_node"``), with total power as a
      tie-break of weight 1e-4 per Pmax;
    * ``"total_power"``: minimise the sum of powers.

    The MILP picks the links; the powers are then the smallest that carry
    them (exact, not the solver's rounded x). A node with fewer than C
    possible partners within Pmax asks for all it has (``"over_pmax"``); an
    optimum above P_det is ``"detected_at_forecast"``. If HiGHS finds no
    solution within ``time_limit_s``, each node takes its C cheapest
    partners (a feasible, not optimal, link set; ``last_optimal = False``).

    ``max_partners`` (default None: exact) keeps only pairs that are among
    the ``max_partners`` cheapest of at least one end: a heuristic that is
    about three times faster at N = 25 and matched the exact optimum on 60
    sampled steps with max_partners = C + 3, but is not guaranteed.
    """

    name = "two_way"

    def __init__(
        self,
        config,
        objective: str = "max_received",
        time_limit_s: float = 1.0,
        max_partners: int | None = None,
        covertness: str = "per_uav",
    ):
        super().__init__(config, covertness)
        if objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {list(OBJECTIVES)}, got {objective!r}")
        if not (isinstance(time_limit_s, (int, float)) and np.isfinite(time_limit_s) and time_limit_s > 0):
            raise ValueError(f"time_limit_s must be a finite number > 0 s, got {time_limit_s!r}")
        if max_partners is not None and (
            isinstance(max_partners, bool) or not isinstance(max_partners, int) or max_partners < config.ground.required_links
        ):
            raise ValueError(
                f"max_partners must be None or an integer >= required_links={config.ground.required_links}, got {max_partners!r}"
            )
        self.objective = objective
        self.max_partners = max_partners
        self.time_limit_s = float(time_limit_s)
        self.last_optimal = True

    def powers(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        thr = self.link_thresholds_w(obs)
        N, pmax = len(thr), self.max_power_w
        pair_cost = np.maximum(thr, thr.T)  # a two-way link i-j needs both ends to reach
        allowed = pair_cost <= pmax
        if self.max_partners is not None:  # keep a pair only if it is among either end's cheapest
            rank = np.argsort(np.argsort(pair_cost, axis=1), axis=1)
            allowed &= (rank < self.max_partners) | (rank.T < self.max_partners)
        i_idx, j_idx = np.nonzero(np.triu(allowed, 1))
        degree = np.bincount(np.concatenate([i_idx, j_idx]), minlength=N)
        need = np.minimum(self.required_links, degree)
        chosen = self._solve(obs, thr, i_idx, j_idx, need)
        power = np.zeros(N)
        np.maximum.at(power, i_idx[chosen], thr[i_idx[chosen], j_idx[chosen]])
        np.maximum.at(power, j_idx[chosen], thr[j_idx[chosen], i_idx[chosen]])
        self.report(obs, power, over_pmax=(need < self.required_links).any())
        return power

    def _solve(self, obs, thr, i_idx, j_idx, need) -> np.ndarray:
        """Boolean mask over the candidate pairs: the links to keep.

        Power levels, not big-M: node n's partners sorted by threshold give
        binaries z_n1 >= z_n2 >= ... (z_nk: n reaches its k-th cheapest
        partner), so x_n = sum_k (a_nk - a_n,k-1) z_nk exactly; the first
        need_n levels are fixed to 1. A link's y_p in [0, 1] needs both ends'
        levels; with integral z an integral y exists, so y stays continuous.
        """
        N, K = len(thr), len(i_idx)
        pmax = self.max_power_w
        ends = np.concatenate([i_idx, j_idx])  # (2K,) the node at each end of each pair
        others = np.concatenate([j_idx, i_idx])
        pairs = np.concatenate([np.arange(K), np.arange(K)])
        level_of = np.empty(2 * K, dtype=int)  # z variable of each (end, pair)
        increments = np.empty(2 * K)
        rows = []
        z0 = 0
        for n in range(N):
            mine = np.flatnonzero(ends == n)
            mine = mine[np.argsort(thr[n, others[mine]], kind="stable")]
            levels = thr[n, others[mine]] / pmax
            level_of[mine] = z0 + np.arange(len(mine))
            increments[z0 : z0 + len(mine)] = np.diff(levels, prepend=0.0)
            for k in range(1, len(mine)):
                rows.append(({z0 + k - 1: 1.0, z0 + k: -1.0}, 0.0, np.inf))
            z0 += len(mine)
        Z = z0
        nz = Z + K + 1  # z levels, then y per pair, then t
        y, t = Z, Z + K
        for e in range(2 * K):
            rows.append(({y + pairs[e]: 1.0, level_of[e]: -1.0}, -np.inf, 0.0))
        lower = np.zeros(nz)
        upper = np.ones(nz)
        upper[t] = np.inf
        z_node = ends[np.argsort(level_of)]  # owner of each z level
        for n in range(N):
            if need[n] > 0:
                members = np.flatnonzero((i_idx == n) | (j_idx == n))
                rows.append(({y + k: 1.0 for k in members}, float(need[n]), np.inf))
                first = np.flatnonzero(z_node == n)[: need[n]]
                lower[first] = 1.0
        cost = np.zeros(nz)
        if self.objective == "max_received":
            gain = self.air_gain(obs) * (pmax / self.detection_threshold_w)  # (L, N) per unit x
            coeff = gain[:, z_node] * increments[None, :]  # (L, Z) per z level
            if self.config.detection.detector != "per_node":  # aggregate, radiometer
                for l in range(len(gain)):
                    rows.append(({**dict(enumerate(coeff[l])), t: -1.0}, -np.inf, 0.0))
            else:
                for l in range(len(gain)):
                    for n in range(N):
                        levels = np.flatnonzero(z_node == n)
                        rows.append(({**{k: coeff[l, k] for k in levels}, t: -1.0}, -np.inf, 0.0))
            cost[t] = 1.0
            cost[:Z] = 1e-4 * increments
        else:
            cost[:Z] = increments
        integer = np.zeros(nz, dtype=bool)
        integer[:Z] = True
        sol = solve(cost, rows, lower, upper, integer, self.time_limit_s)
        self.last_optimal = sol.optimal
        if sol.x is None:
            return self._fallback(thr, i_idx, j_idx, need)
        z = sol.x[:Z] > 0.5
        return z[level_of[:K]] & z[level_of[K:]]

    @staticmethod
    def _fallback(thr, i_idx, j_idx, need) -> np.ndarray:
        """Each node keeps its ``need`` cheapest two-way partners: always feasible."""
        pair_cost = np.maximum(thr[i_idx, j_idx], thr[j_idx, i_idx])
        chosen = np.zeros(len(i_idx), dtype=bool)
        for n in range(len(thr)):
            members = np.flatnonzero((i_idx == n) | (j_idx == n))
            chosen[members[np.argsort(pair_cost[members])[: need[n]]]] = True
        return chosen

    def __repr__(self) -> str:
        return (
            f"TwoWayPower(objective={self.objective!r}, time_limit_s={self.time_limit_s}, "
            f"max_partners={self.max_partners})"
        )
