"""What the learned policies see and how their output becomes an action.

Both RL controllers are *per-node* policies with shared weights: one small
network maps one node's feature row to one number ``u``, applied to every
node. The action is a gate on the per-node closed form (:func:`gate_action`):
node n sends its required power tau_n(C) when ``u > 0`` and is silent
otherwise. With out-links a node is satisfied exactly when it sends
tau_n(C), and any power between silence and tau_n(C) only adds detection
risk, so "keep or silence" loses nothing against a continuous action; it is
the covertness-first controller's decision space, but each node's choice is
learned from its own row, not solved for.

Central rows (:func:`central_rows`, controller ``rl_gate``), from the central
unit's Dict observation, one row per node, UAVs sorted by the node's own
contribution, strongest first (dB values clipped to [-60, 40], then / 10):

=================  =====  =======================================================
columns            width  meaning
=================  =====  =======================================================
contribution_db    L      power at the forecast UAV if this node sends tau_n(C), dB over P_det
aggregate_db       L      that UAV's aggregate under the closed form, dB over P_det
weaker_sum_db      L      the aggregate of the nodes no stronger than this one at that UAV
distance_km        L      horizontal distance from the node to the forecast UAV, km
forecast_age       1      steps since sensing / sensing_interval
required_action    1      the closed form's action
over_pmax          1      1 if tau_n(C) > Pmax (the node cannot be satisfied)
=================  =====  =======================================================

``weaker_sum_db`` is what a UAV would measure if every node stronger than
this one were silent: the row tells a node whether it is among the nodes to
silence, and the network learns the margin that forecast error needs.

Node rows (:func:`node_rows`, controller ``rl_gate_shared``), from one node's own
PettingZoo observation only (no aggregate: a node does not know the others'
powers), UAVs sorted the same way: contribution_db (L), distance_km (L),
forecast_age, last_out_links / C, required_action.

Neither row holds the warden's side of the channel (last step's received power
or detection): the policies use what ``covert_first`` uses. Feature version 2
had them; its files are refused.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from covert_env.config import ScenarioConfig
from covert_env.observation import node_layout

#: version of the row layouts and of the gate; a model trained on another is refused
FEATURE_VERSION = 3
DB_CLIP = (-60.0, 40.0)


def central_row_size(config: ScenarioConfig) -> int:
    return 4 * config.uav.num_uavs + 3


def node_row_size(config: ScenarioConfig) -> int:
    return 2 * config.uav.num_uavs + 3


def _db(x_db: np.ndarray) -> np.ndarray:
    return np.clip(x_db, *DB_CLIP) / 10.0


def _sum_db(terms_db: np.ndarray, axis: int) -> np.ndarray:
    """10 log10 of a sum of powers given in dB (floored far below any threshold)."""
    return 10.0 * np.log10(np.maximum((10.0 ** (terms_db / 10.0)).sum(axis=axis), 1e-30))


def _sorted_by(key: np.ndarray, *blocks: np.ndarray) -> list[np.ndarray]:
    """Each (..., N, L) block with its last axis ordered by ``key`` descending."""
    order = np.argsort(-key, axis=-1, kind="stable")
    return [np.take_along_axis(b, order, axis=-1) for b in blocks]


def central_rows(obs: Mapping[str, np.ndarray], config: ScenarioConfig) -> np.ndarray:
    """(..., N, F) float32 rows from a central Dict observation (leading batch axes allowed)."""
    pmax_dbm = 10.0 * np.log10(config.ground.max_power_w) + 30.0
    pdet_dbm = 10.0 * np.log10(config.detection.detection_threshold_w) + 30.0
    req_raw = np.asarray(obs["required_power_dbm"], dtype=float)  # (..., N)
    req = np.minimum(req_raw, pmax_dbm)
    contrib = req[..., None, :] + np.asarray(obs["uav_gain_db"], dtype=float) - pdet_dbm  # (..., L, N)
    aggregate = _sum_db(contrib, axis=-1)  # (..., L)
    # aggregate of the nodes no stronger than each node: cumulative sum in ascending order
    order = np.argsort(contrib, axis=-1, kind="stable")
    lin = np.take_along_axis(10.0 ** (contrib / 10.0), order, axis=-1)
    cum = np.empty_like(lin)
    np.put_along_axis(cum, order, np.cumsum(lin, axis=-1), axis=-1)
    weaker = 10.0 * np.log10(np.maximum(cum, 1e-30))
    uav = np.asarray(obs["uav_forecast"], dtype=float)  # (..., L, 3)
    xy = np.asarray(obs["node_xy"], dtype=float)  # (..., N, 2)
    off = uav[..., :, None, :2] - xy[..., None, :, :]  # (..., L, N, 2)
    dist = np.sqrt((off * off).sum(axis=-1)) / 1000.0
    swap = lambda a: np.swapaxes(a, -1, -2)  # (..., L, N) -> (..., N, L)
    agg_nl = np.broadcast_to(aggregate[..., None, :], swap(contrib).shape)
    c, agg, weak, dist = _sorted_by(swap(contrib), swap(contrib), agg_nl, swap(weaker), swap(dist))
    N = req.shape[-1]
    scalar = lambda a: np.broadcast_to(np.asarray(a, dtype=float)[..., None], req.shape + (1,))
    age = np.asarray(obs["forecast_age"], dtype=float).reshape(req.shape[:-1] + (1,))
    parts = [
        _db(c), _db(agg), _db(weak), np.clip(dist, 0.0, 10.0),
        np.broadcast_to(age[..., None, :], req.shape + (1,)),
        scalar(np.asarray(obs["required_action"], dtype=float)),
        scalar((req_raw > pmax_dbm).astype(float)),
    ]
    rows = np.concatenate(parts, axis=-1).astype(np.float32)
    assert rows.shape[-2:] == (N, central_row_size(config))
    return rows


def node_rows(rows_in: np.ndarray, config: ScenarioConfig) -> np.ndarray:
    """(..., F) float32 features from PettingZoo node observations (..., 8 + 3L + N)."""
    lay = node_layout(config)
    x = np.asarray(rows_in, dtype=float)
    L = config.uav.num_uavs
    pmax_dbm = 10.0 * np.log10(config.ground.max_power_w) + 30.0
    req = np.minimum(10.0 * x[..., lay["required_power_dbm_over_10"]], pmax_dbm)  # (..., 1)
    contrib = 10.0 * x[..., lay["uav_margin_db_over_10"]] + (req - pmax_dbm)  # (..., L)
    off = x[..., lay["uav_offset_km"]].reshape(x.shape[:-1] + (L, 2))
    dist = np.sqrt((off * off).sum(axis=-1))
    c, dist = _sorted_by(contrib, contrib, dist)
    one = lambda name: x[..., lay[name]]
    parts = [
        _db(c), np.clip(dist, 0.0, 10.0), one("forecast_age"),
        np.clip(one("last_out_links_over_C"), 0.0, 2.0), one("required_action"),
    ]
    return np.concatenate(parts, axis=-1).astype(np.float32)


def gate_action(u: np.ndarray, required_action: np.ndarray) -> np.ndarray:
    """Env actions from the network's outputs: tau_n(C) where ``u > 0``, silence (-1) elsewhere."""
    u = np.asarray(u, dtype=float).reshape(np.shape(required_action))
    return np.where(u > 0.0, np.asarray(required_action, dtype=float), -1.0).astype(np.float32)
