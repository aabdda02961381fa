"""Ground channel, links and connectivity (docs/model.md section 3), and UAV
detection (section 4). Plain numpy, vectorised over node pairs.

SNR from i at j: ``snr_ij = P_i d_ij^-eta nu_ij / (N0 B)``; link i->j when
``snr_ij >= target``. Equivalently, i reaches j when ``P_i >= thr_ij`` with the
*link threshold* ``thr_ij = target N0 B d_ij^eta / nu_ij`` (W). Everything
below works on that matrix (diagonal = inf).
"""

from __future__ import annotations

import numpy as np

from . import radiometer
from .config import ScenarioConfig


def place_nodes(config: ScenarioConfig, rng: np.random.Generator) -> np.ndarray:
    """Ground node positions (N, 3) m: uniform in a square of ``cluster_side_m``
    centred in the area, at height 0."""
    g = config.ground
    centre = config.area_m / 2.0
    xy = centre + rng.uniform(-g.cluster_side_m / 2.0, g.cluster_side_m / 2.0, size=(g.num_nodes, 2))
    return np.concatenate([xy, np.zeros((g.num_nodes, 1))], axis=1)


def pairwise_distance(node_positions: np.ndarray) -> np.ndarray:
    """Euclidean distances (N, N) m between ground nodes."""
    diff = node_positions[:, None, :] - node_positions[None, :, :]
    return np.sqrt((diff * diff).sum(axis=-1))


def mean_link_threshold(config: ScenarioConfig, distance: np.ndarray) -> np.ndarray:
    """``target N0 B d^eta`` (W): the power for a link with unit fading; inf on the diagonal."""
    g = config.ground
    with np.errstate(divide="ignore"):
        base = g.target_snr_linear * g.noise_power_w * distance ** g.ground_path_loss_exponent
    np.fill_diagonal(base, np.inf)
    return base


