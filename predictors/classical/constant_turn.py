"""Coordinated-turn extrapolation: each UAV keeps its speed and turn rate.

The paper's swarm (docs/model.md section 2) moves each step by
``dt * v * (cos phi, sin phi)`` and turns by ``dt * omega``, so with a constant
turn rate the displacements rotate by a fixed angle ``delta = dt * omega`` per
step. Per UAV this predictor fits ``delta`` (a least-squares line through the
unwrapped displacement headings of the last ``fit_steps`` displacements) and the
speed (their mean length), then rolls the circle forward in closed form::

    x(t + n) = x(t) + s * e^{i a} * sum_{k=1..n} e^{i k delta}
             = x(t) + s * e^{i a} * e^{i (n+1) delta / 2} * sin(n delta / 2) / sin(delta / 2)

with ``a`` the heading of the last displacement. ``delta -> 0`` is the straight
line (the sum is n). Altitude follows the mean vertical displacement. The tiny
wind of the paper preset (1e-4 m per step) is ignored: it costs millimetres.
The fitted speed and turn are clipped to the predictor's
:class:`~predictors.tracking.limits.PhysicalLimits`, so no forecast breaks them.

Through ``sense`` (the env's path) the same constant turn is rolled forward from
the tracker's filtered position, velocity and turn rate, fused over every
sensing instant (:mod:`predictors.tracking.tracker`): the fit of one noisy 10-position
track cannot tell the turn rate.
"""

from __future__ import annotations

import numpy as np

from predictors.base import Predictor
from predictors.classical.constant_velocity import _tracker_option
from predictors.tracking.tracker import Tracker, TrackerConfig


class ConstantTurn(Predictor):
    """Constant speed and turn rate per UAV, fitted to its track.

    Args:
        fit_steps: how many of the track's last displacements the fit uses
            (at least 2; None: all of them). Fewer follow a changing turn rate
            sooner, more average out noise. The default 2 (the last heading
            increment) is the best on the noise-free validation windows of every
            preset; raise it for noisy tracks.
        tracker: the tracker settings used through :meth:`sense` (True: the defaults;
            False or None: forecast from the sensed tracks as they are).

    Shapes:
        tracks (B, H, L, 3) m, H >= 3 -> (B, horizon, L, 3) m.
    """

    name = "constant_turn"
    min_track_length = 3  # two displacements give one heading increment

    def __init__(self, fit_steps: int | None = 2, tracker: TrackerConfig | bool | None = True):
        self.tracker_config = _tracker_option(tracker)
        if fit_steps is not None and (isinstance(fit_steps, bool) or not isinstance(fit_steps, (int, np.integer)) or fit_steps < 2):
            raise ValueError(f"fit_steps must be an integer >= 2 or None, got {fit_steps!r}")
        self.fit_steps = None if fit_steps is None else int(fit_steps)

    def turn_rates(self, tracks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fitted (speed m/step, turn angle rad/step, last heading rad), each (B, L), for validated tracks."""
        steps = np.diff(tracks, axis=1)  # (B, H-1, L, 3)
        if self.fit_steps is not None:
            steps = steps[:, -self.fit_steps:]
        planar = steps[..., 0] + 1j * steps[..., 1]  # (B, n, L)
        increments = np.angle(planar[:, 1:] * np.conj(planar[:, :-1]))  # wrapped to (-pi, pi]
        headings = np.concatenate([np.zeros_like(increments[:, :1]), np.cumsum(increments, axis=1)], axis=1)
        k = np.arange(headings.shape[1], dtype=float)
        k_centred = (k - k.mean())[None, :, None]
        delta = (k_centred * headings).sum(axis=1) / (k_centred**2).sum()
        speed = np.abs(planar).mean(axis=1)
        limits = self.bounds
        delta = np.clip(delta, -limits.max_turn_rad, limits.max_turn_rad)
        return speed, delta, np.angle(planar[:, -1])

    def _predict_batch(self, tracks: np.ndarray, horizon: int) -> np.ndarray:
        speed, delta, heading = self.turn_rates(tracks)
        n = np.arange(1, horizon + 1, dtype=float)[None, :, None]  # (1, horizon, 1)
        d = delta[:, None, :]  # (B, 1, L)
        half = np.sin(d / 2.0)
        straight = np.abs(half) < 1e-12
        ratio = np.where(straight, n, np.sin(n * d / 2.0) / np.where(straight, 1.0, half))
        arc = np.exp(1j * (heading[:, None, :] + (n + 1.0) * d / 2.0)) * ratio  # sum_k e^{i(a + k delta)}
        climb = np.diff(tracks[..., 2], axis=1)
        if self.fit_steps is not None:
            climb = climb[:, -self.fit_steps:]
        climb = climb.mean(axis=1)
        # 3-D speed within the bound: shrink the horizontal speed and the climb alike
        scale = np.minimum(1.0, self.bounds.max_step_m / np.maximum(np.hypot(speed, climb), 1e-300))
        speed, climb = speed * scale, climb * scale
        offset = speed[:, None, :] * arc  # (B, horizon, L) complex metres
        last = tracks[:, -1]  # (B, L, 3)
        out = np.empty((tracks.shape[0], horizon, tracks.shape[2], 3))
        out[..., 0] = last[:, None, :, 0] + offset.real
        out[..., 1] = last[:, None, :, 1] + offset.imag
        out[..., 2] = last[:, None, :, 2] + n * climb[:, None, :]
        return out

    def _forecast_tracked(self, tracker: Tracker, track_length: int, horizon: int) -> np.ndarray:
        # one bounded circle per UAV is within the bounds; a mixture of circles is checked
        out = tracker.forecast(horizon)
        return self._limit(tracker.state.position[:, None], out, rows=tracker.broad.any(axis=1))

    def __repr__(self) -> str:
        return f"ConstantTurn(fit_steps={self.fit_steps}, tracker={self.tracker_config is not None})"
