"""The fixed-turn Kalman filter of the tracker's bank, in complex form (docs/model.md section 5).

For a fixed turn w per step a UAV's horizontal motion is linear: position and velocity as
``x + iy``, a turn is a multiplication, and with isotropic noise a covariance is one 2x2 Hermitian
matrix. These closed forms are shared by :class:`~predictors.tracking.tracker.Tracker`, its
compiled form and :mod:`predictors.tracking.consistency`; tested against a hand-computed step and
least squares.
"""

from __future__ import annotations

import numpy as np

#: vague prior of a UAV's first sight: position and velocity variances (m^2, (m/step)^2)
PRIOR_POSITION_VAR = 1e8
PRIOR_VELOCITY_VAR = 1e4


def lag_sums(turn: np.ndarray, lags: np.ndarray) -> np.ndarray:
    """E_j = sum_{k=1..j} e^{-ikw} for each lag j: the backward model p_{-j} = p - E_j v. (..., len(lags))."""
    kmax = int(lags.max()) if len(lags) else 0
    e = np.exp(-1j * turn[..., None] * np.arange(1, kmax + 1))
    E = np.concatenate([np.zeros(turn.shape + (1,), complex), np.cumsum(e, axis=-1)], axis=-1)
    return E[..., lags]


def transition(turn: np.ndarray, n: int, q: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """n-step constant-turn transition for turns w (K,): p' = p + C v, v' = R v, and the process
    noise (Qpp, Qpv, Qvv) of a velocity random walk of complex variance q per step."""
    k = np.arange(n)
    e = np.exp(1j * turn[:, None] * k)  # e^{ikw}, k < n
    C_all = np.concatenate([np.zeros((len(turn), 1), complex), np.cumsum(e, axis=1)], axis=1)  # C_m, m = 0..n
    C, R = C_all[:, n], np.exp(1j * turn * n)
    Cm, Rm = C_all[:, :n], e  # the noise entering after step n - m travels m more steps
    return C, R, q * (np.abs(Cm) ** 2).sum(1), q * (Cm * np.conj(Rm)).sum(1), q * n * np.ones(len(turn))


def predict(mean_p, mean_v, a, b, c, C, R, Qpp, Qpv, Qvv):
    """Kalman prediction with A = [[1, C], [0, R]]; covariance [[a, c], [c*, b]] (a, b real)."""
    p = mean_p + C * mean_v
    v = R * mean_v
    a2 = a + 2.0 * np.real(C * np.conj(c)) + np.abs(C) ** 2 * b + Qpp
    c2 = (c + C * b) * np.conj(R) + Qpv
    b2 = b + Qvv
    return p, v, a2, b2, c2


def _redot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Re(conj(x) y) without forming the complex product."""
    return x.real * y.real + x.imag * y.imag


def update(mean_p, mean_v, a, b, c, y_sum, ey_sum, yy_sum, m, S1, S2, s2):
    """Kalman update on m positions y_j = p - E_j v + noise (complex variance s2), all relative
    to a reference point, given sums over the track: y_sum = sum y_j, ey_sum = sum conj(E_j) y_j,
    yy_sum = sum |y_j|^2, S1 = sum E_j, S2 = sum |E_j|^2. Information form: the prior's
    information plus the track's, whose 2x2 matrix is [[m, -S1], [-conj(S1), S2]] / s2.

    Returns the posterior (p, v, a, b, c) and the log-likelihood of the track."""
    det0 = a * b - (c.real**2 + c.imag**2)
    L00, L11, L01 = b / det0, a / det0, -c / det0  # prior information
    e0 = L00 * mean_p + L01 * mean_v
    e1 = np.conj(L01) * mean_p + L11 * mean_v
    prior_quad = _redot(mean_p, e0) + _redot(mean_v, e1)
    inv_s2 = 1.0 / s2
    M00, M11, M01 = L00 + m * inv_s2, L11 + S2 * inv_s2, L01 - S1 * inv_s2
    e0 = e0 + y_sum * inv_s2
    e1 = e1 - ey_sum * inv_s2
    det = M00 * M11 - (M01.real**2 + M01.imag**2)
    a2, b2, c2 = M11 / det, M00 / det, -M01 / det
    p = a2 * e0 + c2 * e1
    v = np.conj(c2) * e0 + b2 * e1
    post_quad = _redot(e0, p) + _redot(e1, v)
    loglik = -m * np.log(np.pi * s2) - np.log(det0 * det) - (yy_sum * inv_s2 + prior_quad - post_quad)
    return p, v, a2, b2, c2, loglik


def _inv2(M: np.ndarray) -> np.ndarray:
    """Inverses of (..., 2, 2) matrices in closed form."""
    a, b, c, d = M[..., 0, 0], M[..., 0, 1], M[..., 1, 0], M[..., 1, 1]
    det = a * d - b * c
    return np.stack([np.stack([d, -b], -1), np.stack([-c, a], -1)], -2) / det[..., None, None]
