"""KoopmanNet: encoder phi, Koopman encoder psi, stable K and linear decoder C.

For UAV l: z_l = phi(features) (:mod:`.encoders`), g(0) = psi(z_l) (two tanh
layers and a linear one), g(k) = K^k g(0) (:mod:`.koopman`), and the
correction at step k, in l's heading frame and units of ``residual_scale_m``,
is C g(k) - C g(0): anchored, so the forecast starts exactly on the
constant-turn base. The decoder is linear (Koopman modes read out linearly),
which makes the whole rollout one matrix product at inference. The auxiliary
loss is the paper's reconstruction term |C g(0)|^2: the state at the sensing
instant has no correction.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from predictors.learned.features import adjacency, pair_geometry, uav_features
from predictors.learned.base import CorrectionNet, with_state
from predictors.learned.gkae.config import GKAEConfig
from predictors.learned.gkae.encoders import GatedGraphEncoder, UAVEncoder
from predictors.learned.gkae.koopman import KOOPMAN_OPERATORS


class KoopmanNet(CorrectionNet):
    """Shapes: features of (B, H, L, 3) tracks -> corrections (B, horizon, L, 2)."""

    def __init__(self, config: GKAEConfig):
        super().__init__()
        config.validate()
        self.config = config
        if config.model == "gkae":
            self.phi = GatedGraphEncoder(config.history, config.hidden, config.graph_rounds, config.state_features)
        else:
            self.phi = UAVEncoder(config.history, config.hidden, config.state_features)
        eh, b = config.encoder_hidden, config.koopman_dim
        self.psi = nn.Sequential(nn.Linear(config.hidden, eh), nn.Tanh(), nn.Linear(eh, eh), nn.Tanh(), nn.Linear(eh, b))
        self.koopman = KOOPMAN_OPERATORS[config.koopman](b, eh)
        self.decoder = nn.Linear(b, 2, bias=False)
        self.neighbour_distance_m = config.neighbour_distance_m  # the graph's D; 0 switches the graph off
        self._cache: dict = {}

    def reset_parameters(self, generator: torch.Generator) -> None:
        super().reset_parameters(generator)
        self.koopman.reset_parameters(generator)
        self._cache = {}

    def train(self, mode: bool = True) -> "KoopmanNet":
        self._cache = {}
        return super().train(mode)

    def features(self, tracks: np.ndarray, theta: np.ndarray, state: np.ndarray | None = None) -> dict[str, np.ndarray]:
        own = with_state(uav_features(tracks, theta, self.config.history), state, self.config.state_features)
        if self.config.model == "kae":
            return {"own": own}
        return {
            "own": own,
            "geometry": pair_geometry(tracks, theta, self.config.position_scale_m),
            "adj": adjacency(tracks[:, -1], self.neighbour_distance_m),
        }

    def encode(self, feats: dict[str, torch.Tensor]) -> torch.Tensor:
        """g(0) per UAV: (B * L, b)."""
        z = self.phi(feats["own"], feats.get("geometry"), feats.get("adj"))
        return self.psi(z.reshape(-1, z.shape[-1]))

    def forward(self, feats: dict[str, torch.Tensor], horizon: int) -> tuple[torch.Tensor, torch.Tensor]:
        B, L = feats["own"].shape[:2]
        g0 = self.encode(feats)
        corr = self.koopman.corrections(g0, self.decoder.weight, horizon)  # (B * L, horizon, 2)
        rec = (self.decoder(g0) ** 2).sum(-1).mean()
        return corr.reshape(B, L, horizon, 2).transpose(1, 2), rec

    def forecast(self, feats: dict[str, np.ndarray], horizon: int) -> np.ndarray:
        """:meth:`forward` in numpy (tested equal): torch's per-operation cost would dominate small batches."""
        if "phi" not in self._cache:
            self._cache["phi"] = self.phi.numpy_weights()
            lin = [m for m in self.psi if isinstance(m, nn.Linear)]
            self._cache["psi"] = [(m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy()) for m in lin]
            self._cache["koopman"] = {}
        own = feats["own"]
        B, L = own.shape[:2]
        z = self.phi.numpy_forward(self._cache["phi"], own, feats.get("geometry"), feats.get("adj")).reshape(B * L, -1)
        (W1, b1), (W2, b2), (W3, b3) = self._cache["psi"]
        y = z @ W1
        y += b1
        y = np.tanh(y, out=y) @ W2
        y += b2
        g0 = np.tanh(y, out=y) @ W3
        g0 += b3
        corr = self.koopman.numpy_corrections(g0, self._cache["koopman"], self.decoder.weight.detach(), horizon)
        return corr.reshape(B, L, horizon, 2).transpose(0, 2, 1, 3)

    def koopman_matrix(self, g0: torch.Tensor) -> torch.Tensor:
        """The one-step K: (b, b) for the fixed variant, (N, b, b) for the auxiliary one."""
        return self.koopman.matrix(g0)
