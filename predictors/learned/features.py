"""Heading-frame features and the constant-turn base shared by the learned predictors.

Every learned forecaster here (GKAE, KAE, GRU, Transformer) predicts a
*correction* to a constant-turn forecast, in each UAV's heading frame
(forward, left), from features that are themselves in heading frames. So the
forecasts are translation-invariant, rotate with a track rotated about the
vertical axis, and permuting the UAVs permutes them.

``constant_turn_base``
    the base forecast: the heading increment of the last two displacements,
    their mean speed and climb (the same model as
    ``ConstantTurn(fit_steps=2)``), flown forward.
``uav_features``
    per UAV, in its own heading frame: the last ``history`` displacements,
    the heading increments between them, speed and climb.
``pair_geometry``
    per ordered pair (ego l, other j), in l's heading frame: j's relative
    position and distance, relative heading.
``tracker_features``
    per UAV, for a model fed by the tracker (``NAME+tracker``): how well the
    tracker knows it (turn and position std, the swarm's sensing noise) and how
    its turn estimate changed since the previous instant (what one smoothed
    track cannot show). A model trained with them has ``state_features`` =
    :data:`STATE_FEATURES` in its config; rotation- and translation-invariant.
"""

from __future__ import annotations

import numpy as np

#: per-step displacements are divided by this (20 m/s * 0.1 s)
STEP_SCALE_M = 2.0
#: heading increments (rad/step) are multiplied by this (0.03 rad/step -> 0.3)
TURN_SCALE = 10.0
#: changes of the heading increment (rad/step^2) are multiplied by this and clipped to +-3
TURN_CHANGE_SCALE = 300.0


