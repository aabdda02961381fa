"""Graph Koopman autoencoder (GKAE, paper section IV.A) and its ``kae`` ablation.

What the model computes, for a batch of swarms with tracks (B, H, L, 3) m:

1. **Constant-turn base.** From each UAV's last two displacements: speed,
   heading theta (of the last displacement) and turn rate omega per step; the
   base forecast flies that circle (altitude extrapolated linearly). On the
   paper's mobility this is the true model (DESIGN.md section 2), so the
   network only learns a correction, in each UAV's heading frame.
2. **Ego graphs.** Each UAV l sees the swarm graph in its own frame: node j's
   features are its position relative to l rotated into l's heading frame
   (/ ``position_scale_m`` = 500 m), its heading relative to l's (cos, sin),
   its last ``history`` displacements in j's own heading frame (/ ``step_scale_m``
   = 2 m, one step at 20 m/s), its turn rate (rad/step x 10), speed and climb
   (/ 2 m) and an "is ego" flag. Edges follow the neighbour rule at the sensing
   instant: distance <= D, no self loops. D is the model's
   ``neighbour_distance_m`` (400 m, the flocking preset's), the same for
   every window in training and at inference, because callers use one
   predictor for every scenario (``predictors.get("gkae")``); pass
   ``neighbour_distance_m`` to override. Features are invariant to translation
   and rotation of the swarm, and permuting the UAVs permutes the forecast.
3. **Graph encoder** phi: 3 ``torch_geometric.nn.DenseSAGEConv`` layers (mean
   aggregation, the paper's SAGE equation) with ELU, run on the B*L ego graphs
   as one dense batch; node l's output on its own ego graph is its latent z_l.
   PyG's layer is used as is in training: it is the paper's operator on small
   dense graphs. The ``kae`` ablation replaces it by a per-UAV MLP of the same
   widths on the ego node's own features (no neighbours).
4. **Koopman autoencoder**, shared by all UAVs: encoder psi (4 fully connected
   layers, tanh after the first three) z_l -> g(0) in R^b; linear Koopman step
   g(k+1) = K g(k); decoder psi^-1 (2 fully connected layers, tanh after the
   first; it runs at every forecast step, so it is the small end of the six)
   g(k) -> the correction at step k, in UAV l's heading frame (forward, left),
   in units of ``residual_scale_m`` = 20 m. The correction is anchored,
   psi^-1(g(k)) - psi^-1(g(0)), so the forecast starts exactly on the base.
   ``koopman="fixed"``: one learned b x b matrix K (initialised as slow
   rotations); at inference the rollout and the decoder's first layer are one
   matrix product of g(0) with precomputed W1 K^1 .. W1 K^p (no Python loop).
   ``koopman="auxiliary"``: K is block diagonal with b/2 blocks
   exp(mu_i) R(omega_i) whose mu, omega come from an auxiliary network on g(0)
   (Lusch, Kutz & Brunton 2018, with the eigenvalues held for one rollout),
   so K^k has the closed form exp(k mu_i) R(k omega_i).
5. forecast[k] = base[k] + R(theta_l) * correction[k] * 20 m.

Loss (:mod:`predictors.training`): beta1 * L_rec + beta2 * L_pred with
beta1 = beta2 = 1, Adam. L_rec is the squared raw decoded correction at k = 0
(the state at the sensing instant has no correction) and L_pred the mean
squared anchored-correction error over steps 1..``pred_steps``. We train on the
whole 80-step horizon (``pred_steps=80``), since the controller acts on all 80
steps; the paper's S_p = 20 is ``--pred-steps 20``. The paper's latent-space
reconstruction of z is not used: the decoder maps straight to positions.

Inference: torch under ``torch.no_grad()`` with the weights laid out once per
horizon (:meth:`KoopmanNet.fast_weights`); batches of at most
:data:`SMALL_BATCH` swarms run the same arithmetic in numpy
(:meth:`KoopmanNet.numpy_forward`), because torch's per-operation overhead
(about 10 us each here) would take most of a 1 ms budget. Tests check both
against the module forward that uses DenseSAGEConv.

Shipped models (``predictors/models/``) were produced by::

    covert-uav make-dataset --out data/mix.npz --flights 200     # 22,400 train windows, half paper, half flocking
    covert-uav train-gkae --dataset data/mix.npz --out predictors/models/gkae.pt --model gkae --epochs 40 --seed 0 --threads 1 --quiet --log-dir outputs/gkae_fixed
    covert-uav train-gkae --dataset data/mix.npz --out predictors/models/kae.pt --model kae --epochs 40 --seed 0 --threads 1 --quiet --log-dir outputs/kae_fixed

(the exact command is also stored in each file: ``predictor.info["command"]``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from .base import Predictor

FORMAT = "covert-uav-koopman-predictor"
FORMAT_VERSION = 1
MODEL_KINDS = ("gkae", "kae")
KOOPMAN_KINDS = ("fixed", "auxiliary")
MODELS_DIR = Path(__file__).parent / "models"
#: batches of at most this many swarms run the numpy copy of the forward pass (torch's per-op cost dominates there)
SMALL_BATCH = 8


@dataclass(frozen=True)
class GKAEConfig:
    """Architecture and feature scaling of a GKAE / KAE."""

    model: str = "gkae"  # "gkae": SAGE graph encoder; "kae": per-UAV MLP encoder (ablation)
    koopman: str = "fixed"  # "fixed" K, or "auxiliary": eigenvalues from g(0) (Lusch et al. 2018)
    koopman_dim: int = 10  # b, dimension of the Koopman space (even for "auxiliary")
    history: int = 8  # displacements per UAV in the node features (track length >= history + 1)
    graph_hidden: int = 32  # width of the 3 SAGE layers (latent z per UAV)
    encoder_hidden: int = 64  # width of the KAE encoder's hidden layers
    decoder_hidden: int = 8  # width of the KAE decoder's hidden layer (it runs at every step: keep it small)
    neighbour_distance_m: float = 400.0  # D used at inference unless the predictor is given another
    position_scale_m: float = 500.0  # relative positions are divided by this
    step_scale_m: float = 2.0  # displacements per step are divided by this (20 m/s * 0.1 s)
    residual_scale_m: float = 20.0  # the decoded correction is multiplied by this

    def validate(self) -> None:
        if self.model not in MODEL_KINDS:
            raise ValueError(f"model must be one of {MODEL_KINDS}, got {self.model!r}")
        if self.koopman not in KOOPMAN_KINDS:
            raise ValueError(f"koopman must be one of {KOOPMAN_KINDS}, got {self.koopman!r}")
        for name in ("koopman_dim", "history", "graph_hidden", "encoder_hidden", "decoder_hidden"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if self.koopman == "auxiliary" and self.koopman_dim % 2:
            raise ValueError(f"koopman_dim must be even for koopman='auxiliary', got {self.koopman_dim}")
        for name in ("neighbour_distance_m", "position_scale_m", "step_scale_m", "residual_scale_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")

    @property
    def num_features(self) -> int:
        return 2 + 2 + 2 * self.history + 4


# ---------------------------------------------------------------------------
# Preprocessing (numpy): constant-turn base, heading frames, ego-graph features


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def constant_turn(tracks: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Constant speed and turn rate from the last two displacements: ((B, horizon, L, 3) m, heading (B, L) rad).

    A private helper (predictors/constant_turn.py is the benchmark's own predictor). The
    steps are summed in float32 (about 1e-4 m off at 80 steps), which makes it 3x faster.
    """
    d1 = tracks[:, -1] - tracks[:, -2]
    d0 = tracks[:, -2] - tracks[:, -3] if tracks.shape[1] >= 3 else d1
    theta = np.arctan2(d1[..., 1], d1[..., 0])
    omega = _wrap(theta - np.arctan2(d0[..., 1], d0[..., 0]))
    speed = np.hypot(d1[..., 0], d1[..., 1]).astype(np.float32)
    k = np.arange(1, horizon + 1, dtype=np.float32)[None, :, None]
    ang = theta.astype(np.float32)[:, None] + k * omega.astype(np.float32)[:, None]  # heading of step k
    step = np.empty(ang.shape + (3,), dtype=np.float32)
    np.cos(ang, out=step[..., 0])
    np.sin(ang, out=step[..., 1])
    step[..., :2] *= speed[:, None, :, None]
    step[..., 2] = d1[:, None, :, 2]
    return tracks[:, -1][:, None] + np.cumsum(step, axis=1), theta


