"""The covert-connectivity MILP: a single-commodity flow over the links a plan keeps
(docs/model.md section 6), solved with HiGHS through :mod:`baselines.milp`.

Variables, for the candidate pairs p = (i, j) of :meth:`LinkProblem.pairs`:

* power levels (binary): node n's candidate partners sorted by threshold
  a_n1 <= a_n2 <= ...; z_nk = "n sends at least a_nk", z_n1 >= z_n2 >= ...,
  so its power is exactly ``x_n = sum_k (a_nk - a_n,k-1) z_nk``;
* y_p in [0, 1]: the link is kept, ``y_p <= z`` at both ends' levels for p;
* flows f on both arcs of each pair, ``f_ij + f_ji <= (N - 1) y_p``, a supply
  s_n and a demand u_n per node: ``inflow - outflow + s_n = u_n``.

Covertness: ``sum_n load_ln x_n <= limit`` for every UAV l (and the network
row); under ``detector="per_node"`` the levels above a node's cap do not exist.

The objectives (maximised; then the least total power ``sum_n x_n``, weighted
so that all of it is worth less than one unit of the objective):

* ``largest_component``: one root, binary r_n with ``sum r = 1``, supply
  ``s_n <= N r_n``; value ``sum u`` (u_n in [0, 1]: for integral z and r the
  flow reaches exactly the root's component). Symmetry: the root is the
  component's smallest index (``u_n <= sum_{m <= n} r_m``).
* ``sink_reach``: supply only at the sinks, which count themselves (u = 1).
* ``connected_pairs``: every node is in one class (binary c_nr, r <= n: n
  belongs to the class rooted at r, the class's smallest index); a kept link
  joins nodes of one class; supply ``s_r <= N c_rr``, demand 1 everywhere;
  value ``sum_r sum_k k q_rk`` with binary ``q_r1 >= q_r2 >= ...`` and
  ``sum_k q_rk <= |class r| - 1``, which is C(|class r|, 2).
* ``two_way_links`` (the two_way end): binary u_n with ``C u_n <= sum_{p ni n} y_p``;
  no flow.
* ``out_links`` (the covert_first end): one level per node, tau_n(C); value the
  number of nodes at it; no links, no flow.

The lexicographic plan (``then="links"``): each node's chain also holds a level at
tau_n(C) (where it fits the cap), the objective's value becomes a row (at least a given
value, the connectivity optimum), and the objective is the number of nodes at their
tau_n(C) level, then the least total power: among the plans of that connectivity, the
most nodes with C out-links.
"""

from __future__ import annotations

import numpy as np

from .connectivity import LinkProblem
from .milp import Rows, Solution, solve

#: share of one unit of the objective that the whole power tie-break may be worth
TIE_BREAK_WEIGHT = 0.5


def solve_milp(problem: LinkProblem, objective: str, *, at_least: int | None = None, then: str = "power",
               node_limit: int | None, deadline: float | None, exact_tie_break: bool = False
               ) -> tuple[np.ndarray | None, bool]:
    """The MILP's plan (powers (N,) W, or None when there is none within the limits) and
    whether the answer is proven: the plan is optimal, or (with ``at_least``, a value
    every returned plan must reach, e.g. one more than a known plan's) no such plan exists.
    The objective's value is solved to optimality; the power tie-break only to within the
    gap that proves it, unless ``exact_tie_break`` (a relative gap of 1e-9: slower).
    ``then="links"`` (with ``at_least``): the plan of at least that value with the most
    nodes at C out-links, then the least power (the lexicographic plan)."""
    if then == "links" and (at_least is None or objective == "out_links"):
        raise ValueError(f"then='links' needs at_least and a connectivity objective, got {at_least=}, {objective=}")
    model = _Model(problem, objective, c_levels=then == "links")
    if at_least is not None:
        cols = np.array(sorted(model.value_cost))
        weights = np.array([model.value_cost[c] for c in cols])
        model.rows(np.zeros(len(cols)), cols, weights, float(at_least), np.inf, 1)
    if then == "links":  # the value is a row now: count the nodes at tau_n(C)
        model.value_cost = {int(v): 1.0 for v in model.z[model.c_level]}
    # the objective is an integer plus a tie-break worth less than TIE_BREAK_WEIGHT: a gap
    # below (1 - TIE_BREAK_WEIGHT) of one unit proves the integer part optimal
    top = len(model.c_level) if then == "links" else problem.bound(objective)
    gap = 1e-9 if exact_tie_break else (1.0 - TIE_BREAK_WEIGHT) * 0.8 / max(top, 1)
    sol = model.solve(node_limit=node_limit, deadline=deadline, mip_rel_gap=gap)
    if sol.x is None:
        return None, sol.infeasible
    return model.powers(sol.x), sol.optimal