def wrap(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def headings(tracks: np.ndarray) -> np.ndarray:
    """Heading (rad) of each UAV's last displacement: (B, L)."""
    d = tracks[:, -1] - tracks[:, -2]
    return np.arctan2(d[..., 1], d[..., 0])


def constant_turn_base(tracks: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Constant speed, turn rate and climb: ((B, horizon, L, 3) m, heading (B, L) rad).

    The turn per step is the heading increment of the last two displacements,
    speed and climb their means (``ConstantTurn(fit_steps=2)``). Steps are
    summed in float32 (cheaper, and far below a metre off over a forecast), and
    added to the last position in float64 (float32 would round km coordinates).
    """
    d1 = tracks[:, -1] - tracks[:, -2]
    d0 = tracks[:, -2] - tracks[:, -3]
    theta = np.arctan2(d1[..., 1], d1[..., 0])
    omega = wrap(theta - np.arctan2(d0[..., 1], d0[..., 0]))
    speed = (0.5 * (np.hypot(d1[..., 0], d1[..., 1]) + np.hypot(d0[..., 0], d0[..., 1]))).astype(np.float32)
    k = np.arange(1, horizon + 1, dtype=np.float32)[None, :, None]
    ang = theta.astype(np.float32)[:, None] + k * omega.astype(np.float32)[:, None]
    step = np.empty(ang.shape + (3,), dtype=np.float32)
    np.cos(ang, out=step[..., 0])
    np.sin(ang, out=step[..., 1])
    step[..., :2] *= speed[:, None, :, None]
    step[..., 2] = 0.5 * (d1[:, None, :, 2] + d0[:, None, :, 2])
    return tracks[:, -1][:, None] + np.cumsum(step, axis=1), theta  # offsets float32, positions float64


def corrected_forecast(tracks: np.ndarray, corr: np.ndarray, scale_m: float, out: np.ndarray | None = None) -> np.ndarray:
    """The learned forecast, (B, horizon, L, 3) m float64: the constant-turn base of
    :func:`constant_turn_base` plus ``corr`` (B, horizon, L, 2) x ``scale_m``, both in each UAV's
    heading frame, rotated once (``add_from_heading_frame`` of the base, in fewer passes).

    In the heading frame the base after k steps is v sum_{j=1..k} e^{ij w}
    = v e^{i(k+1)w/2} sin(kw/2) / sin(w/2) (k v where w = 0): no cumulative sum. The work
    is laid out (B, L, horizon), so every elementwise pass runs along the horizon. ``out``: a
    (B, horizon, L, 3) float64 array to write into."""
    B, horizon, L, _ = corr.shape
    d1 = tracks[:, -1] - tracks[:, -2]
    d0 = tracks[:, -2] - tracks[:, -3]
    theta = np.arctan2(d1[..., 1], d1[..., 0])
    omega = wrap(theta - np.arctan2(d0[..., 1], d0[..., 0])).astype(np.float32)[..., None]  # (B, L, 1)
    speed = (0.5 * (np.hypot(d1[..., 0], d1[..., 1]) + np.hypot(d0[..., 0], d0[..., 1]))).astype(np.float32)[..., None]
    k = np.arange(1, horizon + 1, dtype=np.float32)
    straight = np.abs(omega) < 1e-6
    gain = speed / np.where(straight, np.float32(1.0), np.sin(0.5 * omega))  # v / sin(w/2)
    length = np.sin(k * (0.5 * omega))  # sin(kw/2), (B, L, horizon)
    length *= gain
    if straight.any():
        length = np.where(straight, k * speed, length)
    ang = (k + 1) * (0.5 * omega)
    c_l = corr.transpose(0, 2, 1, 3)  # (B, L, horizon, 2)
    scale = np.float32(scale_m)
    fwd = np.cos(ang)
    fwd *= length
    fwd += scale * c_l[..., 0]
    left = np.sin(ang, out=ang)
    left *= length
    left += scale * c_l[..., 1]
    c, s = np.cos(theta).astype(np.float32)[..., None], np.sin(theta).astype(np.float32)[..., None]
    last = tracks[:, -1][..., None]  # (B, L, 3, 1)
    out = np.empty((B, horizon, L, 3)) if out is None else out
    o = out.transpose(0, 2, 1, 3)  # (B, L, horizon, 3) view
    x = fwd * c
    x -= left * s
    np.add(x, last[:, :, 0], out=o[..., 0])
    fwd *= s
    left *= c
    fwd += left
    np.add(fwd, last[:, :, 1], out=o[..., 1])
    np.add(k * (0.5 * (d1[..., 2] + d0[..., 2]))[..., None], last[:, :, 2], out=o[..., 2])
    return out


def to_heading_frame(vec: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Planar parts of (B, K, L, >=2) vectors in each UAV's (forward, left) frame: (B, K, L, 2)."""
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    return np.stack([vec[..., 0] * c + vec[..., 1] * s, -vec[..., 0] * s + vec[..., 1] * c], -1)


def add_from_heading_frame(base: np.ndarray, corr: np.ndarray, theta: np.ndarray, scale_m: float) -> np.ndarray:
    """``base[..., :2] += R(theta) corr * scale_m`` in place; base (B, K, L, 3), corr (B, K, L, 2)."""
    c = (np.cos(theta) * scale_m).astype(base.dtype)[:, None]
    s = (np.sin(theta) * scale_m).astype(base.dtype)[:, None]
    cx, cy = corr[..., 0], corr[..., 1]
    base[..., 0] += cx * c - cy * s
    base[..., 1] += cx * s + cy * c
    return base


def num_uav_features(history: int, state_features: int = 0) -> int:
    return 4 * history - 2 + state_features


#: width of :func:`tracker_features`
STATE_FEATURES = 5


def check_state_features(n: int) -> int:
    """A config's ``state_features``: 0 (a model fed tracks alone) or STATE_FEATURES (and the tracker's state)."""
    if n not in (0, STATE_FEATURES):
        raise ValueError(f"state_features must be 0 or {STATE_FEATURES}, got {n!r}")
    return n


def tracker_features(turn: np.ndarray, turn_std: np.ndarray, position_std: np.ndarray, noise_std_m: np.ndarray,
                     previous_turn: np.ndarray | None) -> np.ndarray:
    """(B, L, STATE_FEATURES) float32 from a tracker's estimates at one instant: turn (B, L)
    rad/step and its std, position std (B, L) m, the swarm's sensing-noise std (B,) m, and the
    turn estimated at the previous instant (None, or NaN for a UAV, where there was none):
    log10 of the three stds (turn offset by 3), the turn change x 100 (clipped to +-3), and
    1 where no previous instant exists."""
    first = np.ones(turn.shape, dtype=bool) if previous_turn is None else ~np.isfinite(previous_turn)
    change = np.zeros(turn.shape) if previous_turn is None else np.where(first, 0.0, turn - np.nan_to_num(previous_turn))
    noise = np.broadcast_to(np.asarray(noise_std_m, dtype=float)[:, None], turn.shape)
    return np.stack([np.log10(np.maximum(turn_std, 1e-5)) + 3.0, np.log10(np.maximum(position_std, 1e-3)),
                     np.log10(np.maximum(noise, 1e-3)), np.clip(100.0 * change, -3.0, 3.0), first.astype(float)],
                    axis=-1).astype(np.float32)


def uav_features(tracks: np.ndarray, theta: np.ndarray, history: int) -> np.ndarray:
    """Each UAV's own motion in its heading frame: (B, L, 4 * history - 2) float32.

    The last ``history`` displacements (forward, left) / 2 m, the ``history - 1``
    heading increments between them x 10, climb per step / 2 m, and the
    ``history - 2`` changes of the heading increment x 300 (clipped to +-3):
    how the turn rate is changing, the first sign of steering.
    """
    disp = np.diff(tracks[:, -(history + 1):], axis=1)  # (B, h, L, 3)
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    fwd = (disp[..., 0] * c + disp[..., 1] * s) / STEP_SCALE_M
    left = (-disp[..., 0] * s + disp[..., 1] * c) / STEP_SCALE_M
    head = np.arctan2(disp[..., 1], disp[..., 0])
    increments = wrap(np.diff(head, axis=1))  # (B, h-1, L)
    changes = np.clip(np.diff(increments, axis=1) * TURN_CHANGE_SCALE, -3.0, 3.0)
    climb = disp[:, -1:, :, 2] / STEP_SCALE_M
    feats = np.concatenate([fwd, left, increments * TURN_SCALE, climb, changes], axis=1)  # (B, 4h - 2, L)
    return feats.transpose(0, 2, 1).astype(np.float32)


def num_pair_features(history: int, state_features: int = 0) -> int:
    """Width of a pair's input to the graph encoder: 5 geometry features and both UAVs' own features."""
    return 5 + 2 * num_uav_features(history, state_features)


def pair_geometry(tracks: np.ndarray, theta: np.ndarray, position_scale_m: float) -> np.ndarray:
    """(B, L_ego, L, 5) float32: for ego l and UAV j, in l's heading frame, j's relative
    position and distance / ``position_scale_m``, cos and sin of the relative heading.
    (The encoder appends both UAVs' own features.)"""
    last = tracks[:, -1]
    rel = last[:, None, :, :2] - last[:, :, None, :2]  # (B, ego, j, 2)
    c, s = np.cos(theta)[:, :, None], np.sin(theta)[:, :, None]
    rx = (rel[..., 0] * c + rel[..., 1] * s) / position_scale_m
    ry = (-rel[..., 0] * s + rel[..., 1] * c) / position_scale_m
    dth = theta[:, None, :] - theta[:, :, None]
    return np.stack([rx, ry, np.hypot(rx, ry), np.cos(dth), np.sin(dth)], -1).astype(np.float32)


def adjacency(positions: np.ndarray, distance_m: float) -> np.ndarray:
    """Neighbour rule: (B, L, L) float32, 1 where UAVs are within ``distance_m``, no self loops."""
    diff = positions[:, :, None, :2] - positions[:, None, :, :2]
    adj = ((diff**2).sum(-1) <= distance_m**2).astype(np.float32)
    idx = np.arange(positions.shape[1])
    adj[:, idx, idx] = 0.0
    return adj


#: sensing instants of turn estimates that :func:`turn_history_features` reads (this one included)
TURN_HISTORY = 6
#: width of :func:`turn_history_features`
HISTORY_FEATURES = 2


def turn_history_features(turns: np.ndarray) -> np.ndarray:
    """(B, L, HISTORY_FEATURES) float32 from the tracker's turn estimates (B, L, K) rad/step at the
    last K sensing instants, oldest first, NaN before a UAV's first: does its turn hold over many
    instants, which one instant's noisy change cannot tell. log10 of the median |change| between
    successive instants (rad/step, floored at 1e-5, + 3; 0 where no change exists yet: a first
    instant), and the number of changes / (K - 1). The median, not the mean: the tracker's first
    settling (one large change after a UAV's first instant) is not a manoeuvre."""
    d = np.abs(np.diff(np.asarray(turns, dtype=np.float64), axis=-1))  # (B, L, K-1), NaN where an end is missing
    n = np.isfinite(d).sum(-1)
    with np.errstate(all="ignore"):
        med = np.nanmedian(np.where(n[..., None] > 0, d, 0.0), axis=-1)
    drift = np.where(n > 0, np.log10(np.maximum(med, 1e-5)) + 3.0, 0.0)
    return np.stack([drift, n / max(d.shape[-1], 1)], -1).astype(np.float32)


class TrackerInput:
    """What a learned model is fed from a tracker at each sensing instant: the smoothed track of
    ``length`` positions its state implies and, ``with_state``, the :func:`tracker_features`
    (None otherwise), with ``with_history`` the :func:`turn_history_features` appended (read by a
    correction gate, never by a network). Remembers the last instants' turn estimates; :meth:`reset`
    at every episode."""

    def __init__(self, with_state: bool, with_history: bool = False):
        self.with_state = bool(with_state)
        self.with_history = bool(with_history) and self.with_state
        self.previous_turn: np.ndarray | None = None
        self.turns: list[np.ndarray] = []

    def reset(self) -> None:
        self.previous_turn = None
        self.turns = []

    def __call__(self, tracker, length: int) -> tuple[np.ndarray, np.ndarray | None]:
        state = tracker.state
        previous = self.previous_turn if self.previous_turn is not None and self.previous_turn.shape == state.turn.shape else None
        if previous is None:
            self.turns = []
        extra = None
        if self.with_state:
            extra = tracker_features(state.turn, state.turn_std, state.position_std, tracker.measurement_std_m, previous)
        self.previous_turn = state.turn.copy()
        self.turns = (self.turns + [state.turn.astype(np.float32)])[-TURN_HISTORY:]
        if self.with_history:
            extra = np.concatenate([extra, turn_history_features(history_window(self.turns))], -1)
        return state.track(length), extra


def history_window(turns: list[np.ndarray]) -> np.ndarray:
    """The last :data:`TURN_HISTORY` turn estimates (each (B, L)) as (B, L, TURN_HISTORY), NaN-padded in front."""
    pad = [np.full(turns[-1].shape, np.nan, np.float32)] * (TURN_HISTORY - len(turns))
    return np.stack(pad + list(turns[-TURN_HISTORY:]), -1)
