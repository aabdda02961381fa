"""The clean-track blend: a clean-track learned forecast moved toward constant turn or the straight
line by how well the UAV's last interval kept one turn, read from the sensed tracks alone.

On perfect sensing the clean-track model forecasts from each instant's track of positions and
keeps no memory, so it cannot tell a UAV that has held one turn for a whole interval (constant
turn's case) from one that has just changed it (where constant turn extrapolates a turn that is
gone). The tracked models read that from the tracker's track consistency
(:mod:`predictors.learned.consistency_blend`); here the cue is plainer, since the positions are
exact: the *turn miss* c of a UAV is how far the constant-turn extrapolation of its previous
sensed track, carried to now, misses its newest sensed position (m), scaled to a reference
interval of ``reference_steps`` by (reference / steps)^2, the growth of a miss caused by a
change of turn rate. From a UAV's second sensing instant on, the blend forecasts, per horizon step k,

    l + a_k(c) (m - l) + b_k(c) (s - l)

with l the learned forecast, m constant turn and s the straight line (the registry's
``constant_turn`` and ``constant_velocity``, from the same track), and the gains fitted on the
family's clean sensed flights per bin of c (:mod:`predictors.training.clean_blend`), then held to
the physical bounds like any forecast. A first sight keeps the learned forecast. The gains are
indexed by the step of the forecast from the UAV's newest track, so a UAV coasting through missed
instants (which perfect sensing does not have) takes them from the step its track ended.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from covert_env.validation import MAX_HORIZON_STEPS
from predictors.learned.consistency_blend import CT_GAIN_RANGE, CV_GAIN_RANGE, mixed_forecast


@dataclass(frozen=True)
class CleanTrackBlend:
    """Fitted gains: ``edges`` (E,) bin edges of the turn miss (m, increasing), ``ct_gain`` and
    ``cv_gain`` (E + 1, K) per bin and horizon step (past step K the last gain holds), and the
    ``reference_steps`` the miss is scaled to."""

    edges: np.ndarray
    ct_gain: np.ndarray
    cv_gain: np.ndarray
    reference_steps: int = 80

    def __post_init__(self) -> None:
        edges, ct, cv = (np.asarray(getattr(self, k), float) for k in ("edges", "ct_gain", "cv_gain"))
        if edges.ndim != 1 or not np.isfinite(edges).all() or (np.diff(edges) < 0).any():
            raise ValueError(f"edges must be 1-D finite non-decreasing bin edges (m), got {self.edges!r}")
        for name, g, (lo, hi) in (("ct_gain", ct, CT_GAIN_RANGE), ("cv_gain", cv, CV_GAIN_RANGE)):
            if g.ndim != 2 or g.shape[0] != edges.size + 1 or g.shape[1] == 0 or not np.isfinite(g).all():
                raise ValueError(f"{name} must have shape ({edges.size + 1}, horizon) with finite gains, got shape {g.shape}")
            if (g < lo - 1e-12).any() or (g > hi + 1e-12).any():
                raise ValueError(f"{name} must lie in [{lo}, {hi}], got values in [{g.min():.3g}, {g.max():.3g}]")
        if isinstance(self.reference_steps, bool) or not isinstance(self.reference_steps, (int, np.integer)) \
                or not 1 <= int(self.reference_steps) <= MAX_HORIZON_STEPS:
            raise ValueError(f"reference_steps must be an integer in 1 .. {MAX_HORIZON_STEPS}, got {self.reference_steps!r}")
        for name, value in (("edges", edges), ("ct_gain", ct), ("cv_gain", cv), ("reference_steps", int(self.reference_steps))):
            object.__setattr__(self, name, value)

    @classmethod
    def from_info(cls, info: dict[str, Any] | None) -> "CleanTrackBlend | None":
        """The blend stored in a model file's info (``clean_blend``), or None."""
        if info is None:
            return None
        return cls(*(np.asarray(info[k], float) for k in ("edges", "ct_gain", "cv_gain")),
                   reference_steps=int(info["reference_steps"]))

    def to_info(self) -> dict[str, Any]:
        return {**{k: np.round(getattr(self, k), 6).tolist() for k in ("edges", "ct_gain", "cv_gain")},
                "reference_steps": self.reference_steps}

    def gains(self, miss: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        """(a, b), each (B, horizon, L), for the turn misses (B, L); 0 where the miss is NaN."""
        c = np.asarray(miss, float)
        bins = (np.nan_to_num(c, nan=-np.inf)[..., None] >= self.edges).sum(-1)  # np.digitize
        steps = np.minimum(np.arange(horizon), self.ct_gain.shape[1] - 1)
        finite = np.isfinite(c)[..., None]
        a = np.where(finite, self.ct_gain[bins][..., steps], 0.0)
        b = np.where(finite, self.cv_gain[bins][..., steps], 0.0)
        return np.moveaxis(a, -1, 1), np.moveaxis(b, -1, 1)

    def apply(self, learned: np.ndarray, turn: np.ndarray, straight: np.ndarray, miss: np.ndarray) -> np.ndarray:
        """The blended forecast (B, horizon, L, 3) from the learned, constant-turn and straight forecasts."""
        a, b = self.gains(miss, learned.shape[1])
        return mixed_forecast(learned, np.array(turn, dtype=float), np.array(straight, dtype=float), a[..., None], b[..., None])


def turn_miss(turn: Any, previous: np.ndarray, steps: np.ndarray, newest: np.ndarray, reference_steps: int) -> np.ndarray:
    """(B, L) m: how far ``turn`` (a constant-turn predictor) extrapolating each UAV's ``previous``
    track (B, H, L, 3) by ``steps`` (B, L) misses its ``newest`` position (B, L, 3), times
    (reference_steps / steps)^2; NaN where ``steps`` is below 1 or beyond MAX_HORIZON_STEPS."""
    steps = np.asarray(steps, dtype=int)
    ok = (steps >= 1) & (steps <= MAX_HORIZON_STEPS)
    out = np.full(steps.shape, np.nan)
    if not ok.any():
        return out
    rows = ok.any(axis=1)
    far = turn.predict_batch(previous[rows], int(steps[ok].max()))  # (b, K, L, 3)
    at = np.clip(steps[rows] - 1, 0, far.shape[1] - 1)
    there = np.take_along_axis(far, at[:, None, :, None], axis=1)[:, 0]  # (b, L, 3)
    miss = np.linalg.norm(there - newest[rows], axis=-1) * (reference_steps / np.maximum(steps[rows], 1)) ** 2
    out[rows] = np.where(ok[rows], miss, np.nan)
    return out
