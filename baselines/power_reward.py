"""The per-node training reward of the plain RL power policies (:mod:`baselines.ppo_power`,
whose docstring derives it): the env's reward terms, the network's detection charge split
over the nodes. The blame uses the true UAV positions: a training signal only, never an
input of a policy."""

from __future__ import annotations

from typing import Any

import numpy as np

from covert_env import channel


def detection_blame(config: Any, info: dict[str, np.ndarray]) -> np.ndarray:
    """(B, N): each node's part of the power received at the detecting UAVs (weighted by their
    detection probabilities), summing to 1 over the nodes where some UAV detects, else 0."""
    P = np.asarray(info["tx_power"], dtype=float)
    gain = channel.air_gain(config, np.asarray(info["uav_positions"]), np.asarray(info["node_positions"]))
    part = gain * P[:, None, :]  # (B, L, N) W
    p_uav = np.asarray(info["uav_detection_probability"], dtype=float)  # (B, L)
    weight = p_uav / np.maximum(p_uav.sum(axis=1, keepdims=True), 1e-300)
    return (weight[:, :, None] * part / np.maximum(part.sum(axis=-1, keepdims=True), 1e-300)).sum(axis=1)


def node_rewards(config: Any, info: dict[str, np.ndarray], detection_weight: float = 1.0,
                 blame_share: float = 0.2, power_weight: float = 1.0) -> np.ndarray:
    """(B, N) per-node training rewards (:mod:`baselines.ppo_power`): the network's detection cost D
    charged to node n as ``D * ((1 - blame_share) + blame_share * N * blame_n)``; the env's
    power term weighted by ``power_weight``."""
    g, r = config.ground, config.reward
    P = np.asarray(info["tx_power"], dtype=float)  # (B, N)
    p = np.asarray(info["detection_probability"], dtype=float)[:, None]
    satisfied = np.asarray(info["out_links"]) >= g.required_links
    charge = detection_weight * g.num_nodes * r.detection_penalty * p
    if blame_share > 0.0:
        charge = charge * ((1.0 - blame_share) + blame_share * g.num_nodes * detection_blame(config, info))
    return r.satisfaction_reward * satisfied - charge - power_weight * r.power_penalty * P / g.max_power_w
