"""Encoders phi: features of a swarm -> latent z per UAV, (B, L, hidden).

``GatedGraphEncoder`` (the GKAE's)
    rounds of gated message passing on the neighbour graph, in each ego
    UAV's heading frame. For ego l and neighbour j (within
    ``neighbour_distance_m``) a message MLP of their pair features gives a
    message m_lj and a gate g_lj = sigmoid(.) in (0, 1)::

        a_l = sum_j adj_lj g_lj m_lj / max(deg_l, 1)
        x_l <- MLP([x_l, a_l])        (x_l = own features of l at the start; z_l = x_l at the end)

    The gate is a learned function of the relative state, so the encoder
    learns *which* neighbours steer a UAV (none, when the swarm is
    uncoupled) instead of having coupling imposed: with no edges (or all
    gates shut) z_l depends on UAV l alone.
``UAVEncoder`` (the KAE ablation's)
    z_l = MLP(own_l): each UAV on its own.

Both have a numpy twin of their forward pass (``numpy_forward``, tested
equal), used at inference where torch's per-operation cost would dominate.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from predictors.learned.features import num_pair_features, num_uav_features


def elu_np(x: np.ndarray) -> np.ndarray:
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0)))


def linear_np(layer: nn.Linear) -> tuple[np.ndarray, np.ndarray]:
    """(W^T, b) as float32 arrays, for ``x @ W + b``."""
    return layer.weight.detach().numpy().T.copy(), layer.bias.detach().numpy().copy()


class UAVEncoder(nn.Module):
    """z_l = MLP(own features of l): two ELU layers."""

    def __init__(self, history: int, hidden: int):
        super().__init__()
        self.hidden = hidden
        self.l1 = nn.Linear(num_uav_features(history), hidden)
        self.l2 = nn.Linear(hidden, hidden)

    def forward(self, own: torch.Tensor, geometry: torch.Tensor | None, adj: torch.Tensor | None) -> torch.Tensor:
        elu = nn.functional.elu
        return elu(self.l2(elu(self.l1(own))))

    def numpy_forward(self, w: dict[str, tuple[np.ndarray, np.ndarray]], own: np.ndarray, geometry, adj) -> np.ndarray:
        (W1, b1), (W2, b2) = w["l1"], w["l2"]
        return elu_np(elu_np(own @ W1 + b1) @ W2 + b2)

    def numpy_weights(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        return {"l1": linear_np(self.l1), "l2": linear_np(self.l2)}


class GatedGraphEncoder(nn.Module):
    """``rounds`` rounds of gated mean messages, each followed by a node MLP (see the module docstring).

    Round 0 reads the pair's geometry and both UAVs' own features;
    later rounds read the geometry and both UAVs' latents of the round before,
    which are rotation-invariant, so every round keeps the equivariances.
    """

    def __init__(self, history: int, hidden: int, rounds: int = 2):
        super().__init__()
        self.hidden = hidden
        F = num_uav_features(history)
        self.message = nn.ModuleList()
        self.node = nn.ModuleList()
        for r in range(rounds):
            pair_in = num_pair_features(history) if r == 0 else 5 + 2 * hidden
            self.message.append(nn.Sequential(nn.Linear(pair_in, hidden), nn.ELU(), nn.Linear(hidden, hidden + 1)))
            self.node.append(nn.Sequential(nn.Linear((F if r == 0 else hidden) + hidden, hidden), nn.ELU(),
                                           nn.Linear(hidden, hidden), nn.ELU()))

    def forward(self, own: torch.Tensor, geometry: torch.Tensor, adj: torch.Tensor) -> torch.Tensor:
        B, L = own.shape[:2]
        norm = adj / adj.sum(-1, keepdim=True).clamp(min=1.0)
        x = own
        for message, node in zip(self.message, self.node):
            H = x.shape[-1]
            p = torch.cat([geometry, x[:, None].expand(B, L, L, H), x[:, :, None].expand(B, L, L, H)], -1)
            e = message(p)  # (B, L, L, hidden + 1)
            agg = torch.einsum("blj,bljh->blh", norm * torch.sigmoid(e[..., -1]), e[..., :-1])
            x = node(torch.cat([x, agg], -1))
        return x

    def numpy_forward(self, w: list, own: np.ndarray, geometry: np.ndarray, adj: np.ndarray) -> np.ndarray:
        """:meth:`forward` in numpy. The message layer's first product is split by input
        block, [geometry, x_j, x_l] @ M1 = geometry @ Mg + (x @ Mj)_j + (x @ Ml)_l, so the
        per-UAV parts are computed once per UAV instead of once per pair."""
        B, L = own.shape[:2]
        norm = adj / np.maximum(adj.sum(-1, keepdims=True), 1.0)
        x = own
        for (M1, c1), (M2, c2), (N1, d1), (N2, d2) in w:
            H = x.shape[-1]
            Mg, Mj, Ml = M1[:5], M1[5 : 5 + H], M1[5 + H :]
            pre = (geometry @ Mg + c1) + (x @ Mj)[:, None] + (x @ Ml)[:, :, None]  # (B, L, L, hidden)
            e = elu_np(pre).reshape(B * L * L, -1) @ M2 + c2
            e = e.reshape(B, L, L, -1)
            weight = norm * (0.5 + 0.5 * np.tanh(0.5 * e[..., -1]))  # sigmoid, without exp overflow
            agg = np.matmul(weight[:, :, None, :], e[..., :-1])[:, :, 0]  # (B, L, hidden)
            x = elu_np(elu_np(np.concatenate([x, agg], -1) @ N1 + d1) @ N2 + d2)
        return x

    def numpy_weights(self) -> list:
        return [[linear_np(m[0]), linear_np(m[2]), linear_np(n[0]), linear_np(n[2])] for m, n in zip(self.message, self.node)]

    def gates(self, own: torch.Tensor, geometry: torch.Tensor) -> torch.Tensor:
        """The first round's learned gate of every pair, (B, L, L) in (0, 1) (diagnostics)."""
        B, L, F = own.shape
        p = torch.cat([geometry, own[:, None].expand(B, L, L, F), own[:, :, None].expand(B, L, L, F)], -1)
        return torch.sigmoid(self.message[0](p)[..., -1])