def adjacency(positions: np.ndarray, distance_m: np.ndarray | float) -> np.ndarray:
    """Neighbour rule: (B, L, L) 1.0 where UAVs are within ``distance_m`` (per swarm or scalar), no self loops."""
    dist = np.linalg.norm(positions[:, :, None] - positions[:, None], axis=-1)
    d = np.asarray(distance_m, dtype=float).reshape(-1, 1, 1)
    adj = (dist <= d).astype(np.float32)
    idx = np.arange(positions.shape[1])
    adj[:, idx, idx] = 0.0
    return adj


def ego_features(tracks: np.ndarray, theta: np.ndarray, config: GKAEConfig) -> np.ndarray:
    """Node features of every ego graph: (B, L_ego, L, F) float32 (see the module docstring)."""
    h = config.history
    disp = np.diff(tracks[:, -(h + 1):], axis=1)  # (B, h, L, 3)
    c, s = np.cos(theta), np.sin(theta)  # (B, L)
    # each UAV's own displacement history in its heading frame
    fwd = disp[..., 0] * c[:, None] + disp[..., 1] * s[:, None]
    left = -disp[..., 0] * s[:, None] + disp[..., 1] * c[:, None]
    own = np.concatenate([fwd.transpose(0, 2, 1), left.transpose(0, 2, 1)], -1) / config.step_scale_m  # (B, L, 2h)
    prev = np.arctan2(disp[:, -2, :, 1], disp[:, -2, :, 0]) if h >= 2 else theta
    omega = _wrap(theta - prev) * 10.0
    speed = np.hypot(disp[:, -1, :, 0], disp[:, -1, :, 1]) / config.step_scale_m
    climb = disp[:, -1, :, 2] / config.step_scale_m
    node = np.concatenate([own, np.stack([omega, speed, climb], -1)], -1)  # (B, L, 2h + 3)
    # relative position and heading of node j in ego l's frame
    last = tracks[:, -1]
    rel = last[:, None, :, :2] - last[:, :, None, :2]  # (B, ego, j, 2)
    ce, se = c[:, :, None], s[:, :, None]
    rx = (rel[..., 0] * ce + rel[..., 1] * se) / config.position_scale_m
    ry = (-rel[..., 0] * se + rel[..., 1] * ce) / config.position_scale_m
    dth = theta[:, None, :] - theta[:, :, None]
    B, L = theta.shape
    ego = np.broadcast_to(np.eye(L), (B, L, L))
    node_b = np.broadcast_to(node[:, None], (B, L, L, node.shape[-1]))
    feats = np.concatenate([np.stack([rx, ry, np.cos(dth), np.sin(dth)], -1), node_b, ego[..., None]], -1)
    return feats.astype(np.float32)


