"""P2 with two-way links: a mixed-integer program over which links to keep."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from covert_env.validation import check_choice, check_integer

from .base import Controller
from .milp import DEFAULT_NODE_LIMIT, Rows, check_limits, solve

OBJECTIVES = ("max_received", "total_power")


class TwoWayPower(Controller):
    """Each node keeps at least C *two-way* links (i reaches j and j reaches i),
    which couples the nodes: a true MILP, solved with HiGHS (docs/model.md section 6).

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

    Solver limits (:mod:`baselines.milp`): ``node_limit`` branch-and-bound
    nodes (default: the same answer on any machine, at any load), and
    optionally ``time_limit_s``, a wall-clock budget for the whole
    :meth:`predict` call (the answer then depends on machine load).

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
        time_limit_s: float | None = None,
        max_partners: int | None = None,
        node_limit: int | None = DEFAULT_NODE_LIMIT,
        covertness: str = "per_uav",
    ):
        super().__init__(config, covertness)
        self.objective = check_choice("objective", objective, OBJECTIVES)
        C = config.ground.required_links
        self.max_partners = None if max_partners is None else check_integer(
            "max_partners (>= required_links)", max_partners, minimum=C, maximum=config.ground.num_nodes
        )
        self.time_limit_s, self.node_limit = check_limits(time_limit_s, node_limit)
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
        # z levels: each node's (end, pair) entries sorted by threshold, nodes in order
        order = np.lexsort((thr[ends, others], ends))  # by node, then threshold (stable)
        Z = 2 * K
        level_of = np.empty(Z, dtype=int)  # z variable of each (end, pair)
        level_of[order] = np.arange(Z)
        z_node = ends[order]  # owner of each z level
        levels = thr[z_node, others[order]] / pmax
        first_of_node = np.ones(Z, dtype=bool)
        first_of_node[1:] = z_node[1:] != z_node[:-1]
        increments = np.where(first_of_node, levels, np.diff(levels, prepend=0.0))
        nz = Z + K + 1  # z levels, then y per pair, then t
        y, t = Z, Z + K
        blocks = []
        # z_{n,k-1} >= z_{n,k} within a node
        chain = np.flatnonzero(~first_of_node)
        blocks.append(_rows(np.repeat(np.arange(len(chain)), 2), np.stack([chain - 1, chain], 1).ravel(),
                            np.tile([1.0, -1.0], len(chain)), 0.0, np.inf, len(chain)))
        # y_p <= each end's level
        e = np.arange(Z)
        blocks.append(_rows(np.repeat(e, 2), np.stack([y + pairs, level_of], 1).ravel(),
                            np.tile([1.0, -1.0], Z), -np.inf, 0.0, Z))
        lower = np.zeros(nz)
        upper = np.ones(nz)
        upper[t] = np.inf
        # sum of a node's links >= need_n, and its first need_n levels fixed to 1
        needy = np.flatnonzero(need > 0)
        member_rows, member_cols = [], []
        for r, n in enumerate(needy):
            members = np.flatnonzero((i_idx == n) | (j_idx == n))
            member_rows.append(np.full(len(members), r))
            member_cols.append(y + members)
            lower[np.flatnonzero(z_node == n)[: need[n]]] = 1.0
        cols = np.concatenate(member_cols) if member_cols else np.zeros(0, dtype=int)
        blocks.append(Rows(np.concatenate(member_rows) if member_rows else cols, cols, np.ones(len(cols)),
                           need[needy].astype(float), np.full(len(needy), np.inf)))
        cost = np.zeros(nz)
        if self.objective == "max_received":
            gain = self.air_gain(obs) * (pmax / self.detection_threshold_w)  # (L, N) per unit x
            coeff = gain[:, z_node] * increments[None, :]  # (L, Z) per z level
            L = len(gain)
            if self.config.detection.detector != "per_node":  # aggregate, radiometer: one row per UAV
                row = np.repeat(np.arange(L), Z + 1)
                col = np.tile(np.r_[np.arange(Z), t], L)
                val = np.concatenate([coeff, np.full((L, 1), -1.0)], axis=1).ravel()
                blocks.append(_rows(row, col, val, -np.inf, 0.0, L))
            else:  # one row per UAV and node: the node's levels
                r_z = np.arange(L)[:, None] * N + z_node[None, :]  # (L, Z); row l*N + n, every node has one
                r_t = np.arange(L)[:, None] * N + np.arange(N)[None, :]  # (L, N)
                row = np.concatenate([r_z.ravel(), r_t.ravel()])
                col = np.concatenate([np.tile(np.arange(Z), L), np.full(L * N, t)])
                val = np.concatenate([coeff.ravel(), np.full(L * N, -1.0)])
                key = np.lexsort((col, row))
                blocks.append(_rows(row[key], col[key], val[key], -np.inf, 0.0, L * N))
            cost[t] = 1.0
            cost[:Z] = 1e-4 * increments
        else:
            cost[:Z] = increments
        rows = Rows.concatenate(blocks)
        integer = np.zeros(nz, dtype=bool)
        integer[:Z] = True
        sol = solve(cost, rows, lower, upper, integer, node_limit=self.node_limit, deadline=self.deadline(self.time_limit_s))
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
            f"max_partners={self.max_partners}, node_limit={self.node_limit})"
        )


def _rows(row: np.ndarray, col: np.ndarray, val: np.ndarray, lo: float, hi: float, count: int) -> Rows:
    return Rows(row, col, val, np.full(count, lo), np.full(count, hi))
