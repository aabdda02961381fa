"""A learned gate that lets a forecaster's correction vanish where constant turn is right.

Every learned forecaster here is constant turn plus a correction
(:mod:`predictors.learned.base`). Where constant turn is already the true model
(UAVs that hold their turn rates) the best correction is zero, but a network
trained on a family where most members need one keeps a small one everywhere,
and on a swarm whose UAVs keep steady turns it only adds error. The gate
multiplies each UAV's whole correction by ``g`` in [0, 1]:

    forecast = constant turn + g * correction,  g = sigmoid(a(z)),  z = (f - mean) / scale

where ``f`` are :func:`gate_features` of that UAV (does its turn rate hold
steady: the spread and change of the heading increments along its track, the
change of the tracker's turn estimate since the previous sensing instant, how
well the tracker knows it; how near its nearest neighbour is) and ``a`` is a
linear map, or one tanh layer and a linear map. With g = 0 the forecast is the
constant-turn base exactly. The gate is fitted with the network frozen
(:mod:`predictors.training.gate_fit`) and stored in the model file
(:mod:`predictors.learned.fileio`); a file without one forecasts ungated.
Features are rotation-, translation- and permutation-invariant, so the gated
forecast keeps the network's equivariances.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from predictors.learned.features import HISTORY_FEATURES, STATE_FEATURES

#: the gate's inputs, in order: computed from the track (all models) ...
TRACK_FEATURES = ("turn", "turn_spread", "turn_change", "speed_spread", "nearest")
#: ... and from the tracker features (models fed by the tracker, ``state_features`` > 0)
STATE_GATE_FEATURES = ("turn_std", "position_std", "noise_std", "turn_change_since", "first_instant")
#: ... and, for a gate fitted with them, the turn history over the last sensing instants
#: (:func:`predictors.learned.features.turn_history_features`)
HISTORY_GATE_FEATURES = ("turn_drift", "history_instants")
#: the feature sets a gate may read
FEATURE_SETS = (TRACK_FEATURES, TRACK_FEATURES + STATE_GATE_FEATURES, TRACK_FEATURES + STATE_GATE_FEATURES + HISTORY_GATE_FEATURES)
GATE_FORMAT = "covert-uav-correction-gate-v1"


#: "numba": the track features from :mod:`predictors.learned._gate_kernel` (numpy where numba is missing)
BACKEND = "numba"
_kernel: list = []


def _compiled():
    """The compiled kernel, or None where numba cannot be imported (the numpy reference runs)."""
    if not _kernel:
        try:
            from predictors.learned._gate_kernel import track_features

            _kernel.append(track_features)
        except ImportError:
            _kernel.append(None)
    return _kernel[0]


def gate_features(tracks: np.ndarray, state: np.ndarray | None = None, backend: str | None = None,
                  history: np.ndarray | None = None) -> tuple[np.ndarray, tuple[str, ...]]:
    """:func:`gate_features_numpy`, with the track part compiled (``backend`` "numba", None: :data:`BACKEND`);
    ``history`` (B, L, HISTORY_FEATURES): turn-history features appended as they are."""
    if history is not None:
        if state is None:
            raise ValueError("history features come with the tracker features: state is None")
        feats, names = gate_features(tracks, state, backend)
        return np.concatenate([feats, np.asarray(history, np.float32)], -1), names + HISTORY_GATE_FEATURES
    kernel = _compiled() if (backend or BACKEND) == "numba" and tracks.shape[1] >= 4 else None
    if kernel is None:
        return gate_features_numpy(tracks, state)
    n = len(TRACK_FEATURES) + (0 if state is None else len(STATE_GATE_FEATURES))
    out = np.empty(tracks.shape[:1] + tracks.shape[2:3] + (n,), np.float32)
    track_part = np.empty(tracks.shape[:1] + tracks.shape[2:3] + (len(TRACK_FEATURES),), np.float32)
    kernel(np.ascontiguousarray(tracks, dtype=np.float64), track_part)
    out[..., : len(TRACK_FEATURES)] = track_part
    names = TRACK_FEATURES
    if state is not None:
        s = np.asarray(state, dtype=np.float32)
        out[..., 5:8] = s[..., :3]
        np.abs(s[..., 3], out=out[..., 8])
        out[..., 9] = s[..., 4]
        names = names + STATE_GATE_FEATURES
    return out, names


def gate_features_numpy(tracks: np.ndarray, state: np.ndarray | None = None) -> tuple[np.ndarray, tuple[str, ...]]:
    """Per UAV, (B, L, F) float32 and their names: from ``tracks`` (B, H, L, 3) m (H >= 4), |mean
    heading increment| x 10, log10 of the spread (std) and of the mean absolute change of the heading
    increments (rad/step, floored at 1e-5, + 3), log10 of the relative spread of the step lengths
    (floored at 1e-5, + 3), log10 of the nearest other UAV's distance / 100 m (in [-1, 2]); with
    ``state`` (B, L, STATE_FEATURES), the tracker features as they are, but the turn change's
    magnitude (its sign says nothing about steadiness)."""
    d = np.diff(tracks[..., :2], axis=1).astype(np.float32)  # (B, H-1, L, 2), differences in float64 first
    dx, dy = d[..., 0], d[..., 1]
    a, b = slice(None, -1), slice(1, None)
    inc = np.arctan2(dx[:, a] * dy[:, b] - dy[:, a] * dx[:, b], dx[:, a] * dx[:, b] + dy[:, a] * dy[:, b])  # (B, H-2, L)
    step = np.sqrt(dx * dx + dy * dy)
    n_inc, n_step = inc.shape[1], step.shape[1]
    mean_inc = inc.sum(1) / n_inc
    mean_step = step.sum(1) / n_step
    dev_inc = inc - mean_inc[:, None]  # two passes: a one-pass variance cancels in float32
    dev_step = step - mean_step[:, None]
    raw = np.stack([np.sqrt((dev_inc * dev_inc).sum(1) / n_inc), np.abs(np.diff(inc, axis=1)).sum(1) / (n_inc - 1),
                    np.sqrt((dev_step * dev_step).sum(1) / n_step) / np.maximum(mean_step, 1e-6)], -1)  # (B, L, 3)
    logs = np.log10(np.maximum(raw, np.float32(1e-5))) + np.float32(3.0)
    L = tracks.shape[2]
    if L > 1:
        last = tracks[:, -1, :, :2]
        rel = last[:, None] - last[:, :, None]  # (B, L, L, 2)
        dist2 = (rel * rel).sum(-1)
        dist2[:, np.arange(L), np.arange(L)] = np.inf
        nearest = np.clip(0.5 * np.log10(np.maximum(dist2.min(-1), 100.0)) - 2.0, -1.0, 2.0)
    else:
        nearest = np.full(tracks.shape[:1] + (1,), 2.0)
    cols = [np.abs(mean_inc) * np.float32(10.0), logs[..., 0], logs[..., 1], logs[..., 2], nearest.astype(np.float32)]
    names = TRACK_FEATURES
    if state is not None:
        s = np.asarray(state, dtype=np.float32)
        cols += [s[..., 0], s[..., 1], s[..., 2], np.abs(s[..., 3]), s[..., 4]]
        names = names + STATE_GATE_FEATURES
    return np.stack(cols, -1).astype(np.float32, copy=False), names


@dataclass(frozen=True)
class CorrectionGate:
    """g = sigmoid(a((f - mean) / scale)) per UAV: ``layers`` a list of (W (in, out), b (out,)) float32,
    tanh between them; the last has one output. ``features``: the names of :func:`gate_features` it
    reads (all of them, for a model fed tracks alone or by the tracker). ``info``: how it was fitted."""

    features: tuple[str, ...]
    mean: np.ndarray
    scale: np.ndarray
    layers: tuple[tuple[np.ndarray, np.ndarray], ...]
    info: dict[str, Any]

    def __post_init__(self) -> None:
        n = len(self.features)
        if self.features not in FEATURE_SETS:
            raise ValueError(f"gate features must be {TRACK_FEATURES} (+ {STATE_GATE_FEATURES} (+ {HISTORY_GATE_FEATURES})), "
                             f"got {self.features}")
        if np.shape(self.mean) != (n,) or np.shape(self.scale) != (n,) or not (np.asarray(self.scale) > 0).all():
            raise ValueError(f"gate mean and scale must be ({n},) with scale > 0, got {np.shape(self.mean)}, {np.shape(self.scale)}")
        width = n
        for i, (W, b) in enumerate(self.layers):
            if np.shape(W) != (width, np.shape(b)[0] if np.ndim(b) == 1 else -1):
                raise ValueError(f"gate layer {i}: weight {np.shape(W)} and bias {np.shape(b)} do not chain from width {width}")
            width = np.shape(W)[1]
        if not self.layers or width != 1:
            raise ValueError(f"the gate's last layer must have one output, got {width if self.layers else 'no layers'}")
        for arr in [self.mean, self.scale] + [a for layer in self.layers for a in layer]:
            if not np.isfinite(arr).all():
                raise ValueError("gate parameters hold NaN or infinite values")

    @property
    def reads_state(self) -> bool:
        return len(self.features) > len(TRACK_FEATURES)

    @property
    def reads_history(self) -> bool:
        return len(self.features) == len(FEATURE_SETS[2])

    def logit(self, feats: np.ndarray) -> np.ndarray:
        """a(z) for features (..., F): (...)."""
        y = (feats - self.mean.astype(np.float32)) / self.scale.astype(np.float32)
        for i, (W, b) in enumerate(self.layers):
            y = y @ W + b
            if i < len(self.layers) - 1:
                np.tanh(y, out=y)
        return y[..., 0]

    @functools.cached_property
    def _folded(self) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        """``layers`` with the standardisation folded into the first (inference: one pass less)."""
        (W, b), rest = self.layers[0], self.layers[1:]
        inv = (1.0 / self.scale.astype(np.float64))[:, None]
        W1 = (W.astype(np.float64) * inv).astype(np.float32)
        b1 = (b.astype(np.float64) - (self.mean.astype(np.float64)[:, None] * inv * W.astype(np.float64)).sum(0)).astype(np.float32)
        return ((W1, b1),) + tuple(rest)

    def __call__(self, tracks: np.ndarray, state: np.ndarray | None = None, history: np.ndarray | None = None) -> np.ndarray:
        """g (B, L) in [0, 1] for tracks (B, H, L, 3) and, for a gate that reads them, tracker features
        (B, L, STATE_FEATURES) and turn-history features (B, L, HISTORY_FEATURES)."""
        if self.reads_state and state is None:
            raise ValueError("this gate reads tracker features: state (B, L, STATE_FEATURES) is needed")
        if self.reads_history and (history is None or np.shape(history)[-1] != HISTORY_FEATURES):
            raise ValueError(f"this gate reads turn-history features: history (B, L, {HISTORY_FEATURES}) is needed, got "
                             f"{None if history is None else np.shape(history)}")
        y, _ = gate_features(tracks, state if self.reads_state else None, history=history if self.reads_history else None)
        layers = self._folded
        for i, (W, b) in enumerate(layers):
            y = y @ W
            y += b
            if i < len(layers) - 1:
                np.tanh(y, out=y)
        y = y[..., 0]
        with np.errstate(over="ignore"):
            np.negative(y, out=y)
            np.exp(y, out=y)
            y += np.float32(1.0)
            return np.reciprocal(y, out=y)

    # -- stored form (plain lists: covered by the model file's checksum) ------

    def to_dict(self) -> dict[str, Any]:
        return {"format": GATE_FORMAT, "features": list(self.features), "mean": np.asarray(self.mean, float).tolist(),
                "scale": np.asarray(self.scale, float).tolist(),
                "layers": [[np.asarray(W, float).tolist(), np.asarray(b, float).tolist()] for W, b in self.layers],
                "info": dict(self.info)}

    @classmethod
    def from_dict(cls, d: Any) -> "CorrectionGate":
        if not isinstance(d, dict) or d.get("format") != GATE_FORMAT:
            raise ValueError(f"not a {GATE_FORMAT} gate")
        try:
            f32 = lambda v: np.asarray(v, dtype=np.float32)  # noqa: E731
            return cls(tuple(d["features"]), f32(d["mean"]), f32(d["scale"]),
                       tuple((f32(W), f32(b)) for W, b in d["layers"]), dict(d.get("info", {})))
        except (KeyError, TypeError) as err:
            raise ValueError(f"malformed gate ({type(err).__name__}: {err})") from None


def check_gate_for(gate: CorrectionGate | None, state_features: int) -> CorrectionGate | None:
    """A gate fits a model if it reads tracker features exactly when the model does."""
    if gate is not None and gate.reads_state != bool(state_features):
        raise ValueError(f"the gate {'reads' if gate.reads_state else 'does not read'} tracker features but the model has "
                         f"state_features={state_features} (expected {STATE_FEATURES if gate.reads_state else 0})")
    return gate
