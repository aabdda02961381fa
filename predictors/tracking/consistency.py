"""How well the earlier instants explain a new track: the tracker's track consistency.

At a UAV's second and later sensing instants the tracker predicts the new track from the
earlier ones (its bank of constant-turn filters, each flown over the interval). Where the UAV
held one turn since the last instant, one of them explains the new track to within the noise;
where its turn changed (steering, a new course), none does. The consistency is the log Bayes
factor of the new track under that prediction against a fresh start (the vague prior of a
first sight, uniform turn weights):

    c = log sum_k w_k p_k(track | earlier instants) - log sum_k p_k(track | fresh start) / K

in nats, per UAV: large where the turn held, small or negative where it did not (docs/predictors.md,
"Later fixes", has its values). Its scale falls as the noise
grows (a noisier track is explained by more predictions, and a fresh start explains it almost
as well), so it is read against the sensing noise: :mod:`predictors.learned.consistency_blend`
keys its gains by the tracker's noise estimate. NaN where the UAV is seen for the first time
or not sensed at the instant.

This is the innovation likelihood a Kalman filter reports (filterpy's ``log_likelihood``),
made relative to a fresh start so that it does not depend on where the track lies.

The first term is what the tracker's own correction computes on its way (the log-sum-exp that
normalises the new weights: ``Tracker._correct`` returns it), so a tracker that records the
consistency adds one Kalman update on the fresh prior (:func:`fresh_start_evidence`, or the
compiled tracker's kernels). :func:`track_consistency` computes both terms from the tracker's
state before its correction: the reference the tests compare both trackers with, bit for bit.
"""

from __future__ import annotations

import numpy as np

from predictors.tracking.kalman import PRIOR_POSITION_VAR, PRIOR_VELOCITY_VAR, update


def log_sum_exp(logw: np.ndarray) -> np.ndarray:
    """log sum exp over the last axis (the bank), as max + log sum exp(x - max)."""
    top = logw.max(axis=-1)
    return top + np.log(np.exp(logw - top[..., None]).sum(axis=-1))


def _track_sums(tracker, z: np.ndarray):
    """What an update on the m positions z (B, L, m, 3) reads, as ``Tracker._correct`` computes it."""
    m = z.shape[2]
    E, S1, S2 = tracker.lag_terms(m)
    s2 = (2.0 * tracker.measurement_std_m**2)[:, None, None]
    xy = z[..., 0] + 1j * z[..., 1]
    y = xy - xy[..., -1:]
    ey = y @ np.conj(E).T
    yy = (y.real**2 + y.imag**2).sum(-1, keepdims=True)
    return m, xy, y.sum(-1, keepdims=True), ey, yy, S1, S2, s2


def fresh_start_evidence(tracker, z: np.ndarray) -> np.ndarray:
    """log (1/K) sum_k p_k(track | fresh start) (B, L): the track z (B, L, m, 3) under the vague
    prior of a first sight and uniform turn weights, the second term of the consistency."""
    m, xy, ysum, ey, yy, S1, S2, s2 = _track_sums(tracker, z)
    shape = tracker.p.shape
    with np.errstate(all="ignore"):  # unseen UAVs' placeholder tracks; the caller masks them
        v0 = np.broadcast_to((xy[..., -1:] - xy[..., :1]) / max(m - 1, 1), shape)
        *_, ll0 = update(np.zeros(shape, complex), v0, np.full(shape, 2.0 * PRIOR_POSITION_VAR),
                         np.full(shape, 2.0 * PRIOR_VELOCITY_VAR), np.zeros(shape, complex), ysum, ey, yy, m, S1, S2, s2)
        return log_sum_exp(ll0 - np.log(len(tracker.turns)))


def from_evidence(evidence: np.ndarray, fresh: np.ndarray, known: np.ndarray) -> np.ndarray:
    """The consistency from its two terms (B, L), NaN where not ``known`` (seen before and sensed
    now) or not finite."""
    with np.errstate(all="ignore"):
        c = evidence - fresh
    return np.where(known & np.isfinite(c), c, np.nan)


def track_consistency(tracker, z: np.ndarray, vis: np.ndarray) -> np.ndarray:
    """The consistency c (B, L) nats of the module docstring, for the m positions z (B, L, m, 3)
    about to be fused by ``tracker`` (its bank holds the prediction to their time); NaN where a
    UAV is fresh or not visible. Reads the tracker's state and changes nothing: the reference."""
    m, xy, ysum, ey, yy, S1, S2, s2 = _track_sums(tracker, z)
    with np.errstate(all="ignore"):  # fresh or unseen UAVs hold placeholder priors; they are NaN below
        *_, ll = update(tracker.p - xy[..., -1:], tracker.v, tracker.a, tracker.b, tracker.c, ysum, ey, yy, m, S1, S2, s2)
        evidence = log_sum_exp(tracker.logw + ll)
    return from_evidence(evidence, fresh_start_evidence(tracker, z), vis & tracker.seen)
