"""Covert connectivity, the problem and its fast heuristic (docs/model.md section 6).

A :class:`LinkProblem` is what :class:`baselines.covert_connected.CovertConnected`
plans on: the two-way links that can be kept at all, each node's power levels,
and the covertness budget at the forecast UAV positions (with the margin
already in the gains). Its MILP is :mod:`baselines.connectivity_milp`; this
module holds the objective's evaluation on a power vector and the greedy
heuristic.

A plan is a power vector P (N,) W. The two-way graph it makes holds every
candidate pair (i, j) with ``P_i >= thr_ij`` and ``P_j >= thr_ji``; it is covert
when ``load @ P <= limit`` for every UAV (aggregate and radiometer detectors;
``load[l, n]`` is the worst-case gain from node n to UAV l over the UAV's limit,
per W) and ``sum(load @ P) <= network_limit``; under ``detector="per_node"`` each
node is capped on its own (``cap``) and there is no sum.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covert_env import channel

#: the objectives: what a plan is worth (see :meth:`LinkProblem.value`)
OBJECTIVES = ("largest_component", "connected_pairs", "sink_reach", "two_way_links", "out_links")
#: the objectives the greedy heuristic handles (the two ends are solved by the MILP only)
GREEDY_OBJECTIVES = ("largest_component", "connected_pairs", "sink_reach")


@dataclass(frozen=True)
class LinkProblem:
    """One step's covert-connectivity problem. Powers in W; loads per W of transmit power,
    relative to the per-UAV limit (a covert plan has ``load @ P <= limit``)."""

    thr: np.ndarray  # (N, N) W, power i needs to reach j (inf: impossible, and the diagonal)
    load: np.ndarray  # (L, N) per W, worst-case received power over the UAV limit
    limit: float  # allowed load per UAV (1 less the margin in dB and a rounding sliver)
    network_limit: float  # allowed load summed over UAVs (inf unless covertness="network")
    cap: np.ndarray  # (N,) W, the most a node may send on its own (Pmax, and per_node's limit)
    aggregate: bool  # the UAVs sum what they receive (False under detector="per_node": caps only)
    sinks: tuple[int, ...]  # nodes every node should reach (sink_reach)
    required_links: int  # C, for the two_way_links and out_links objectives

    @property
    def num_nodes(self) -> int:
        return len(self.thr)

    def c_link_power(self) -> np.ndarray:
        """tau_n(C) (N,) W: the least power that gives each node C out-links."""
        return np.sort(self.thr, axis=1)[:, self.required_links - 1]

    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """The candidate two-way links (i < j), (K,) each: both ends can reach each other within
        their caps, and the pair alone is covert (no covert plan keeps any other pair)."""
        i, j = np.triu_indices(self.num_nodes, 1)
        a, b = self.thr[i, j], self.thr[j, i]
        ok = (a <= self.cap[i]) & (b <= self.cap[j])
        if self.aggregate:
            alone = self.load[:, i] * np.where(ok, a, 0.0) + self.load[:, j] * np.where(ok, b, 0.0)
            ok &= (alone <= self.limit).all(axis=0) & (alone.sum(axis=0) <= self.network_limit)
        return i[ok], j[ok]

    def covert(self, power: np.ndarray) -> bool:
        """Whether a plan keeps every UAV within its limit (and the caps)."""
        if (power > self.cap * (1.0 + 1e-12)).any():
            return False
        if not self.aggregate:
            return True
        r = self.load @ power
        return bool((r <= self.limit * (1.0 + 1e-9)).all() and r.sum() <= self.network_limit * (1.0 + 1e-9))

    def adjacency(self, power: np.ndarray) -> np.ndarray:
        """(N, N) bool: the two-way links the plan makes."""
        reach = power[:, None] >= self.thr
        return reach & reach.T

    def value(self, power: np.ndarray, objective: str) -> int:
        """What the plan is worth, an integer to maximise: the largest component's node count,
        the connected node pairs, the nodes in a component with a sink, the nodes with at least
        C two-way links, or the nodes with at least C out-links."""
        if objective == "out_links":
            return int(((power[:, None] >= self.thr).sum(axis=1) >= self.required_links).sum())
        adjacency = self.adjacency(power)
        if objective == "two_way_links":
            return int((adjacency.sum(axis=1) >= self.required_links).sum())
        labels = component_labels(adjacency)
        sizes = np.bincount(labels, minlength=len(labels))
        if objective == "largest_component":
            return int(sizes.max())
        if objective == "connected_pairs":
            return int((sizes * (sizes - 1) // 2).sum())
        if objective == "sink_reach":
            return int(np.isin(labels, labels[list(self.sinks)]).sum())
        raise ValueError(f"objective must be one of {list(OBJECTIVES)}, got {objective!r}")

    def best_value(self, objective: str) -> int:
        """The value with every node connected (N, N(N-1)/2 or N)."""
        N = self.num_nodes
        return N * (N - 1) // 2 if objective == "connected_pairs" else N

    def bound(self, objective: str) -> int:
        """An upper bound on any covert plan's value: the value of the graph of every
        candidate pair at once (each within the caps and covert alone)."""
        N = self.num_nodes
        if objective == "out_links":  # nodes whose tau_n(C) fits their cap and is covert alone
            tau = self.c_link_power()
            ok = tau <= self.cap
            if self.aggregate:
                alone = self.load * np.where(ok, tau, 0.0)[None, :]
                ok &= (alone <= self.limit).all(axis=0) & (alone.sum(axis=0) <= self.network_limit)
            return int(ok.sum())
        i, j = self.pairs()
        adjacency = np.zeros((N, N), dtype=bool)
        adjacency[i, j] = adjacency[j, i] = True
        if objective == "two_way_links":
            return int((adjacency.sum(axis=1) >= self.required_links).sum())
        labels = component_labels(adjacency)
        sizes = np.bincount(labels, minlength=N)
        if objective == "largest_component":
            return int(sizes.max())
        if objective == "connected_pairs":
            return int((sizes * (sizes - 1) // 2).sum())
        return int(np.isin(labels, labels[list(self.sinks)]).sum())


def component_labels(adjacency: np.ndarray) -> np.ndarray:
    """Each node's component label (N,) of an undirected boolean graph: the smallest node
    index in its component (:func:`covert_env.channel.components`)."""
    return channel.components(adjacency)[1]


def greedy(problem: LinkProblem, objective: str, roots: int) -> np.ndarray:
    """A covert plan by greedy growth: each round keeps the one link that costs the least
    share of the tightest UAV's remaining budget (per unit of objective gained), until no
    link fits.

    ``largest_component`` grows a tree from each of ``roots`` nodes at once (the nodes of
    least air load: each alone at its cheapest link's power) and keeps the best tree (most
    nodes, then least power); ``sink_reach`` grows one forest from all the sinks;
    ``connected_pairs`` merges components (gain |A| |B|)."""
    if objective not in GREEDY_OBJECTIVES:
        raise ValueError(f"the greedy heuristic solves {list(GREEDY_OBJECTIVES)}, not objective={objective!r}")
    i, j = problem.pairs()
    N = problem.num_nodes
    if len(i) == 0:  # no link can be kept: silence
        return np.zeros(N)
    if objective == "connected_pairs":
        return _merge(problem, i, j)
    if objective == "sink_reach":
        start = np.zeros((1, N), dtype=bool)
        start[0, list(problem.sinks)] = True
        return _grow(problem, i, j, start)[0]
    cheapest = np.full(N, np.inf)
    np.minimum.at(cheapest, i, problem.thr[i, j])
    np.minimum.at(cheapest, j, problem.thr[j, i])
    weight = problem.load.max(axis=0) if problem.aggregate else np.ones(N)
    order = np.lexsort((np.arange(N), weight * np.where(np.isfinite(cheapest), cheapest, 1e300)))[:roots]
    start = np.zeros((len(order), N), dtype=bool)
    start[np.arange(len(order)), order] = True
    power = _grow(problem, i, j, start)
    size = np.maximum(np.count_nonzero(power > 0, axis=1), 1)
    return power[np.lexsort((power.sum(axis=1), -size))[0]]


def _grow(problem: LinkProblem, i: np.ndarray, j: np.ndarray, reached: np.ndarray) -> np.ndarray:
    """Grow each row's set ``reached`` (R, N) one node at a time over the candidate pairs,
    the link of least budget share first; all R growths at once. Powers (R, N) W."""
    R, N = reached.shape
    reached = reached.copy()
    power = np.zeros((R, N))
    residual = np.full((len(problem.load), R), problem.limit)
    network_residual = np.full(R, problem.network_limit)
    t_ij, t_ji = problem.thr[i, j], problem.thr[j, i]
    rows = np.arange(R)
    active = np.ones(R, dtype=bool)
    while True:
        add_i = np.maximum(t_ij - power[:, i], 0.0)  # (R, K) power each end must add
        add_j = np.maximum(t_ji - power[:, j], 0.0)
        extra, share = _share(problem, i, j, add_i, add_j, residual, network_residual)
        score = np.where((share <= 1.0) & (reached[:, i] != reached[:, j]), share, np.inf)
        k = np.argmin(score, axis=1)
        active &= np.isfinite(score[rows, k])
        r = rows[active]
        if len(r) == 0:
            return power
        a, b = i[k[r]], j[k[r]]
        power[r, a] = np.maximum(power[r, a], t_ij[k[r]])  # exactly the threshold (no rounding)
        power[r, b] = np.maximum(power[r, b], t_ji[k[r]])
        if extra is not None:
            spent = extra[:, r, k[r]]  # (L, R')
            residual[:, r] -= spent
            network_residual[r] -= spent.sum(axis=0)
        reached[r, a] = reached[r, b] = True  # the outside end had no power: no other link appears


def _share(problem: LinkProblem, i: np.ndarray, j: np.ndarray, add_i: np.ndarray, add_j: np.ndarray,
           residual: np.ndarray, network_residual: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    """For R plans and the K candidate pairs, the added received power at each UAV (L, R, K)
    and the largest share of a UAV's (or the network's) remaining budget it takes (R, K;
    above 1: the link does not fit). Without aggregation (per_node: every candidate is within
    its caps) the share is the added power over the pair's thresholds, and no extra."""
    if not problem.aggregate:
        return None, (add_i + add_j) / (problem.thr[i, j] + problem.thr[j, i])
    extra = problem.load[:, None, i] * add_i + problem.load[:, None, j] * add_j  # (L, R, K)
    with np.errstate(divide="ignore", invalid="ignore"):  # 0 * inf = nan: a pair already linked, never chosen
        inverse = np.where(residual > 0.0, 1.0 / np.maximum(residual, 1e-300), np.inf)[:, :, None]
        share = (extra * inverse).max(axis=0)
        if np.isfinite(problem.network_limit):
            net = np.where(network_residual > 0.0, 1.0 / np.maximum(network_residual, 1e-300), np.inf)[:, None]
            share = np.maximum(share, extra.sum(axis=0) * net)
    return extra, share


