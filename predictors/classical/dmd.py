"""Delay-coordinate DMD: the linear Koopman baseline, fitted by least squares.

Each UAV's state at step t is its last ``delays`` displacements, newest first,

    x_t = [d_t, d_{t-1}, ..., d_{t-delays+1}] in R^{3 delays},   d_t = p_t - p_{t-1} (m),

and one linear operator ``A``, shared by all UAVs, advances it: ``x_{t+1} = A x_t``.
``A`` is the least-squares fit over every consecutive pair of states in the
training data (exact DMD on delay coordinates, Hankel-DMD). A forecast rolls
``A`` forward from the track's last state and sums the displacements. The
constant turn of the paper preset is linear in these coordinates (``d_{t+1} =
R(dt omega) d_t``), so with one shared turn rate DMD can learn it exactly; a
swarm with many rates gets one compromise operator.

The estimator contract follows PyKoopman: ``__init__`` only stores arguments,
:meth:`DelayDMD.fit` learns, fitted attributes end in ``_``, and forecasting
an unfitted model raises :class:`NotFittedError`. ``predictors.get("dmd")``
returns :meth:`DelayDMD.load_default`, the shipped operator, fitted on a small
deterministic training set (:func:`predictors.training.windows.fit_default_dmd` rebuilds it).

A linear operator fitted to clean flights amplifies noise: rolled forward from a
noisy track it can run off at kilometres per step. Every forecast is therefore
checked against :class:`~predictors.tracking.limits.PhysicalLimits`; a UAV forecast that
implies a speed above 1.5x the UAV speed or a sharper turn than the scenario
allows falls back to the constant turn fitted to all of the track's
displacements (within the same bounds). ``limited_forecasts`` counts the UAV
forecasts that fell back since construction and ``last_limited`` flags those
of the last call; nothing is printed. Through ``sense`` (the env's path) DMD
forecasts from the tracker's smoothed track (:mod:`predictors.tracking.tracker`).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from predictors.base import Predictor, check_horizon
from predictors.classical.constant_turn import ConstantTurn
from predictors.classical.constant_velocity import _tracker_option
from predictors.tracking.limits import PhysicalLimits
from predictors.tracking.tracker import TrackerConfig


DEFAULT_PATH = Path(__file__).resolve().parents[1] / "models" / "dmd.json"
FILE_FORMAT = "covert-uav-dmd-1"


def _digest(body: dict) -> str:
    return hashlib.sha256(json.dumps({k: v for k, v in body.items() if k != "sha256"}, sort_keys=True).encode()).hexdigest()


class NotFittedError(ValueError, AttributeError):
    """A model was used before :meth:`fit` (as scikit-learn's, a ValueError and an AttributeError)."""


class DelayDMD(Predictor):
    """Linear operator on delay coordinates of each UAV's displacements.

    Args:
        delays: displacements per state (>= 1); the track needs ``delays + 1`` positions.
            The default 9 uses all of the default 10-position track; on the
            validation windows longer delays forecast better on "paper" and "flocking".
        ridge: Tikhonov weight on ``A`` in the least-squares fit (>= 0; 0 is plain
            minimum-norm least squares).
        tracker: the tracker settings used through :meth:`sense` (True: the defaults;
            False or None: forecast from the sensed tracks as they are).

    Fitted attributes:
        operator_ (3 delays, 3 delays): ``A``. eigenvalues_: its eigenvalues.
        n_pairs_: number of state pairs ``(x_t, x_{t+1})`` fitted.

    Shapes:
        tracks (B, H, L, 3) m, H >= delays + 1 -> (B, horizon, L, 3) m.
    """

    name = "dmd"

    def __init__(self, delays: int = 9, ridge: float = 0.0, tracker: TrackerConfig | bool | None = True):
        self.delays = delays
        self.ridge = ridge
        self.tracker_config = _tracker_option(tracker)

    @property
    def min_track_length(self) -> int:
        return int(self.delays) + 1

    # --- fitting --------------------------------------------------------------------

    def fit(self, data) -> "DelayDMD":
        """Fit ``A`` to positions: a (T, L, 3) trajectory, a (M, H, L, 3) batch of
        tracks, a list of either, or a :class:`predictors.training.windows.Windows` (tracks
        followed by their futures). Returns self."""
        self._check_arguments()
        sequences = _as_sequences(data)
        xs, ys = [], []
        for seq in sequences:  # (M, T, L, 3)
            if seq.shape[1] < self.delays + 2:
                raise ValueError(
                    f"fit data must hold at least delays + 2 = {self.delays + 2} positions per sequence, "
                    f"got {seq.shape[1]} (shape {seq.shape})"
                )
            states = self._states(seq)  # (M, T - delays, L, 3 delays)
            xs.append(np.moveaxis(states[:, :-1], 2, 1).reshape(-1, states.shape[-1]))
            ys.append(np.moveaxis(states[:, 1:], 2, 1).reshape(-1, states.shape[-1]))
        x, y = np.concatenate(xs), np.concatenate(ys)
        if self.ridge > 0:
            gram = x.T @ x + self.ridge * np.eye(x.shape[1])
            a_t = np.linalg.solve(gram, x.T @ y)
        else:
            a_t = np.linalg.lstsq(x, y, rcond=None)[0]
        self.operator_ = a_t.T
        self.eigenvalues_ = np.linalg.eigvals(self.operator_)
        self.n_pairs_ = len(x)
        return self

    @classmethod
    def load_default(cls, **options) -> "DelayDMD":
        """The shipped model (``predictors/models/dmd.json``): ``delays=9``, no ridge, fitted
        on 3 train-split flights (1200 steps) each of the "paper" and "flocking" presets,
        cut into disjoint 90-step windows (:func:`fit_default`, which rebuilds it)."""
        return cls.load(DEFAULT_PATH, **options)

    def save(self, path: str | Path) -> Path:
        """Write the fitted operator as JSON (exact: floats as their shortest repr), atomically,
        with a SHA-256 of its contents."""
        body = {"format": FILE_FORMAT, "delays": int(self.delays), "ridge": float(self.ridge),
                "n_pairs": int(self.n_pairs_), "operator": self._fitted_operator().tolist()}
        body["sha256"] = _digest(body)
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(body))
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: str | Path, **options) -> "DelayDMD":
        """A model written by :meth:`save`; anything else, or a file whose contents do not
        match their digest, is a ValueError naming the file. ``options``: e.g. ``tracker``."""
        path = Path(path)
        try:
            body = json.loads(path.read_text())
            ok = isinstance(body, dict) and body.get("format") == FILE_FORMAT and body.get("sha256") == _digest(body)
        except (OSError, ValueError) as err:
            raise ValueError(f"{path}: not a readable DMD model file ({type(err).__name__}: {err})") from None
        if not ok:
            raise ValueError(f"{path}: not a {FILE_FORMAT} file, or its contents do not match their sha256")
        for key in ("delays", "ridge"):
            if key in options and options[key] != body[key]:
                raise ValueError(f"{key}={options[key]!r} differs from the model file's {body[key]!r} ({path}); fit a new model instead")
            options.pop(key, None)
        model = cls(delays=body["delays"], ridge=body["ridge"], **options)
        model._check_arguments()
        operator = np.asarray(body["operator"], dtype=float)
        if operator.shape != (3 * model.delays, 3 * model.delays) or not np.isfinite(operator).all():
            raise ValueError(f"{path}: operator of shape {operator.shape} for delays={model.delays}, or not finite")
        model.operator_, model.n_pairs_ = operator, int(body["n_pairs"])
        model.eigenvalues_ = np.linalg.eigvals(operator)
        return model

    # --- forecasting ----------------------------------------------------------------

    def simulate(self, x0: np.ndarray, n_steps: int) -> np.ndarray:
        """Roll states forward: ``x0`` (N, 3 delays) -> (N, n_steps, 3 delays), ``x_{k+1} = A x_k``."""
        a = self._fitted_operator()
        n_steps = check_horizon(n_steps)
        x0 = np.asarray(x0, dtype=float)
        if x0.ndim != 2 or x0.shape[1] != a.shape[0]:
            raise ValueError(f"x0 must have shape (N, {a.shape[0]}), got {x0.shape}")
        out = np.empty((x0.shape[0], n_steps, a.shape[0]))
        x = x0
        for k in range(n_steps):
            x = x @ a.T
            out[:, k] = x
        return out

    def _predict_batch(self, tracks: np.ndarray, horizon: int) -> np.ndarray:
        self._fitted_operator()
        B, _, L, _ = tracks.shape
        x0 = self._states(tracks[:, -(self.delays + 1):])[:, -1]  # (B, L, 3 delays)
        states = self.simulate(x0.reshape(B * L, -1), horizon)  # (B L, horizon, 3 delays)
        steps = states[..., :3].reshape(B, L, horizon, 3).transpose(0, 2, 1, 3)
        return tracks[:, -1][:, None] + np.cumsum(steps, axis=1)

    def _within_limits(self, tracks: np.ndarray, forecast: np.ndarray, limits: PhysicalLimits) -> np.ndarray:
        """The fallback for forecasts beyond the bounds: the bounded constant turn of the whole track."""
        fallback = ConstantTurn(fit_steps=None, tracker=False)
        fallback.limits = limits
        return fallback._predict_batch(tracks, forecast.shape[1])

    # --- helpers --------------------------------------------------------------------

    def _states(self, positions: np.ndarray) -> np.ndarray:
        """Delay states (M, T - delays, L, 3 delays) of positions (M, T, L, 3), newest displacement first."""
        d = np.diff(positions, axis=1)  # (M, T-1, L, 3)
        n = d.shape[1] - self.delays + 1
        lagged = [d[:, self.delays - 1 - j: self.delays - 1 - j + n] for j in range(self.delays)]
        return np.concatenate(lagged, axis=-1)

    def _fitted_operator(self) -> np.ndarray:
        if not hasattr(self, "operator_"):
            raise NotFittedError(
                f"this {type(self).__name__} is not fitted yet: call fit(trajectories) first, "
                f"or use DelayDMD.load_default() / predictors.get('dmd')"
            )
        return self.operator_

    def _check_arguments(self) -> None:
        if isinstance(self.delays, bool) or not isinstance(self.delays, (int, np.integer)) or self.delays < 1:
            raise ValueError(f"delays must be an integer >= 1, got {self.delays!r}")
        if isinstance(self.ridge, bool) or not isinstance(self.ridge, (int, float)) or not (self.ridge >= 0):
            raise ValueError(f"ridge must be a number >= 0, got {self.ridge!r}")

    def __repr__(self) -> str:
        fitted = f", fitted on {self.n_pairs_} pairs" if hasattr(self, "operator_") else ", not fitted"
        return f"DelayDMD(delays={self.delays}, ridge={self.ridge}{fitted})"


def _as_sequences(data) -> list[np.ndarray]:
    """Fit data as a list of (M, T, L, 3) float arrays, checked."""
    if hasattr(data, "tracks") and hasattr(data, "futures"):
        data = [np.concatenate([data.tracks, data.futures], axis=1)]
    elif isinstance(data, np.ndarray):
        data = [data]
    elif isinstance(data, Sequence) and data and all(hasattr(d, "tracks") for d in data):
        data = [np.concatenate([d.tracks, d.futures], axis=1) for d in data]
    elif not isinstance(data, Sequence) or not data:
        raise ValueError(f"fit data must be an array, a Windows or a non-empty list of them, got {type(data).__name__}")
    out = []
    for i, seq in enumerate(data):
        seq = np.asarray(seq, dtype=float)
        if seq.ndim == 3:
            seq = seq[None]
        if seq.ndim != 4 or seq.shape[-1] != 3:
            raise ValueError(f"fit data item {i} must have shape (T, L, 3) or (M, T, L, 3), got {seq.shape}")
        if not np.isfinite(seq).all():
            raise ValueError(f"fit data item {i} must be finite, found {np.count_nonzero(~np.isfinite(seq))} NaN/inf values")
        out.append(seq)
    return out