def pair_indices(num_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """The node pairs i < j in row-major order, (P,) each: the order fading is drawn in."""
    return np.triu_indices(num_nodes, 1)


def dense_pair_index(num_nodes: int) -> np.ndarray:
    """(N, N) index into a pair vector extended by one last entry for the diagonal:
    ``pairs[..., dense_pair_index(N)]`` is the symmetric (N, N) matrix of a pair quantity."""
    i, j = pair_indices(num_nodes)
    out = np.full((num_nodes, num_nodes), len(i), dtype=np.intp)
    out[i, j] = np.arange(len(i))
    out[j, i] = np.arange(len(i))
    return out


def draw_fading(config: ScenarioConfig, num_nodes: int, num_steps: int, rng: np.random.Generator) -> np.ndarray:
    """Reciprocal small-scale fading power gains nu (num_steps, N, N) of one network, one draw
    per step: Exp(1) for each pair i < j (row-major order), mirrored (nu_ij = nu_ji); ones for
    ``fading="none"``. The diagonal is 1 (unused). The same numbers as :func:`draw_fading_pairs`."""
    pairs = draw_fading_pairs(config, num_nodes, num_steps, [rng])[0]
    index = dense_pair_index(num_nodes)
    return np.concatenate([pairs, np.ones((num_steps, 1))], axis=1)[:, index]


def draw_fading_pairs(
    config: ScenarioConfig, num_nodes: int, num_steps: int, rngs: list[np.random.Generator],
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Fading power gains of B networks per pair i < j, (B, num_steps, P): network b's draws
    come from ``rngs[b]`` only, into one preallocated array (``out`` if given, float64 or
    float32; the simulator draws float32, the precision its thresholds are kept in)."""
    P = num_nodes * (num_nodes - 1) // 2
    if out is None:
        out = np.empty((len(rngs), num_steps, P))
    if config.ground.fading == "none":
        out.fill(1.0)
        return out
    for b, rng in enumerate(rngs):
        rng.standard_exponential(out=out[b], dtype=out.dtype)
    return out


def required_power(threshold: np.ndarray, links: int) -> np.ndarray:
    """tau_i(k): the smallest power giving node i at least ``links`` out-links, (N,) W:
    the k-th smallest threshold in row i."""
    return np.partition(threshold, links - 1, axis=1)[:, links - 1]


def out_link_matrix(power: np.ndarray, threshold: np.ndarray) -> np.ndarray:
    """Boolean (N, N): i reaches j at SNR >= target."""
    return power[:, None] >= threshold


def out_links(power: np.ndarray, threshold: np.ndarray) -> np.ndarray:
    """|C_i|, the number of nodes each node reaches, (N,) int."""
    return (power[:, None] >= threshold).sum(axis=1)


def two_way_links(power: np.ndarray, threshold: np.ndarray) -> np.ndarray:
    """Boolean (N, N): both i->j and j->i hold (threshold is symmetric when fading is reciprocal)."""
    reach = power[:, None] >= threshold
    return reach & reach.T


def is_connected(adjacency: np.ndarray) -> bool:
    """Whether an undirected boolean graph (N, N) is connected (:func:`batch_is_connected`)."""
    return bool(batch_is_connected(adjacency[None])[0])


def batch_is_connected(adjacency: np.ndarray) -> np.ndarray:
    """Whether each undirected boolean graph of a stack (B, N, N) is connected, (B,) bool:
    a breadth-first sweep from node 0 on all graphs at once, about diameter rounds. Each
    graph's rows are bit sets (ceil(N/64) uint64 words per node), so a round is a few
    operations per node and word; a single graph uses vector-matrix products instead."""
    B, n, _ = adjacency.shape
    if B == 1:
        return np.array([_connected_one(adjacency[0])])
    words = (n + 63) // 64
    packed = np.zeros((B, n, 8 * words), dtype=np.uint8)
    packed[:, :, : (n + 7) // 8] = np.packbits(adjacency, axis=-1, bitorder="little")
    rows = np.ascontiguousarray(packed.view(np.uint64).transpose(1, 2, 0))  # (n, words, B) neighbour sets
    node = np.arange(n)
    node_word = node // 64
    node_bit = np.left_shift(np.uint64(1), (node % 64).astype(np.uint64))[:, None]  # (n, 1)
    everyone = np.zeros((words, 1), dtype=np.uint64)
    np.bitwise_or.at(everyone[:, 0], node_word, node_bit[:, 0])
    reached = rows[0].copy()
    reached[0] |= np.uint64(1)
    while True:
        # the union of the neighbour sets of every reached node
        members = (reached[node_word] & node_bit) != 0  # (n, B)
        grown = np.bitwise_or.reduce(np.where(members[:, None, :], rows, np.uint64(0)), axis=0) | reached
        if (grown == reached).all():
            return (reached == everyone).all(axis=0)
        reached = grown


def _connected_one(adjacency: np.ndarray) -> bool:
    """One graph: the sweep by vector-matrix products, the fewest numpy calls per round."""
    n = adjacency.shape[0]
    a = adjacency.astype(np.float32)
    reached = a[0].copy()
    reached[0] = 1.0
    count = np.count_nonzero(reached)
    while count < n:
        grown = reached @ a
        grown += reached
        new_count = np.count_nonzero(grown)
        if new_count == count:
            return False
        reached, count = np.minimum(grown, 1.0, out=grown), new_count
    return True


def components(adjacency: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of an undirected boolean graph (N, N) by min-label
    propagation with pointer jumping: each node takes the smallest label among
    itself and its neighbours, then the label of the node that label names.
    Returns (count, label per node), each label the smallest node index in the
    node's component."""
    n = adjacency.shape[0]
    cost = np.where(adjacency, 0.0, np.inf)
    cost.flat[:: n + 1] = 0.0
    labels = np.arange(n)
    while True:
        smallest = (cost + labels).min(axis=1).astype(np.intp)
        new = smallest[smallest]
        if np.array_equal(new, labels):
            break
        labels = new
    return int(np.count_nonzero(labels == np.arange(n))), labels


def batch_component_sizes(adjacency: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Components of each undirected boolean graph of a stack (B, N, N): the label of every
    node (B, N), the smallest node index in its component, and the size of the component
    each node belongs to (B, N). Min-label propagation with pointer jumping, as
    :func:`components`, on all graphs at once."""
    B, n, _ = adjacency.shape
    labels = np.broadcast_to(np.arange(n), (B, n)).copy()
    while True:
        smallest = np.where(adjacency, labels[:, None, :], n).min(axis=2)
        np.minimum(smallest, labels, out=smallest)
        new = np.take_along_axis(smallest, smallest, axis=1)
        if np.array_equal(new, labels):
            break
        labels = new
    offset = (np.arange(B) * n)[:, None]
    counts = np.bincount((labels + offset).ravel(), minlength=B * n)
    return labels, counts[labels + offset]


def connectivity_metrics(adjacency: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The network as an operator sees it, per graph of a stack (B, N, N) of two-way links:
    the fraction of the N(N-1)/2 node pairs that reach each other (B,), the largest
    component's share of the N nodes (B,), and each node's component size (B, N)."""
    n = adjacency.shape[1]
    _, sizes = batch_component_sizes(adjacency)
    if n < 2:
        pairs = np.ones(adjacency.shape[0])
    else:  # each node counts the others in its component; each pair is counted twice
        pairs = (sizes - 1).sum(axis=1) / (n * (n - 1))
    return pairs, sizes.max(axis=1) / n, sizes


def sink_reach(adjacency: np.ndarray, sinks: tuple[int, ...], largest_component: np.ndarray) -> np.ndarray:
    """The share of the N nodes that reach a sink over two-way links, per graph of a stack
    (B, N, N): the nodes in a component that holds one of ``sinks`` (a sink reaches itself,
    so a silent sink alone gives 1/N). With no sink configured every node is a candidate
    command post, and the best one reaches its component: the value is then
    ``largest_component`` (B,), the largest component's share, returned as a copy."""
    if not sinks:
        return np.array(largest_component, dtype=float)
    reached = np.zeros(adjacency.shape[:2], dtype=bool)
    reached[:, list(sinks)] = True
    while True:  # breadth-first from every sink at once: one round per hop
        grown = reached | (adjacency & reached[:, None, :]).any(axis=2)
        if np.array_equal(grown, reached):
            return reached.mean(axis=1)
        reached = grown


def air_gain(config: ScenarioConfig, uav_positions: np.ndarray, node_positions: np.ndarray) -> np.ndarray:
    """Air-ground power gain d_ln^-eta' (..., L, N) for UAV positions (..., L, 3) and node
    positions (..., N, 3) (leading axes broadcast): line of sight, no fading."""
    d2 = 0.0
    for k in range(3):  # per coordinate: faster than a reduction over a length-3 axis
        diff = uav_positions[..., :, k, None] - node_positions[..., None, :, k]
        d2 = d2 + diff * diff
    return gain_of_squared_distance(config, d2)


def gain_of_squared_distance(config: ScenarioConfig, d2: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """d^-eta' from squared distances d^2 (m^2), any shape (into ``out`` if given)."""
    eta = config.detection.air_path_loss_exponent
    if eta == 2.0:
        return np.divide(1.0, d2, out=out)
    gain = d2 ** (-eta / 2.0)
    if out is None:
        return gain
    out[...] = gain
    return out


def received_power(gain: np.ndarray, power: np.ndarray) -> np.ndarray:
    """Aggregate power R_l at each UAV, (..., L) W, for gains (..., L, N) and powers (..., N):
    an elementwise product and a trailing-axis sum, so one network's result does not depend
    on the batch around it."""
    return (gain * power[..., None, :]).sum(axis=-1)


def uav_detection_probability(config: ScenarioConfig, gain: np.ndarray, power: np.ndarray,
                              received: np.ndarray) -> np.ndarray:
    """Each UAV's probability of detecting the network, (..., L): 0 or 1 under the threshold
    detectors (``aggregate``: R_l > P_det; ``per_node``: some P_n g_ln > P_det); the closed
    form (or the n-sample table) of :mod:`covert_env.radiometer` under ``radiometer``."""
    det = config.detection
    if det.detector == "aggregate":
        return (received > det.detection_threshold_w).astype(float)
    if det.detector == "per_node":
        return ((gain * power[..., None, :]).max(axis=-1) > det.detection_threshold_w).astype(float)
    if det.detector == "radiometer":
        return radiometer.uav_detection_probability(received, det)
    raise ValueError(f"detector {det.detector!r} has no detection-probability model")


def network_detection_probability(uav_probability: np.ndarray) -> np.ndarray:
    """The network is detected when any UAV detects it: ``1 - prod_l (1 - p_l)``, (...)."""
    return 1.0 - np.multiply.reduce(1.0 - uav_probability, axis=-1)


def detection(config: ScenarioConfig, gain: np.ndarray, power: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(received power (..., L) W, rx_ratio = max_l R_l / P_det (...), detected (...)) under a
    threshold detector, for gains (..., L, N) and powers (..., N): one step or a batch."""
    received = received_power(gain, power)
    rx_ratio = received.max(axis=-1) / config.detection.detection_threshold_w
    p = network_detection_probability(uav_detection_probability(config, gain, power, received))
    return received, rx_ratio, p > 0.5


def detected(config: ScenarioConfig, gain: np.ndarray, power: np.ndarray) -> bool:
    """Whether any UAV detects the network under a threshold detector (one step)."""
    return bool(detection(config, gain, power)[2])
