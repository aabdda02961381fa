"""Small Transformer forecaster baseline: each UAV on its own, weights shared (permutation-equivariant).

Same frame, tokens and recipe as the GRU baseline (:mod:`predictors.learned.seq_gru`):
the UAV's last ``history`` steps in its heading frame are embedded, given
learned position embeddings and read by ``layers`` pre-norm Transformer
encoder layers; a linear head on the last token emits the increments of the
correction to constant turn for all ``horizon`` steps at once (a direct
multi-horizon forecaster), and the correction is their running sum. Beyond
``horizon`` steps the correction is held at its last value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from covert_env.validation import check_integer, check_positive

from predictors.learned.features import check_state_features, uav_features
from predictors.learned.base import CorrectionNet, LearnedPredictor, checked_state
from predictors.learned.seq_gru import TOKEN_FEATURES, step_tokens


@dataclass(frozen=True)
class TransformerConfig:
    history: int = 8  # steps per UAV (tokens; track length >= history + 1)
    d_model: int = 32  # token width
    heads: int = 4  # attention heads
    layers: int = 2  # encoder layers
    feedforward: int = 64  # width of each layer's feed-forward block
    horizon: int = 80  # steps the head emits
    residual_scale_m: float = 20.0  # the decoded correction is multiplied by this
    state_features: int = 0  # tracker features per UAV, appended to every token: 0 or 5

    @property
    def kind(self) -> str:
        return "transformer"

    def validate(self) -> None:
        check_integer("history", self.history, minimum=2, maximum=64)
        check_integer("d_model", self.d_model, minimum=1, maximum=4096)
        check_integer("heads", self.heads, minimum=1, maximum=64)
        if self.d_model % self.heads:
            raise ValueError(f"d_model={self.d_model} must be divisible by heads={self.heads}")
        check_integer("layers", self.layers, minimum=1, maximum=64)
        check_integer("feedforward", self.feedforward, minimum=1, maximum=16384)
        check_integer("horizon", self.horizon, minimum=1, maximum=10_000)
        check_positive("residual_scale_m", self.residual_scale_m, maximum=1e5, unit="m")
        check_state_features(self.state_features)


class TransformerNet(CorrectionNet):
    """Shapes: tokens (B, L, history, 4) -> corrections (B, horizon, L, 2)."""

    def __init__(self, config: TransformerConfig):
        super().__init__()
        config.validate()
        self.config = config
        self.embed = nn.Linear(TOKEN_FEATURES + config.state_features, config.d_model)
        self.position = nn.Parameter(torch.zeros(config.history, config.d_model))
        layer = nn.TransformerEncoderLayer(config.d_model, config.heads, config.feedforward, dropout=0.0,
                                           batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, config.layers, enable_nested_tensor=False)
        self.head = nn.Linear(config.d_model, 2 * config.horizon)

    def reset_parameters(self, generator: torch.Generator) -> None:
        super().reset_parameters(generator)
        with torch.no_grad():
            self.position.normal_(0.0, 0.02, generator=generator)
            self.head.weight.mul_(0.01)  # start near constant turn: summed increments amplify the head

    def features(self, tracks: np.ndarray, theta: np.ndarray, state: np.ndarray | None = None) -> dict[str, np.ndarray]:
        state = checked_state(state, self.config.state_features, tracks)
        return {"tokens": step_tokens(uav_features(tracks, theta, self.config.history), self.config.history, state)}

    def forward(self, feats: dict[str, torch.Tensor], horizon: int) -> tuple[torch.Tensor, torch.Tensor]:
        tokens = feats["tokens"]
        B, L, h, F = tokens.shape
        x = self.encoder(self.embed(tokens.reshape(B * L, h, F)) + self.position)
        steps = self.head(x[:, -1]).reshape(B * L, self.config.horizon, 2)
        corr = torch.cumsum(steps, 1)
        if horizon <= self.config.horizon:
            corr = corr[:, :horizon]
        else:
            corr = torch.cat([corr, corr[:, -1:].expand(B * L, horizon - self.config.horizon, 2)], 1)
        return corr.reshape(B, L, horizon, 2).transpose(1, 2), torch.zeros(())


class TransformerPredictor(LearnedPredictor):
    """Transformer correction to constant turn (see the module docstring)."""

    name = "transformer"
    config_class = TransformerConfig
    net_class = TransformerNet