def to_heading_frame(vec: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Planar (B, K, L, >=2) vectors into each UAV's (forward, left) frame: (B, K, L, 2)."""
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    return np.stack([vec[..., 0] * c + vec[..., 1] * s, -vec[..., 0] * s + vec[..., 1] * c], -1)


def from_heading_frame(vec: np.ndarray, theta: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    return np.stack([vec[..., 0] * c - vec[..., 1] * s, vec[..., 0] * s + vec[..., 1] * c], -1)


# ---------------------------------------------------------------------------
# The network


def _mlp(sizes: list[int], activation: type[nn.Module], last_activation: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2 or last_activation:
            layers.append(activation())
    return nn.Sequential(*layers)


class KoopmanNet(nn.Module):
    """Encoder (graph or per-UAV MLP), Koopman autoencoder and linear Koopman rollout.

    Shapes:
        features (B, L_ego, L, F), adj (B, L, L) -> corrections (B, horizon + 1, L, 2),
        step k = 0 being the sensing instant.
    """

    def __init__(self, config: GKAEConfig):
        super().__init__()
        config.validate()
        self.config = config
        F, Hg, b = config.num_features, config.graph_hidden, config.koopman_dim
        if config.model == "gkae":
            from torch_geometric.nn import DenseSAGEConv

            self.sage = nn.ModuleList([DenseSAGEConv(F, Hg), DenseSAGEConv(Hg, Hg), DenseSAGEConv(Hg, Hg)])
        else:
            self.node_mlp = _mlp([F, Hg, Hg, Hg], nn.ELU, last_activation=True)
        eh = config.encoder_hidden
        self.encoder = _mlp([Hg, eh, eh, eh, b], nn.Tanh, last_activation=False)
        self.decoder = _mlp([b, config.decoder_hidden, 2], nn.Tanh, last_activation=False)
        if config.koopman == "fixed":
            self.K = nn.Parameter(torch.zeros(b, b))
        else:
            self.aux = _mlp([b, config.encoder_hidden, b], nn.Tanh, last_activation=False)
        self._powers: dict[int, torch.Tensor] = {}

    def reset_parameters(self, generator: torch.Generator) -> None:
        """Uniform(+-1/sqrt(fan_in)) weights from ``generator``; K starts as slow rotations."""
        for name, p in self.named_parameters():
            if name == "K":
                continue
            fan_in = p.shape[1] if p.dim() == 2 else p.shape[0]
            bound = 1.0 / math.sqrt(fan_in)
            with torch.no_grad():
                p.uniform_(-bound, bound, generator=generator)
        if self.config.koopman == "fixed":
            with torch.no_grad():
                self.K.copy_(_rotation_blocks(self.config.koopman_dim))
        self._powers.clear()

    def encode(self, features: torch.Tensor, adj: torch.Tensor) -> torch.Tensor:
        """Latent z per UAV: (B, L, graph_hidden)."""
        B, L, _, F = features.shape
        if self.config.model == "kae":
            own = torch.diagonal(features, dim1=1, dim2=2).transpose(1, 2)  # (B, L, F): ego node's features
            return self.node_mlp(own)
        x = features.reshape(B * L, L, F)
        a = adj[:, None].expand(B, L, L, L).reshape(B * L, L, L)
        for conv in self.sage:
            x = nn.functional.elu(conv(x, a))
        x = x.reshape(B, L, L, -1)
        return torch.diagonal(x, dim1=1, dim2=2).transpose(1, 2)

    def koopman_powers(self, horizon: int) -> torch.Tensor:
        """K^0 .. K^horizon, (horizon + 1, b, b), fixed K only."""
        eye = torch.eye(self.config.koopman_dim, dtype=self.K.dtype)
        powers = [eye]
        for _ in range(horizon):
            powers.append(self.K @ powers[-1])
        return torch.stack(powers)

    def rollout(self, g0: torch.Tensor, horizon: int) -> torch.Tensor:
        """g(k) = K^k g(0) for k = 0..horizon: (N, b) -> (N, horizon + 1, b)."""
        if self.config.koopman == "fixed":
            if self.training or torch.is_grad_enabled():
                powers = self.koopman_powers(horizon)
            else:
                if horizon not in self._powers:
                    self._powers[horizon] = self.koopman_powers(horizon)
                powers = self._powers[horizon]
            return torch.einsum("kij,nj->nki", powers, g0)
        raw = self.aux(g0)
        half = self.config.koopman_dim // 2
        mu = 0.05 * torch.tanh(raw[:, :half])  # growth per step, |mu| <= 0.05
        om = raw[:, half:]  # rotation per step, rad
        k = torch.arange(horizon + 1, dtype=g0.dtype)[None, :, None]
        scale = torch.exp(k * mu[:, None])
        c, s = torch.cos(k * om[:, None]), torch.sin(k * om[:, None])
        x, y = g0[:, None, 0::2], g0[:, None, 1::2]
        gx, gy = scale * (c * x - s * y), scale * (s * x + c * y)
        return torch.stack([gx, gy], -1).reshape(g0.shape[0], horizon + 1, -1)

    def koopman_matrix(self, g0: torch.Tensor) -> torch.Tensor:
        """The one-step K (b, b) for fixed K, or (N, b, b) built from g(0) for the auxiliary network."""
        if self.config.koopman == "fixed":
            return self.K
        raw = self.aux(g0)
        half = self.config.koopman_dim // 2
        mu, om = 0.05 * torch.tanh(raw[:, :half]), raw[:, half:]
        K = torch.zeros(g0.shape[0], 2 * half, 2 * half, dtype=g0.dtype)
        e = torch.exp(mu)
        for i in range(half):
            K[:, 2 * i, 2 * i] = e[:, i] * torch.cos(om[:, i])
            K[:, 2 * i, 2 * i + 1] = -e[:, i] * torch.sin(om[:, i])
            K[:, 2 * i + 1, 2 * i] = e[:, i] * torch.sin(om[:, i])
            K[:, 2 * i + 1, 2 * i + 1] = e[:, i] * torch.cos(om[:, i])
        return K

    def forward(self, features: torch.Tensor, adj: torch.Tensor, horizon: int) -> torch.Tensor:
        """Raw decoded corrections psi^-1(K^k g(0)) for k = 0..horizon; see :func:`anchored`."""
        B, L = features.shape[:2]
        z = self.encode(features, adj).reshape(B * L, -1)
        g = self.rollout(self.encoder(z), horizon)  # (B*L, horizon + 1, b)
        out = self.decoder(g)  # (B*L, horizon + 1, 2)
        return out.reshape(B, L, horizon + 1, 2).transpose(1, 2)

    def fast_weights(self, horizon: int) -> dict[str, Any]:
        """Detached weights laid out for :meth:`fast_forward` (inference without module-call overhead)."""
        w: dict[str, Any] = {}
        with torch.no_grad():
            if self.config.model == "gkae":
                w["sage"] = [
                    (torch.cat([c.lin_rel.weight, c.lin_root.weight], 1).t().contiguous(), c.lin_root.bias.clone())
                    for c in self.sage
                ]
            else:
                w["node"] = [(m.weight.t().contiguous(), m.bias.clone()) for m in self.node_mlp if isinstance(m, nn.Linear)]
            w["enc"] = [(m.weight.t().contiguous(), m.bias.clone()) for m in self.encoder if isinstance(m, nn.Linear)]
            w["dec"] = [(m.weight.t().contiguous(), m.bias.clone()) for m in self.decoder if isinstance(m, nn.Linear)]
            w["dec_out_np"] = w["dec"][1][0].numpy()
            if self.config.koopman == "fixed":
                # the decoder's first layer folded into the rollout: W1 g(k) = (W1 K^k) g(0), so
                # g0 @ P gives every step's first-layer input at once, P[j, k*h + i] = (W1 K^k)_ij
                W1 = self.decoder[0].weight  # (h, b)
                folded = W1[None] @ self.koopman_powers(horizon)[1:]  # (horizon, h, b)
                w["powers"] = folded.permute(2, 0, 1).reshape(self.config.koopman_dim, -1).contiguous()
                w["powers_bias"] = self.decoder[0].bias.repeat(horizon)  # b1 for every step
            else:
                w["aux"] = [(m.weight.t().contiguous(), m.bias.clone()) for m in self.aux if isinstance(m, nn.Linear)]
        w["horizon"] = horizon
        return w

    def fast_forward(self, features: torch.Tensor, adj: torch.Tensor, w: dict[str, Any]) -> torch.Tensor:
        """:meth:`forward` for steps 1..horizon only (tested equal), with few plain tensor ops.

        ``adj`` must already be row-normalised (each row divided by max(degree, 1)), as
        DenseSAGEConv does inside. Call under ``torch.no_grad()``.
        """
        addmm, elu, tanh = torch.addmm, nn.functional.elu, torch.tanh
        B, L, _, F = features.shape
        horizon = w["horizon"]
        idx = torch.arange(L)
        if self.config.model == "gkae":
            an = adj[:, None]  # the same graph for every ego frame: (B, 1, L, L)
            x = features.reshape(B * L * L, F)
            for W, bias in w["sage"]:
                agg = torch.matmul(an, x.view(B, L, L, -1)).view(B * L * L, -1)
                x = elu(addmm(bias, torch.cat([agg, x], 1), W))
            z = x.view(B, L, L, -1)[:, idx, idx].reshape(B * L, -1)  # node l in ego graph l
        else:
            z = features[:, idx, idx].reshape(B * L, F)
            for W, bias in w["node"]:
                z = elu(addmm(bias, z, W))
        g0 = z
        last = len(w["enc"]) - 1
        for i, (W, bias) in enumerate(w["enc"]):
            g0 = addmm(bias, g0, W) if i == last else tanh(addmm(bias, g0, W))
        (W1, b1), (W2, b2) = w["dec"]
        if self.config.koopman == "fixed":
            pre = addmm(w["powers_bias"], g0, w["powers"]).view(B * L * horizon, -1)
        else:
            pre = addmm(b1, self.rollout(g0, horizon)[:, 1:].reshape(B * L * horizon, -1), W1)
        # torch's matmul is slow for this skinny (N x h) @ (h x 2) product; numpy's is 5x faster (zero-copy views)
        out = torch.from_numpy(tanh(pre).numpy() @ w["dec_out_np"]).view(B * L, horizon, 2)
        out -= (tanh(addmm(b1, g0, W1)) @ W2)[:, None]  # anchored: zero at k = 0 (b2 cancels)
        return out.view(B, L, horizon, 2).transpose(1, 2)

    def numpy_forward(self, features: np.ndarray, adj: np.ndarray, w: dict[str, Any]) -> np.ndarray:
        """:meth:`fast_forward` in numpy, for one or a few swarms (tested equal).

        ``w`` is :meth:`fast_weights` with every tensor turned into a numpy array.
        """
        B, L, _, F = features.shape
        horizon = w["horizon"]
        idx = np.arange(L)
        if self.config.model == "gkae":
            an = adj[:, None]
            x = features.reshape(B * L * L, F)
            for W, bias in w["sage"]:
                agg = (an @ x.reshape(B, L, L, -1)).reshape(B * L * L, -1)
                x = _np_elu(np.concatenate([agg, x], 1) @ W + bias)
            z = x.reshape(B, L, L, -1)[:, idx, idx].reshape(B * L, -1)
        else:
            z = features[:, idx, idx].reshape(B * L, F)
            for W, bias in w["node"]:
                z = _np_elu(z @ W + bias)
        last = len(w["enc"]) - 1
        for i, (W, bias) in enumerate(w["enc"]):
            z = z @ W + bias if i == last else np.tanh(z @ W + bias)
        (W1, b1), (W2, b2) = w["dec"]
        if self.config.koopman == "fixed":
            pre = (z @ w["powers"] + w["powers_bias"]).reshape(B * L * horizon, -1)
        else:
            (A1, a1), (A2, a2) = w["aux"]
            raw = np.tanh(z @ A1 + a1) @ A2 + a2
            half = self.config.koopman_dim // 2
            mu, om = 0.05 * np.tanh(raw[:, :half]), raw[:, half:]
            k = np.arange(1, horizon + 1, dtype=np.float32)[None, :, None]
            scale, c, s = np.exp(k * mu[:, None]), np.cos(k * om[:, None]), np.sin(k * om[:, None])
            gx, gy = z[:, None, 0::2], z[:, None, 1::2]
            g = np.stack([scale * (c * gx - s * gy), scale * (s * gx + c * gy)], -1).reshape(B * L * horizon, -1)
            pre = g @ W1 + b1
        out = (np.tanh(pre) @ W2 + b2).reshape(B * L, horizon, 2)
        out -= (np.tanh(z @ W1 + b1) @ W2 + b2)[:, None]  # anchored: zero at k = 0
        return out.reshape(B, L, horizon, 2).transpose(0, 2, 1, 3)

    def train(self, mode: bool = True) -> "KoopmanNet":
        self._powers.clear()
        return super().train(mode)


def anchored(raw: torch.Tensor) -> torch.Tensor:
    """Corrections at steps 1..horizon minus the one decoded at k = 0, so the forecast starts exactly at the base."""
    return raw[:, 1:] - raw[:, :1]


def _np_elu(x: np.ndarray) -> np.ndarray:
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0)))