def _merge(problem: LinkProblem, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Join components, each round the link of least budget share per connected pair gained."""
    N = problem.num_nodes
    power = np.zeros((1, N))
    residual = np.full((len(problem.load), 1), problem.limit)
    network_residual = np.full(1, problem.network_limit)
    labels = np.arange(N)
    t_ij, t_ji = problem.thr[i, j], problem.thr[j, i]
    while True:
        add_i = np.maximum(t_ij - power[:, i], 0.0)
        add_j = np.maximum(t_ji - power[:, j], 0.0)
        extra, share = _share(problem, i, j, add_i, add_j, residual, network_residual)
        sizes = np.bincount(labels, minlength=N)
        gain = sizes[labels[i]] * sizes[labels[j]]
        score = np.where((share[0] <= 1.0) & (labels[i] != labels[j]), share[0] / gain, np.inf)
        k = int(np.argmin(score))
        if not np.isfinite(score[k]):
            return power[0]
        power[0, i[k]] = max(power[0, i[k]], t_ij[k])  # exactly the threshold (no rounding)
        power[0, j[k]] = max(power[0, j[k]], t_ji[k])
        if extra is not None:
            residual[:, 0] -= extra[:, 0, k]
            network_residual[0] -= extra[:, 0, k].sum()
        labels = component_labels(problem.adjacency(power[0]))
