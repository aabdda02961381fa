"""Hold every UAV at its last sensed position: what stale knowledge costs."""

from __future__ import annotations

import numpy as np

from predictors.base import Predictor


class LastSeen(Predictor):
    """forecast[k] = track[-1] for every k."""

    name = "last_seen"

    def _predict_batch(self, tracks: np.ndarray, horizon: int) -> np.ndarray:
        last = tracks[:, -1]
        return np.repeat(last[:, None], horizon, axis=1)
