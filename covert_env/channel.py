"""Ground channel, links and connectivity (DESIGN.md section 3), and UAV
detection (section 4). Plain numpy, vectorised over node pairs.

SNR from i at j: ``snr_ij = P_i d_ij^-eta nu_ij / (N0 B)``; link i->j when
``snr_ij >= target``. Equivalently, i reaches j when ``P_i >= thr_ij`` with the
*link threshold* ``thr_ij = target N0 B d_ij^eta / nu_ij`` (W). Everything
below works on that matrix (diagonal = inf).
"""

from __future__ import annotations

import numpy as np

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


def draw_fading(config: ScenarioConfig, num_nodes: int, num_steps: int, rng: np.random.Generator) -> np.ndarray:
    """Reciprocal small-scale fading power gains nu (num_steps, N, N), one draw per
    step: Exp(1) for each pair i < j (row-major order), mirrored (nu_ij = nu_ji);
    ones for ``fading="none"``. The diagonal is 1 (unused)."""
    nu = np.ones((num_steps, num_nodes, num_nodes))
    if config.ground.fading == "none":
        return nu
    i, j = np.triu_indices(num_nodes, 1)
    draws = rng.standard_exponential((num_steps, len(i)))
    nu[:, i, j] = draws
    nu[:, j, i] = draws
    return nu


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
    """Whether an undirected boolean graph (N, N) is connected: a breadth-first
    sweep from node 0 by vector-matrix products, about diameter steps. (No
    matrix-matrix products: their multithreaded BLAS path is slow for the
    small matrices of one step.)"""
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


def air_gain(config: ScenarioConfig, uav_positions: np.ndarray, node_positions: np.ndarray) -> np.ndarray:
    """Air-ground power gain d_ln^-eta' (..., L, N) for UAV positions (..., L, 3):
    line of sight, no fading."""
    d2 = np.zeros(uav_positions.shape[:-1] + (node_positions.shape[0],))
    for k in range(3):  # per coordinate: faster than a reduction over a length-3 axis
        diff = uav_positions[..., :, k, None] - node_positions[:, k]
        d2 += diff * diff
    eta = config.detection.air_path_loss_exponent
    return 1.0 / d2 if eta == 2.0 else d2 ** (-eta / 2.0)


def received_power(gain: np.ndarray, power: np.ndarray) -> np.ndarray:
    """Aggregate power R_l at each UAV, (..., L) W, for gains (..., L, N) and powers (..., N)."""
    return (gain @ power[..., None])[..., 0]


def detection(config: ScenarioConfig, gain: np.ndarray, power: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(received power (..., L) W, rx_ratio = max_l R_l / P_det (...), detected (...)) under the
    configured detector, for gains (..., L, N) and powers (..., N): one step or a batch."""
    p_det = config.detection.detection_threshold_w
    received = received_power(gain, power)
    rx_ratio = received.max(axis=-1) / p_det
    if config.detection.detector == "aggregate":
        return received, rx_ratio, rx_ratio > 1.0
    return received, rx_ratio, (gain * power[..., None, :]).max(axis=(-2, -1)) > p_det


def detected(config: ScenarioConfig, gain: np.ndarray, power: np.ndarray) -> bool:
    """Whether any UAV detects the network under the configured detector (one step)."""
    return bool(detection(config, gain, power)[2])
