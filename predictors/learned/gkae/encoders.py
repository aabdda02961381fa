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


def elu_np(x: np.ndarray, inplace: bool = False) -> np.ndarray:
    """ELU as max(x, exp(min(x, 0)) - 1), which is x above 0 and e^x - 1 below (e^x - 1 >= x):
    a vectorised exp instead of expm1, several times faster in float32. ``inplace``: into x."""
    y = np.minimum(x, np.float32(0.0))
    np.exp(y, out=y)
    y -= np.float32(1.0)
    return np.maximum(x, y, out=x if inplace else y)


def linear_np(layer: nn.Linear) -> tuple[np.ndarray, np.ndarray]:
    """(W^T, b) as float32 arrays, for ``x @ W + b``."""
    return layer.weight.detach().numpy().T.copy(), layer.bias.detach().numpy().copy()


class UAVEncoder(nn.Module):
    """z_l = MLP(own features of l): two ELU layers."""

    def __init__(self, history: int, hidden: int, state_features: int = 0):
        super().__init__()
        self.hidden = hidden
        self.l1 = nn.Linear(num_uav_features(history, state_features), hidden)
        self.l2 = nn.Linear(hidden, hidden)

    def forward(self, own: torch.Tensor, geometry: torch.Tensor | None, adj: torch.Tensor | None) -> torch.Tensor:
        elu = nn.functional.elu
        return elu(self.l2(elu(self.l1(own))))

    def numpy_forward(self, w: dict[str, tuple[np.ndarray, np.ndarray]], own: np.ndarray, geometry, adj) -> np.ndarray:
        (W1, b1), (W2, b2) = w["l1"], w["l2"]
        y = own @ W1
        y += b1
        y = elu_np(y, inplace=True) @ W2
        y += b2
        return elu_np(y, inplace=True)

    def numpy_weights(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        return {"l1": linear_np(self.l1), "l2": linear_np(self.l2)}


class GatedGraphEncoder(nn.Module):
    """``rounds`` rounds of gated mean messages, each followed by a node MLP (see the module docstring).

    Round 0 reads the pair's geometry and both UAVs' own features;
    later rounds read the geometry and both UAVs' latents of the round before,
    which are rotation-invariant, so every round keeps the equivariances.
    """

    def __init__(self, history: int, hidden: int, rounds: int = 2, state_features: int = 0):
        super().__init__()
        self.hidden = hidden
        F = num_uav_features(history, state_features)
        self.message = nn.ModuleList()
        self.node = nn.ModuleList()
        for r in range(rounds):
            pair_in = num_pair_features(history, state_features) if r == 0 else 5 + 2 * hidden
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
        """:meth:`forward` in numpy, over the L (L - 1) pairs of distinct UAVs only (a UAV is
        never its own neighbour), with three products split by linearity so that nothing is
        computed per pair that can be computed per UAV (the split weights: :meth:`numpy_weights`):

        * [geometry, x_j, x_l] @ M1 = geometry @ Mg + (x @ Mj)_j + (x @ Ml)_l;
        * the message layer's output is linear in its hidden h_lj, so the gated mean of the
          messages is (sum_j a_lj h_lj) @ M2 + (sum_j a_lj) c2: one product per UAV, and
          per pair only the gate's column;
        * [x, agg] @ N1 = x @ N1x + agg @ N1a (no concatenation)."""
        B, L = own.shape[:2]
        P = L * (L - 1)
        rows, cols = np.nonzero(~np.eye(L, dtype=bool))  # ego l, then each j != l
        geo = geometry[:, rows, cols].reshape(B * P, geometry.shape[-1])  # explicit widths: P = 0 for one UAV
        a = adj[:, rows, cols].reshape(B, L, L - 1)
        norm = a / np.maximum(a.sum(-1, keepdims=True), 1.0)
        x = own.reshape(B * L, -1)
        for Mg, Mj, Ml, c1, M2, c2, gate_w, gate_b, N1x, N1a, d1, N2, d2 in w:
            pre = (geo @ Mg).reshape(B, P, Mg.shape[1])
            pre += np.take((x @ Mj + c1).reshape(B, L, -1), cols, axis=1)
            pre += np.take((x @ Ml).reshape(B, L, -1), rows, axis=1)
            h = elu_np(pre, inplace=True).reshape(B * P, Mg.shape[1])
            gate = (h @ gate_w).reshape(B, L, L - 1)
            gate += gate_b
            gate *= 0.5
            np.tanh(gate, out=gate)
            weight = norm * (0.5 + 0.5 * gate)  # sigmoid, without exp overflow
            pooled = np.matmul(weight[:, :, None, :], h.reshape(B, L, L - 1, Mg.shape[1]))  # (B, L, 1, hidden): sum_j a_lj h_lj
            agg = pooled.reshape(B * L, -1) @ M2
            agg += weight.sum(-1).reshape(B * L, 1) * c2
            y = x @ N1x
            y += agg @ N1a
            y += d1
            y = elu_np(y, inplace=True) @ N2
            y += d2
            x = elu_np(y, inplace=True)
        return x.reshape(B, L, x.shape[-1])

    def numpy_weights(self) -> list:
        """Per round the contiguous blocks :meth:`numpy_forward` multiplies by: Mg, Mj, Ml, c1
        (message layer 1 by input block), M2, c2 (message layer 2 without its gate column),
        the gate's column and bias, N1x, N1a (node layer 1 by input block), d1, N2, d2."""
        out = []
        for m, n in zip(self.message, self.node):
            (M1, c1), (M2, c2), (N1, d1), (N2, d2) = linear_np(m[0]), linear_np(m[2]), linear_np(n[0]), linear_np(n[2])
            H = (M1.shape[0] - 5) // 2
            blocks = (M1[:5], M1[5 : 5 + H], M1[5 + H :], c1, M2[:, :-1], c2[:-1], M2[:, -1], c2[-1],
                      N1[:H], N1[H:], d1, N2, d2)
            out.append([np.ascontiguousarray(b) for b in blocks])
        return out

    def gates(self, own: torch.Tensor, geometry: torch.Tensor) -> torch.Tensor:
        """The first round's learned gate of every pair, (B, L, L) in (0, 1) (diagnostics)."""
        B, L, F = own.shape
        p = torch.cat([geometry, own[:, None].expand(B, L, L, F), own[:, :, None].expand(B, L, L, F)], -1)
        return torch.sigmoid(self.message[0](p)[..., -1])
