"""Straight-line extrapolation.

``predict``: with the velocity of the last two positions. Through ``sense``
(the env's path): with the velocity the tracker filtered over every sensing
instant, the same motion without the turn."""

from __future__ import annotations

import numpy as np

from predictors.base import Predictor
from predictors.tracking.tracker import Tracker, TrackerConfig


class ConstantVelocity(Predictor):
    """forecast[k] = track[-1] + (k + 1) * (track[-1] - track[-2]).

    Args:
        tracker: the tracker settings used through :meth:`sense` (True: the defaults;
            False or None: forecast from the sensed tracks as they are).
    """

    name = "constant_velocity"

    def __init__(self, tracker: TrackerConfig | bool | None = True):
        self.tracker_config = _tracker_option(tracker)

    def _predict_batch(self, tracks: np.ndarray, horizon: int) -> np.ndarray:
        last = tracks[:, -1]
        velocity = last - tracks[:, -2]
        steps = np.arange(1, horizon + 1, dtype=float)[None, :, None, None]
        return last[:, None] + steps * velocity[:, None]

    def _forecast_tracked(self, tracker: Tracker, track_length: int, horizon: int) -> np.ndarray:
        state = tracker.state  # a straight line at the bounded speed: within the bounds
        out = state.forecast(horizon, turning=False)
        return self._limit(state.position[:, None], out, rows=np.zeros(len(out), dtype=bool))

    def __repr__(self) -> str:
        return f"ConstantVelocity(tracker={self.tracker_config is not None})"


def _tracker_option(tracker: TrackerConfig | bool | None) -> TrackerConfig | None:
    """The ``tracker`` constructor option of the classical predictors, checked."""
    if tracker is True:
        return TrackerConfig()
    if tracker is False or tracker is None:
        return None
    if isinstance(tracker, TrackerConfig):
        return tracker
    raise ValueError(f"tracker must be True, False, None or a TrackerConfig, got {tracker!r}")
