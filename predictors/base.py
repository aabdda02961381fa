"""The predictor interface shared by the env, the controllers and the benchmark.

A predictor turns each UAV's sensed track into forecast positions::

    forecast = predictor.predict(track, horizon)          # (H, L, 3) -> (horizon, L, 3)
    forecasts = predictor.predict_batch(tracks, horizon)  # (B, H, L, 3) -> (B, horizon, L, 3)

``track[-1]`` is the position at the sensing instant t; ``forecast[k]`` is the
position at t + k + 1. Positions are metres in the area frame. Predictors are
stateless between calls: everything they use comes from the track (and, for
learned ones, from the fitted model).

A new predictor is one file with a subclass that implements
:meth:`Predictor._predict_batch`; input checking lives here, once.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class Predictor(ABC):
    """Forecasts UAV positions from sensed tracks."""

    #: registry name, e.g. ``"constant_velocity"``
    name: str = ""
    #: the shortest track the predictor accepts
    min_track_length: int = 2

    def predict(self, track: np.ndarray, horizon: int) -> np.ndarray:
        """Forecast one swarm. ``track``: (H, L, 3) m, H >= 2. Returns (horizon, L, 3) m."""
        track = np.asarray(track, dtype=float)
        if track.ndim != 3 or track.shape[-1] != 3:
            raise ValueError(f"track must have shape (H, L, 3), got {track.shape}")
        return self.predict_batch(track[None], horizon)[0]

    def predict_batch(self, tracks: np.ndarray, horizon: int) -> np.ndarray:
        """Forecast B swarms at once. ``tracks``: (B, H, L, 3) m. Returns (B, horizon, L, 3) m."""
        tracks = check_tracks(tracks, self.min_track_length)
        horizon = check_horizon(horizon)
        out = np.asarray(self._predict_batch(tracks, horizon), dtype=float)
        expected = (tracks.shape[0], horizon, tracks.shape[2], 3)
        if out.shape != expected:  # a bug in the implementation, not in the input
            raise RuntimeError(f"{type(self).__name__} returned shape {out.shape}, expected {expected}")
        return out

    @abstractmethod
    def _predict_batch(self, tracks: np.ndarray, horizon: int) -> np.ndarray:
        """Implementation: validated float tracks (B, H, L, 3) -> (B, horizon, L, 3)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


def check_tracks(tracks: np.ndarray, min_length: int = 2) -> np.ndarray:
    """Validate a (B, H, L, 3) batch of tracks; return it as float64."""
    arr = np.asarray(tracks)
    if arr.ndim != 4 or arr.shape[-1] != 3:
        raise ValueError(f"tracks must have shape (B, H, L, 3), got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"tracks must be numeric, got dtype {arr.dtype}")
    arr = arr.astype(float, copy=False)
    B, H, L, _ = arr.shape
    if B < 1 or L < 1:
        raise ValueError(f"tracks must hold at least one swarm and one UAV, got shape {arr.shape}")
    if H < min_length:
        raise ValueError(f"track length H must be at least {min_length}, got H={H} (tracks shape {arr.shape})")
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0].tolist()
        raise ValueError(f"tracks must be finite, found {arr[tuple(bad)]} at index {bad}")
    return arr


def check_horizon(horizon: int) -> int:
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
    return int(horizon)
