"""Straight-line extrapolation with the velocity of the last two positions."""

from __future__ import annotations

import numpy as np

from .base import Predictor


class ConstantVelocity(Predictor):
    """forecast[k] = track[-1] + (k + 1) * (track[-1] - track[-2])."""

    name = "constant_velocity"

    def _predict_batch(self, tracks: np.ndarray, horizon: int) -> np.ndarray:
        last = tracks[:, -1]
        velocity = last - tracks[:, -2]
        steps = np.arange(1, horizon + 1, dtype=float)[None, :, None, None]
        return last[:, None] + steps * velocity[:, None]