def _to_numpy(w: Any) -> Any:
    if isinstance(w, torch.Tensor):
        return w.numpy()
    if isinstance(w, (list, tuple)):
        return type(w)(_to_numpy(v) for v in w)
    if isinstance(w, dict):
        return {k: _to_numpy(v) for k, v in w.items()}
    return w


def _rotation_blocks(b: int) -> torch.Tensor:
    """Block-diagonal slow rotations (0.005..0.1 rad/step), the initial fixed K; a 1 on the diagonal if b is odd."""
    K = torch.zeros(b, b)
    freqs = np.linspace(0.005, 0.1, max(b // 2, 1))
    for i in range(b // 2):
        c, s = math.cos(freqs[i]), math.sin(freqs[i])
        K[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = torch.tensor([[c, -s], [s, c]])
    if b % 2:
        K[-1, -1] = 1.0
    return K


# ---------------------------------------------------------------------------
# Predictor


class KoopmanPredictor(Predictor):
    """A trained :class:`KoopmanNet` behind the Predictor interface (numpy in, numpy out)."""

    name = ""
    model_kind = ""

    def __init__(self, net: KoopmanNet | None = None, neighbour_distance_m: float | None = None, info: dict[str, Any] | None = None):
        """``net=None``: an untrained default network (weights from seed 0), e.g. ``predictors.get(name, untrained=True)``."""
        if net is None:
            net = KoopmanNet(GKAEConfig(model=self.model_kind))
            net.reset_parameters(torch.Generator().manual_seed(0))
        if net.config.model != self.model_kind:
            raise ValueError(f"{type(self).__name__} needs a model='{self.model_kind}' network, got model={net.config.model!r}")
        d = net.config.neighbour_distance_m if neighbour_distance_m is None else neighbour_distance_m
        if not (isinstance(d, (int, float)) and math.isfinite(d) and d >= 0):
            raise ValueError(f"neighbour_distance_m must be a non-negative finite number, got {d!r}")
        self.net = net.eval()
        self.config = net.config
        self.neighbour_distance_m = float(d)
        self.min_track_length = max(3, net.config.history + 1)
        self.info = dict(info or {})
        self._fast: dict[str, Any] | None = None  # weights for the current horizon, built on first use
        self._fast_np: dict[str, Any] | None = None  # the same as numpy arrays

    @classmethod
    def untrained(cls, config: GKAEConfig | None = None, seed: int = 0, **options: Any) -> "KoopmanPredictor":
        """A randomly initialised predictor (tests, smoke runs)."""
        config = config or GKAEConfig(model=cls.model_kind)
        net = KoopmanNet(config)
        net.reset_parameters(torch.Generator().manual_seed(seed))
        return cls(net, **options)

    def _predict_batch(self, tracks: np.ndarray, horizon: int) -> np.ndarray:
        base, theta = constant_turn(tracks, horizon)
        feats = ego_features(tracks, theta, self.config)
        adj = adjacency(tracks[:, -1], self.neighbour_distance_m)
        adj /= np.maximum(adj.sum(-1, keepdims=True), 1.0)
        if self._fast is None or self._fast["horizon"] != horizon:
            self._fast = self.net.fast_weights(horizon)
            self._fast_np = _to_numpy(self._fast)
        if len(tracks) <= SMALL_BATCH:
            corr = self.net.numpy_forward(feats, adj, self._fast_np)
        else:
            with torch.no_grad():
                corr = self.net.fast_forward(torch.from_numpy(feats), torch.from_numpy(adj), self._fast).numpy()
        # rotate the correction out of each UAV's heading frame and add it to the base, in place
        scale = np.float32(self.config.residual_scale_m)
        c, s = (np.cos(theta).astype(np.float32) * scale)[:, None], (np.sin(theta).astype(np.float32) * scale)[:, None]
        cx, cy = corr[..., 0], corr[..., 1]
        base[..., 0] += cx * c - cy * s
        base[..., 1] += cx * s + cy * c
        return base

    # -- files ---------------------------------------------------------------

    def save(self, path: str | Path) -> None:
        """One file: format and version, configuration (with the scaling), weights, training info; written atomically."""
        path = Path(path)
        payload = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "config": dataclasses.asdict(self.config),
            "state_dict": self.net.state_dict(),
            "info": self.info,
        }
        save_payload(payload, path)

    @classmethod
    def load(cls, path: str | Path, neighbour_distance_m: float | None = None) -> "KoopmanPredictor":
        config, state, info = load_payload(path)
        if config.model != cls.model_kind:
            raise ValueError(f"{path}: holds a model='{config.model}' network, {cls.__name__} needs '{cls.model_kind}'")
        net = KoopmanNet(config)
        net.load_state_dict(state)
        return cls(net, neighbour_distance_m=neighbour_distance_m, info=info)

    @classmethod
    def load_default(cls, neighbour_distance_m: float | None = None) -> "KoopmanPredictor":
        """The shipped model ``predictors/models/<name>.pt``."""
        return cls.load(MODELS_DIR / f"{cls.name}.pt", neighbour_distance_m=neighbour_distance_m)

    def __repr__(self) -> str:
        c = self.config
        return f"{type(self).__name__}(koopman={c.koopman!r}, koopman_dim={c.koopman_dim}, neighbour_distance_m={self.neighbour_distance_m})"


class GKAEPredictor(KoopmanPredictor):
    """The paper's GKAE: SAGE graph encoder + Koopman autoencoder, correcting a constant-turn forecast."""

    name = "gkae"
    model_kind = "gkae"


class KAEPredictor(KoopmanPredictor):
    """Ablation: the same Koopman autoencoder with a per-UAV MLP instead of the graph encoder."""

    name = "kae"
    model_kind = "kae"


def save_payload(payload: dict[str, Any], path: Path) -> None:
    """torch.save to a temporary file, then os.replace: a crash never leaves half a file."""
    import os

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)


def load_payload(path: str | Path) -> tuple[GKAEConfig, dict[str, torch.Tensor], dict[str, Any]]:
    """Read and check a model file; any problem is a ValueError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"model file {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types for a damaged file
        raise ValueError(f"{path}: not a readable model file ({type(err).__name__}: {err})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(f"{path}: not a {FORMAT} file")
    version = payload.get("format_version")
    if version != FORMAT_VERSION:
        raise ValueError(f"{path}: format_version {version!r} is not supported (expected {FORMAT_VERSION})")
    try:
        config = GKAEConfig(**payload["config"])
        config.validate()
        state = payload["state_dict"]
        info = dict(payload.get("info", {}))
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{path}: malformed model file ({err})") from None
    return config, state, info