class _Model:
    """Variables are numbered as they are added; rows collect as triplets."""

    def __init__(self, problem: LinkProblem, objective: str, c_levels: bool = False):
        self.p = problem
        self.c_levels = c_levels
        self.objective = objective
        self.n = 0
        self.lower: list[np.ndarray] = []
        self.upper: list[np.ndarray] = []
        self.integer: list[np.ndarray] = []
        self.blocks: list[Rows] = []
        self.value_cost: dict[int, float] = {}  # variable -> objective weight (maximised)
        self._levels()
        if objective == "out_links":
            self.value_cost.update({int(v): 1.0 for v in self.z})
        else:
            self._links()
            getattr(self, "_" + objective)()

    # --- variables and rows ------------------------------------------------------------------
    def add(self, count: int, lo: float | np.ndarray = 0.0, hi: float | np.ndarray = 1.0, integer: bool = False) -> np.ndarray:
        idx = np.arange(self.n, self.n + count)
        self.n += count
        self.lower.append(np.broadcast_to(np.asarray(lo, float), (count,)))
        self.upper.append(np.broadcast_to(np.asarray(hi, float), (count,)))
        self.integer.append(np.full(count, integer))
        return idx

    def rows(self, row: np.ndarray, col: np.ndarray, val: np.ndarray, lo: float | np.ndarray,
             hi: float | np.ndarray, count: int) -> None:
        self.blocks.append(Rows(np.asarray(row, int), np.asarray(col, int), np.asarray(val, float),
                                np.broadcast_to(np.asarray(lo, float), (count,)).copy(),
                                np.broadcast_to(np.asarray(hi, float), (count,)).copy()))

    def difference_rows(self, a: np.ndarray, b: np.ndarray, hi: float = 0.0) -> None:
        """``x_a - x_b <= hi`` for each pair of indices."""
        m = len(a)
        self.rows(np.repeat(np.arange(m), 2), np.stack([a, b], 1).ravel(), np.tile([1.0, -1.0], m), -np.inf, hi, m)

    # --- power levels and covertness --------------------------------------------------------
    def _levels(self) -> None:
        p = self.p
        N = p.num_nodes
        tau = p.c_link_power()
        fits = np.flatnonzero(tau <= p.cap)
        if self.objective == "out_links":  # one level per node: tau_n(C), where it fits
            self.pi = self.pj = np.zeros(0, dtype=int)
            ends, values = fits, tau[fits]
        else:
            self.pi, self.pj = p.pairs()
            extra = fits if self.c_levels else np.zeros(0, dtype=int)
            ends = np.concatenate([self.pi, self.pj, extra])
            values = np.concatenate([p.thr[self.pi, self.pj], p.thr[self.pj, self.pi], tau[extra]])
        order = np.lexsort((values, ends))
        owner, values = ends[order], values[order]
        position = np.empty(len(order), dtype=int)  # each entry's level index
        position[order] = np.arange(len(order))
        K = len(self.pi)
        self.end_level = position[:2 * K]  # the level of each pair end (i ends, then j ends)
        self.c_level = position[2 * K:]  # the level at tau_n(C) of each node where it fits (if any)
        first = np.ones(len(owner), dtype=bool)
        first[1:] = owner[1:] != owner[:-1]
        self.increment = np.where(first, values, np.diff(values, prepend=0.0))
        self.owner, self.level_value = owner, values
        self.z = self.add(len(owner), integer=True)
        chain = np.flatnonzero(~first)
        self.difference_rows(self.z[chain], self.z[chain - 1])  # z_nk <= z_n,k-1
        self.scale = max(float(np.bincount(owner, weights=self.increment, minlength=N).sum()), 1e-300)
        if p.aggregate and len(owner):
            coeff = p.load[:, owner] * self.increment[None, :]  # (L, Z)
            L = len(coeff)
            self.rows(np.repeat(np.arange(L), len(owner)), np.tile(self.z, L), coeff.ravel(), -np.inf, p.limit, L)
            if np.isfinite(p.network_limit):
                self.rows(np.zeros(len(owner)), self.z, coeff.sum(axis=0), -np.inf, p.network_limit, 1)

    def _links(self) -> None:
        """y per pair, below both ends' levels."""
        K = len(self.pi)
        self.y = self.add(K)
        self.difference_rows(np.concatenate([self.y, self.y]), self.z[self.end_level])

    def _flow(self, supply_hi: np.ndarray, demand: np.ndarray | None) -> np.ndarray:
        """Arc flows with capacity (N - 1) y_p; per node ``in - out + s_n - u_n = 0`` with
        ``s_n`` in [0, supply_hi_n] and u_n (the demand variables, or the constant 1 when
        ``demand`` is None). Returns the supply variables."""
        N, K = self.p.num_nodes, len(self.pi)
        f = self.add(2 * K, hi=N - 1.0)  # i -> j, then j -> i
        arc = np.arange(K)
        self.rows(np.repeat(arc, 3), np.stack([f[:K], f[K:], self.y], 1).ravel(),
                  np.tile([1.0, 1.0, -(N - 1.0)], K), -np.inf, 0.0, K)
        s = self.add(N, hi=supply_hi)
        head = np.concatenate([self.pj, self.pi])
        tail = np.concatenate([self.pi, self.pj])
        row = np.concatenate([head, tail, np.arange(N)])
        col = np.concatenate([f, f, s])
        val = np.concatenate([np.ones(2 * K), -np.ones(2 * K), np.ones(N)])
        if demand is None:
            self.rows(row, col, val, 1.0, 1.0, N)
        else:
            self.rows(np.r_[row, np.arange(N)], np.r_[col, demand], np.r_[val, -np.ones(N)], 0.0, 0.0, N)
        return s

    # --- objectives --------------------------------------------------------------------------
    def _largest_component(self) -> None:
        N = self.p.num_nodes
        u = self.add(N)
        r = self.add(N, integer=True)
        s = self._flow(np.full(N, float(N)), u)
        # s_n <= N r_n ; r_n <= u_n ; u_n <= sum_{m <= n} r_m ; sum r = 1
        self.rows(np.repeat(np.arange(N), 2), np.stack([s, r], 1).ravel(), np.tile([1.0, -float(N)], N), -np.inf, 0.0, N)
        self.difference_rows(r, u)
        tri_n, tri_m = np.tril_indices(N)
        self.rows(np.r_[np.arange(N), tri_n], np.r_[u, r[tri_m]], np.r_[np.ones(N), -np.ones(len(tri_n))],
                  -np.inf, 0.0, N)
        self.rows(np.zeros(N), r, np.ones(N), 1.0, 1.0, 1)
        self.value_cost.update({int(v): 1.0 for v in u})

    def _sink_reach(self) -> None:
        N = self.p.num_nodes
        sink = np.zeros(N, dtype=bool)
        sink[list(self.p.sinks)] = True
        u = self.add(N, lo=sink.astype(float))
        self._flow(np.where(sink, float(N), 0.0), u)
        self.value_cost.update({int(v): 1.0 for v in u})

    def _two_way_links(self) -> None:
        N, K, C = self.p.num_nodes, len(self.pi), self.p.required_links
        u = self.add(N, integer=True)
        row = np.concatenate([np.arange(N), self.pi, self.pj])
        col = np.concatenate([u, self.y, self.y])
        val = np.concatenate([np.full(N, float(C)), -np.ones(2 * K)])
        self.rows(row, col, val, -np.inf, 0.0, N)
        self.value_cost.update({int(v): 1.0 for v in u})

    def _connected_pairs(self) -> None:
        N, K = self.p.num_nodes, len(self.pi)
        node, root = np.tril_indices(N)  # class membership c[n, r] for r <= n
        c = self.add(len(node), integer=True)
        index = np.full((N, N), -1)
        index[node, root] = c
        diag = index[np.arange(N), np.arange(N)]
        self.rows(node, c, np.ones(len(node)), 1.0, 1.0, N)  # one class per node
        off = node != root
        self.difference_rows(c[off], diag[root[off]])  # c_nr <= c_rr
        # a kept link joins one class: |c_ir - c_jr| <= 1 - y_p for r <= i; c_jr <= 1 - y_p for i < r <= j
        pr, rr = [np.zeros(0, dtype=int)], [np.zeros(0, dtype=int)]  # (no pairs: no rows)
        for k in range(K):
            i, j = self.pi[k], self.pj[k]
            pr.append(np.full(j + 1, k))
            rr.append(np.arange(j + 1))
        pk, rk = np.concatenate(pr), np.concatenate(rr)
        i_of, j_of = self.pi[pk], self.pj[pk]
        both = rk <= i_of
        m = int(both.sum())
        for sign in (1.0, -1.0):
            self.rows(np.repeat(np.arange(m), 3),
                      np.stack([index[i_of[both], rk[both]], index[j_of[both], rk[both]], self.y[pk[both]]], 1).ravel(),
                      np.tile([sign, -sign, 1.0], m), -np.inf, 1.0, m)
        only = ~both
        m = int(only.sum())
        self.rows(np.repeat(np.arange(m), 2), np.stack([index[j_of[only], rk[only]], self.y[pk[only]]], 1).ravel(),
                  np.ones(2 * m), -np.inf, 1.0, m)
        s = self._flow(np.full(N, float(N)), None)
        self.rows(np.repeat(np.arange(N), 2), np.stack([s, diag], 1).ravel(), np.tile([1.0, -float(N)], N), -np.inf, 0.0, N)
        # q_rk, k = 1 .. N - 1 - r: class r has more than k members
        for r in range(N - 1):
            q = self.add(N - 1 - r, integer=True)
            self.difference_rows(q[1:], q[:-1])
            members = index[r + 1:, r]  # sum_k q_rk <= sum_{n > r} c_nr = |class r| - 1 (0 if r roots none)
            self.rows(np.zeros(len(q) + len(members)), np.r_[q, members],
                      np.r_[np.ones(len(q)), -np.ones(len(members))], -np.inf, 0.0, 1)
            self.value_cost.update({int(v): float(k + 1) for k, v in enumerate(q)})

    # --- solve -------------------------------------------------------------------------------
    def solve(self, *, node_limit: int | None, deadline: float | None, mip_rel_gap: float) -> Solution:
        cost = np.zeros(self.n)
        cost[self.z] = TIE_BREAK_WEIGHT * self.increment / self.scale
        for v, w in self.value_cost.items():
            cost[v] -= w
        rows = Rows.concatenate(self.blocks) if self.blocks else []
        return solve(cost, rows, np.concatenate(self.lower), np.concatenate(self.upper), np.concatenate(self.integer),
                     node_limit=node_limit, deadline=deadline, mip_rel_gap=mip_rel_gap)

    def powers(self, x: np.ndarray) -> np.ndarray:
        """The plan: each node at its highest level switched on (the exact threshold, not x)."""
        power = np.zeros(self.p.num_nodes)
        on = x[self.z] > 0.5
        np.maximum.at(power, self.owner[on], self.level_value[on])
        return power
