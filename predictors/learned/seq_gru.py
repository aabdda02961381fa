"""GRU encoder-decoder baseline: each UAV on its own, weights shared (permutation-equivariant).

The sequence-to-sequence forecaster the literature compares against, in the
same frame as the GKAE (:mod:`predictors.learned.base`): the encoder GRU reads the
UAV's last ``history`` steps in its heading frame (forward and left
displacement / 2 m, heading increment x 10, climb / 2 m per step, change
of the heading increment x 300); the
decoder GRU starts from its final state and emits, at every forecast step, the
increment of the correction to constant turn; the correction is their running
sum (zero at the sensing instant). It runs for any horizon. It sees no
neighbours: the comparison with the GKAE asks what the graph adds over a
strong per-UAV sequence model trained on the same data by the same recipe
(:mod:`predictors.training.trainer`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from covert_env.validation import check_integer, check_positive

from predictors.learned.features import check_state_features, uav_features
from predictors.learned.base import CorrectionNet, LearnedPredictor, checked_state

TOKEN_FEATURES = 5  # forward, left, heading increment, climb, change of heading increment


@dataclass(frozen=True)
class GRUConfig:
    history: int = 8  # steps per UAV read by the encoder (track length >= history + 1)
    hidden: int = 64  # GRU state size
    chunk: int = 8  # forecast steps emitted per decoder tick
    residual_scale_m: float = 20.0  # the decoded correction is multiplied by this
    state_features: int = 0  # tracker features per UAV, appended to every token: 0 or 5

    @property
    def kind(self) -> str:
        return "gru"

    def validate(self) -> None:
        check_integer("history", self.history, minimum=2, maximum=64)
        check_integer("hidden", self.hidden, minimum=1, maximum=4096)
        check_integer("chunk", self.chunk, minimum=1, maximum=1000)
        check_positive("residual_scale_m", self.residual_scale_m, maximum=1e5, unit="m")
        check_state_features(self.state_features)


def step_tokens(own: np.ndarray, history: int, state: np.ndarray | None = None) -> np.ndarray:
    """Per-step tokens (B, L, history, 5) from :func:`predictors.learned.features.uav_features` (0 where undefined),
    with the tracker features ``state`` (B, L, S) appended to every token when given."""
    h = history
    fwd, left, turns = own[..., :h], own[..., h : 2 * h], own[..., 2 * h : 3 * h - 1]
    climb, changes = own[..., 3 * h - 1 : 3 * h], own[..., 3 * h :]
    turns = np.concatenate([np.zeros_like(turns[..., :1]), turns], -1)
    changes = np.concatenate([np.zeros_like(changes[..., :2]), changes], -1)
    tokens = np.stack([fwd, left, turns, np.broadcast_to(climb, fwd.shape), changes], -1).astype(np.float32)
    if state is None:
        return tokens
    return np.concatenate([tokens, np.broadcast_to(state[:, :, None], tokens.shape[:3] + state.shape[-1:])], -1)


class GRUNet(CorrectionNet):
    """Shapes: tokens (B, L, history, 4) -> corrections (B, horizon, L, 2)."""

    def __init__(self, config: GRUConfig):
        super().__init__()
        config.validate()
        self.config = config
        self.encoder = nn.GRU(TOKEN_FEATURES + config.state_features, config.hidden, batch_first=True)
        self.decoder = nn.GRU(1, config.hidden, batch_first=True)
        self.out = nn.Linear(config.hidden, 2 * config.chunk)

    def reset_parameters(self, generator: torch.Generator) -> None:
        super().reset_parameters(generator)
        with torch.no_grad():
            self.out.weight.mul_(0.01)  # start near constant turn: 80 summed increments amplify the head

    def features(self, tracks: np.ndarray, theta: np.ndarray, state: np.ndarray | None = None) -> dict[str, np.ndarray]:
        state = checked_state(state, self.config.state_features, tracks)
        return {"tokens": step_tokens(uav_features(tracks, theta, self.config.history), self.config.history, state)}

    def forward(self, feats: dict[str, torch.Tensor], horizon: int) -> tuple[torch.Tensor, torch.Tensor]:
        tokens = feats["tokens"]
        B, L, h, F = tokens.shape
        _, state = self.encoder(tokens.reshape(B * L, h, F))
        ticks = -(-horizon // self.config.chunk)
        clock = torch.arange(1, ticks + 1, dtype=tokens.dtype)[None, :, None].expand(B * L, ticks, 1) / 10.0
        dec, _ = self.decoder(clock, state)
        steps = self.out(dec).reshape(B * L, ticks * self.config.chunk, 2)[:, :horizon]
        corr = torch.cumsum(steps, 1)  # (B * L, horizon, 2)
        return corr.reshape(B, L, horizon, 2).transpose(1, 2), torch.zeros(())


class GRUPredictor(LearnedPredictor):
    """GRU encoder-decoder correction to constant turn (see the module docstring)."""

    name = "gru"
    config_class = GRUConfig
    net_class = GRUNet
