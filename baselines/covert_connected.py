"""Covert connectivity: the two-way links to keep so that the network holds together
while no forecast UAV can detect it."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from covert_env.config import MAX_NODES
from covert_env.validation import check_bool, check_choice, check_integer, check_nonnegative

from .base import OK, OVER_PMAX, Controller, ForecastMargin
from .connectivity import GREEDY_OBJECTIVES, OBJECTIVES, LinkProblem, greedy
from .covert_first import REDUCED, ROUNDING_SLACK, most_satisfied
from .milp import DEFAULT_NODE_LIMIT, check_limits

SOLVERS = ("milp", "greedy")
#: what is maximised after the connectivity objective: the nodes at C out-links, then the least
#: power (``"links"``), or the least power alone (``"power"``: a spanning forest, little more)
THEN = ("links", "power")


class CovertConnected(Controller):
    """Choose the two-way links to keep, and so every node's power, to maximise the
    network's connectivity subject to no detection at the forecast UAV positions with a
    safety margin (docs/model.md section 6); then, with the covertness budget that remains,
    the most nodes at their C-link power tau_n(C) (covert_first's objective); then the least
    total power (``then="links"``, the default). ``then="power"``: the least total power
    right after the connectivity objective (a spanning forest at its links' thresholds).

    ``objective``:

    * ``"largest_component"`` (default): the node count of the largest component;
    * ``"connected_pairs"``: the node pairs joined over two-way links;
    * ``"sink_reach"``: the nodes in a component with one of the config's
      ``sink_nodes`` (a command post; at least one must be named);
    * ``"two_way_links"``: the nodes with at least C two-way links, with no
      connectivity asked (the two_way end: with the covertness rows slack this is
      :class:`baselines.two_way.TwoWayPower`'s ``objective="total_power"`` problem);
    * ``"out_links"``: the nodes with at least C out-links (the covert_first end:
      :class:`baselines.covert_first.CovertFirst`'s problem, with total power as
      its tie-break).

    Covertness is covert_first's, with the same margins: every UAV may be anywhere
    within a horizontal radius r of its forecast (``margin_m``, ``margin_rate_mps``, or
    ``calibrated="PREDICTOR"`` with ``coverage`` or a ``radii`` table, all times
    ``margin_scale``; :class:`baselines.base.ForecastMargin`),
    the gains are the worst case over that disc, and the received power is held at
    ``uav_limit_w * 10^(-margin_db/10)`` (and the network row under
    ``covertness="network"``). The plan is checked at the forecast before it is returned.

    ``solver="milp"`` (default): the greedy heuristic first; when it does not reach the
    upper bound (the value of every individually covert link at once), the flow MILP of
    :mod:`baselines.connectivity_milp` searches for a strictly better plan (HiGHS,
    ``node_limit`` branch-and-bound nodes: the same answer at any load; optionally a
    wall-clock ``time_limit_s``), on networks of at most ``milp_up_to_n`` nodes (beyond,
    the MILP's root alone can take minutes: the heuristic's plan stands). The objective's
    value is then exact; the power tie-break is the heuristic's, or the MILP's within the
    gap that proves the value, unless ``exact_tie_break=True`` (always the MILP, solved to
    a relative gap of 1e-9: slow, for checks). ``solver="greedy"``: the heuristic alone
    (:func:`baselines.connectivity.greedy`, growing ``greedy_roots`` trees for the largest
    component), for the first three objectives.

    The C-link stage (:meth:`with_c_links`) keeps each connectivity plan's powers as lower
    bounds and raises the most nodes to tau_n(C) that the remaining budget allows
    (:func:`baselines.covert_first.most_satisfied`, a MILP within ``node_limit``; greedy under
    ``solver="greedy"``): links are only added, so the connectivity value never falls. It runs
    from each connectivity plan of the best value and from silence (which is covert_first's
    plan), and the best plan in the order (connectivity, nodes at C links, -power) is returned:
    when covert_first's plan is as connected as the best found, it is the answer (or one as
    good). Among all plans of the best connectivity the most C-link nodes may need other links
    than the least-power ones: ``exact_tie_break=True`` solves that lexicographic MILP exactly
    (:func:`baselines.connectivity_milp.solve_milp`, ``then="links"``), for checks.

    After each call: ``last_value`` (the plan's objective value, an integer),
    ``last_bound`` (the upper bound), ``last_optimal`` (the value is proven optimal: it
    meets the bound or the MILP closed its gap), ``last_c_links`` (the nodes at C out-links),
    and ``last_status``: ``"ok"`` when the
    whole network is joined (every node, pair or node reaching a sink), ``"over_pmax"``
    when even at Pmax without UAVs it could not be, else ``"reduced"``.
    """

    name = "covert_connected"

    def __init__(
        self,
        config,
        objective: str = "largest_component",
        solver: str = "milp",
        margin_m: float = 10.0,
        margin_rate_mps: float = 2.5,
        margin_db: float = 0.0,
        calibrated: str | None = None,
        coverage: float = 0.95,
        radii: np.ndarray | None = None,
        margin_scale: float = 1.0,
        node_limit: int | None = DEFAULT_NODE_LIMIT,
        time_limit_s: float | None = None,
        greedy_roots: int = 16,
        milp_up_to_n: int = 30,
        exact_tie_break: bool = False,
        covertness: str = "per_uav",
        then: str = "links",
    ):
        super().__init__(config, covertness)
        self.objective = check_choice("objective", objective, OBJECTIVES)
        self.then = check_choice("then", then, THEN)
        self.solver = check_choice("solver", solver, SOLVERS)
        if self.solver == "greedy" and self.objective not in GREEDY_OBJECTIVES:
            raise ValueError(f"solver='greedy' solves objective in {list(GREEDY_OBJECTIVES)}, got objective={objective!r}")
        if self.objective == "sink_reach" and not config.ground.sink_nodes:
            raise ValueError("objective='sink_reach' needs the config's sink_nodes (e.g. sink_nodes=(0,)), got none")
        self.margin = ForecastMargin(config, margin_m, margin_rate_mps, calibrated, coverage, radii, margin_scale)
        self.margin_db = check_nonnegative("margin_db", margin_db, maximum=100.0, unit="dB")
        self.time_limit_s, self.node_limit = check_limits(time_limit_s, node_limit)
        self.greedy_roots = check_integer("greedy_roots", greedy_roots, minimum=1, maximum=10**6)
        self.milp_up_to_n = check_integer("milp_up_to_n", milp_up_to_n, minimum=2, maximum=MAX_NODES)
        self.exact_tie_break = check_bool("exact_tie_break", exact_tie_break)
        if self.exact_tie_break and self.solver != "milp":
            raise ValueError("exact_tie_break=True needs solver='milp' (the heuristic does not minimise power)")
        self.last_value = 0
        self.last_bound = 0
        self.last_optimal = True
        self.last_c_links = 0
        self.last_solver = ""  # which plan was returned: "greedy", "milp", "lexicographic", "covert_first" or "silence"

    def problem(self, obs: Mapping[str, np.ndarray]) -> LinkProblem:
        """This step's :class:`LinkProblem` from a checked observation."""
        limit = 10.0 ** (-self.margin_db / 10.0) * (1.0 - ROUNDING_SLACK)
        load = self.worst_case_gain(obs, self.margin.radius_m(obs)) / self.uav_limit_w
        N = len(load[0])
        cap = np.full(N, self.max_power_w)
        aggregate = self.config.detection.detector != "per_node"
        if not aggregate:
            cap = np.minimum(cap, limit / load.max(axis=0))
        return LinkProblem(thr=self.link_thresholds_w(obs), load=load, limit=limit,
                           network_limit=limit * self.network_limit_w / self.uav_limit_w, cap=cap,
                           aggregate=aggregate, sinks=tuple(self.config.ground.sink_nodes),
                           required_links=self.required_links)

    def powers(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        problem = self.problem(obs)
        objective = self.objective
        deadline = self.deadline(self.time_limit_s)
        bound = problem.bound(objective)
        silence = np.zeros(problem.num_nodes)
        plans: list[tuple[np.ndarray, str]] = [(silence, "silence")]
        at_least = None
        if objective in GREEDY_OBJECTIVES:
            plan = greedy(problem, objective, self.greedy_roots)
            plans.append((plan, "greedy"))
            at_least = problem.value(plan, objective) + (0 if self.exact_tie_break else 1)
        proven = at_least is not None and at_least > bound
        use_milp = self.solver == "milp" and (problem.num_nodes <= self.milp_up_to_n or len(plans) == 1)
        if use_milp and not proven:
            from .connectivity_milp import solve_milp

            power, proven = solve_milp(problem, objective, at_least=at_least, node_limit=self.node_limit,
                                       deadline=deadline, exact_tie_break=self.exact_tie_break)
            if power is not None:
                plans.append((power, "milp"))
        plans = [(power, solver) for power, solver in plans if problem.covert(power)]  # a rounding past a limit
        value = max(problem.value(power, objective) for power, _ in plans)
        links = self.then == "links" and objective != "out_links"  # (out_links: the C links are the objective)
        if links:
            tied = [(pw, s) for pw, s in plans if s != "silence" and problem.value(pw, objective) == value]
            plans = [(silence, "silence"), *self.with_c_links(problem, tied, value, deadline,
                                                              exact=use_milp and self.exact_tie_break)]
        keys = [(problem.value(power, objective), problem.value(power, "out_links") if links else 0,
                 -float(power.sum())) for power, _ in plans]
        k = max(range(len(plans)), key=keys.__getitem__)  # the first of equal keys
        best, self.last_solver = plans[k]
        self.last_value, self.last_bound, self.last_c_links = keys[k][0], bound, problem.value(best, "out_links")
        self.last_optimal = bool(proven or self.last_value >= bound)
        if self.last_value >= problem.best_value(objective):
            self.last_status = OK
        elif self._reachable(problem) < problem.best_value(objective):
            self.last_status = OVER_PMAX
        else:
            self.last_status = REDUCED
        return best

    def with_c_links(self, problem: LinkProblem, plans: list[tuple[np.ndarray, str]], value: int,
                     deadline: float | None, exact: bool = False) -> list[tuple[np.ndarray, str]]:
        """The C-link stage: silence raised (covert_first's plan) and, unless that plan already
        reaches the connectivity ``value`` (then it is first in the order but for power), each
        plan raised; with ``exact``, also the lexicographic MILP's plan of at least ``value``."""
        tau = problem.c_link_power()
        first, most = self._raise(problem, np.zeros(problem.num_nodes), tau, deadline, None)
        out = [(first, "covert_first")]
        if problem.value(first, self.objective) < value:
            out += [(self._raise(problem, base, tau, deadline, most)[0], solver) for base, solver in plans]
        if exact:
            from .connectivity_milp import solve_milp

            power, _ = solve_milp(problem, self.objective, at_least=value, then="links", node_limit=self.node_limit,
                                  deadline=deadline, exact_tie_break=True)
            if power is not None:
                out.append((power, "lexicographic"))
        return [(power, solver) for power, solver in out if problem.covert(power)]

    def _raise(self, problem: LinkProblem, base: np.ndarray, tau: np.ndarray, deadline: float | None,
               most: int | None) -> tuple[np.ndarray, int | None]:
        """``base`` with the most nodes raised to tau_n(C) that the budget left by ``base`` allows,
        then the least added power, and the plan's C-link count when it is proven the most
        (``most``: a known upper bound on the count). Greedy first; the MILP only when
        ``solver="milp"`` and the greedy falls short of a bound (each UAV's and the network's
        budget filled with the cheapest raises, and ``most``)."""
        up = np.flatnonzero((tau > base) & (tau <= problem.cap))
        proven = True
        if problem.aggregate and len(up):
            used = problem.load @ base
            step = tau[up] - base[up]
            load = problem.load[:, up] * step
            budget = (load, np.maximum(problem.limit - used, 0.0), max(problem.network_limit - used.sum(), 0.0),
                      -1.0 + 0.49 * step / step.sum())  # one more node, then the least added power
            chosen, proven = most_satisfied(*budget, node_limit=None, deadline=None, milp=False)
            cheapest = np.sort(load, axis=1).cumsum(axis=1) <= budget[1][:, None]
            bound = min(int(cheapest.sum(axis=1).min()),
                        int((np.sort(load.sum(axis=0)).cumsum() <= budget[2]).sum()))
            bound = bound if most is None else min(bound, most - int(np.count_nonzero((base >= tau) & (tau <= problem.cap))))
            if chosen.sum() < bound and self.solver == "milp":
                chosen, proven = most_satisfied(*budget, node_limit=self.node_limit, deadline=deadline)
            proven = proven or chosen.sum() >= bound
            up = up[chosen]
        power = base.copy()
        power[up] = tau[up]
        return power, problem.value(power, "out_links") if proven else None

    def _reachable(self, problem: LinkProblem) -> int:
        """The value with every link within Pmax and no UAV: what over_pmax is judged by."""
        free = LinkProblem(thr=problem.thr, load=np.zeros_like(problem.load), limit=np.inf, network_limit=np.inf,
                           cap=np.full(problem.num_nodes, self.max_power_w), aggregate=False,
                           sinks=problem.sinks, required_links=problem.required_links)
        return free.bound(self.objective)

    def __repr__(self) -> str:
        m = self.margin
        where = (f"calibrated={m.calibrated!r}, coverage={m.coverage}" if m.calibrated is not None
                 else f"margin_m={m.margin_m}, margin_rate_mps={m.margin_rate_mps}")
        return (f"CovertConnected(objective={self.objective!r}, then={self.then!r}, solver={self.solver!r}, {where}, "
                f"margin_db={self.margin_db}, node_limit={self.node_limit}, covertness={self.covertness!r})")
