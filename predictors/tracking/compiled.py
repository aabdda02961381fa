"""The tracker with its elementwise work compiled: :class:`CompiledTracker`, the same numbers
as :class:`~predictors.tracking.tracker.Tracker` bit for bit, about 10x faster per sensing
instant for one swarm (numpy's call overhead on arrays of L x 25 filters was most of the
reference's time).

The reference does about 150 numpy calls per instant; here the arithmetic between the
calls that must stay numpy's runs in a few numba kernels
(:mod:`predictors.tracking._tracker_kernels`): what numpy computes through BLAS (the
matmuls), its transcendental functions (exp, log, complex abs) and the noise estimate stay
numpy calls on arrays of the reference's layout, so they return the same bits. Complex
products are numpy's: with fused multiply-adds where numpy's own loops use them (x86-64-v3
and newer), found by a probe at import; where the probe matches neither form the compiled
tracker is not used (:func:`available` is False) and :func:`new_tracker` gives the reference.

:func:`new_tracker` is what the predictors use: the compiled tracker when the backend
(``covert_env.kernels.BACKEND``, i.e. ``COVERT_BACKEND``, or the argument) is ``"numba"``
and numba is available, else the reference.
"""

from __future__ import annotations

import functools

import numpy as np

from predictors.tracking.tracker import (PRIOR_POSITION_VAR, PRIOR_VELOCITY_VAR, SHARP_SPACINGS, Tracker,
                                         TrackerConfig, TrackState, transition)


@functools.lru_cache(maxsize=1)
def _kernels():
    """The compiled kernels and whether numpy's complex product is fused, or None."""
    try:
        from predictors.tracking import _tracker_kernels as k
    except ImportError:
        return None
    rng = np.random.default_rng(0)
    x = rng.standard_normal((2, 64)) * 10.0 ** rng.uniform(-3, 3, (2, 64))
    y = rng.standard_normal((2, 64)) * 10.0 ** rng.uniform(-3, 3, (2, 64))
    want = (x[0] + 1j * x[1]) * (y[0] + 1j * y[1])
    for fused in (True, False):
        out = np.empty(64, complex)
        k.complex_products(x[0], x[1], y[0], y[1], fused, out)
        if np.array_equal(out.view(np.uint64), want.view(np.uint64)):
            return k, fused
    return None


def available() -> bool:
    """Whether the compiled tracker can run here (numba imports and numpy's complex product is known)."""
    return _kernels() is not None


def new_tracker(config: TrackerConfig | None = None, backend: str | None = None) -> Tracker:
    """A :class:`CompiledTracker` for ``backend`` ``"numba"`` (None: ``covert_env.kernels.BACKEND``)
    where :func:`available`, else the reference :class:`Tracker`."""
    if backend is None:
        from covert_env import kernels

        backend = kernels.BACKEND
    if backend == "numba" and available():
        return CompiledTracker(config)
    return Tracker(config)


class CompiledTracker(Tracker):
    """:class:`Tracker` with the elementwise work of every instant in numba kernels; the same
    attributes, states and forecasts, bit for bit."""

    def __init__(self, config: TrackerConfig | None = None):
        super().__init__(config)
        found = _kernels()
        if found is None:
            raise RuntimeError("the compiled tracker needs numba (pip install numba); use Tracker")
        self._k, self._fused = found

    def _std(self) -> np.ndarray:
        c = self.config
        out = np.empty(self.batch_size)
        self._k.noise_std(self._rss, self._dof, c.measurement_std_m is not None,
                          0.0 if c.measurement_std_m is None else float(c.measurement_std_m),
                          c.default_measurement_std_m, c.min_measurement_std_m, out)
        return out

    def _propagate(self, n: int) -> None:
        key = ("compiled", n)
        if key not in self._cache:
            if ("transition", n) not in self._cache:  # as the reference builds them
                self._cache[("transition", n)] = transition(self.turns, n, 2.0 * self._qv)
                tau = np.sqrt(self._qw * n)
                d = (self.turns[:, None] - self.turns[None, :]) / max(tau, 1e-12)
                T = np.exp(-0.5 * d**2) + 1e-9
                self._cache[("mix", n)] = T / T.sum(axis=0, keepdims=True)
            C, R, Qpp, Qpv, Qvv = self._cache[("transition", n)]
            F = np.array([[1.0, n], [0.0, 1.0]])
            q = self._qv * np.array([[(np.arange(n) ** 2).sum(), np.arange(n).sum()], [np.arange(n).sum(), n]])
            self._cache[key] = (C, R, np.abs(C) ** 2, Qpp, Qpv, Qvv, F, q)
        C, R, absC2, Qpp, Qpv, Qvv, F, q = self._cache[key]
        shape = self.p.shape
        p, v, c = np.empty(shape, complex), np.empty(shape, complex), np.empty(shape, complex)
        a, b, shifted = np.empty(shape), np.empty(shape), np.empty(shape)
        self._k.predict(self.p, self.v, self.a, self.b, self.c, C, R, absC2, Qpp, Qpv, Qvv, self._fused,
                        p, v, a, b, c, self.logw, shifted)
        self.p, self.v, self.a, self.b, self.c = p, v, a, b, c
        w = np.exp(shifted, out=shifted) @ self._cache[("mix", n)].T
        self._k.mix_normalise(w, w)
        self.logw = np.log(w, out=w)
        self.z = self.z @ F.T
        self.zcov = F @ self.zcov @ F.T + q

    def _lags(self, m: int):
        """The lag terms of a track of m positions with their conjugate transpose and the altitude's design."""
        E, S1, S2 = self.lag_terms(m)
        if ("compiled", "lags", m) not in self._cache:
            lags = np.arange(m - 1, -1, -1, dtype=float)
            Hm = np.stack([np.ones(m), -lags], axis=-1)
            self._cache[("compiled", "lags", m)] = (np.conj(E).T, Hm, Hm.T @ Hm)
        return (S1, S2) + self._cache[("compiled", "lags", m)]

    def _bank_update(self, z: np.ndarray, fresh: np.ndarray, std: np.ndarray):
        """The Kalman update of the bank on the m positions z (B, L, m, 3) with noise std (B,), with the
        first-sight prior where ``fresh``: the posterior (p, v, a, b, c), the new log weights less their maximum, that
        maximum (B, L), the log-sum-exp of the rest (B, L, 1) and the reference points (B, L)."""
        m = z.shape[2]
        S1, S2, conj_E_T, _, _ = self._lags(m)
        k, fused = self._k, self._fused
        B, L, K = self.p.shape
        zt = z.transpose(0, 2, 1, 3)  # (B, m, L, 3): the caller's array before its moveaxis
        shape = (B, L, K)
        y = np.empty((B, m, L), complex).transpose(0, 2, 1)  # numpy's layout of y, for the same BLAS call
        ysum, yy, ref = np.empty((B, L), complex), np.empty((B, L)), np.empty((B, L), complex)
        p0, v0, c0 = np.empty(shape, complex), np.empty(shape, complex), np.empty(shape, complex)
        a0, b0, logw0 = np.empty(shape), np.empty(shape), np.empty(shape)
        k.correct_prior(zt, fresh, self.p, self.v, self.a, self.b, self.c, self.logw, 2.0 * PRIOR_POSITION_VAR,
                        2.0 * PRIOR_VELOCITY_VAR, -np.log(len(self.turns)), fused, y, ysum, yy, ref,
                        p0, v0, a0, b0, c0, logw0)
        ey = y @ conj_E_T
        p, v, c = np.empty(shape, complex), np.empty(shape, complex), np.empty(shape, complex)
        a, b, quad, detprod, pis2 = np.empty(shape), np.empty(shape), np.empty(shape), np.empty(shape), np.empty(B)
        k.information_update(p0, v0, a0, b0, c0, ysum, ey, yy, m, S1, S2, std, fused, p, v, a, b, c, quad,
                             detprod, pis2)
        logw, top = np.empty(shape), np.empty((B, L))
        k.log_weights(logw0, np.log(pis2), np.log(detprod), quad, m, logw, top)
        log_sum = np.log(np.exp(logw).sum(axis=-1, keepdims=True))
        return (p, v, a, b, c), logw, top, log_sum, ref

    def _fresh_start_evidence(self, z: np.ndarray) -> np.ndarray:
        B, L, _ = self.p.shape
        with np.errstate(all="ignore"):  # unseen UAVs' placeholder tracks; the caller masks them
            _, _, top, log_sum, _ = self._bank_update(z, np.ones((B, L), dtype=bool), self._std())
            return top + log_sum[..., 0]

    def _correct(self, z: np.ndarray, vis: np.ndarray) -> np.ndarray:
        m = z.shape[2]
        _, _, _, Hm, HtH = self._lags(m)
        k = self._k
        B, L, _ = self.p.shape
        std = self._std()
        fresh = vis & ~self.seen
        (p, v, a, b, c), logw, top, log_sum, ref = self._bank_update(z, fresh, std)
        k.keep_visible(vis, log_sum, ref, p, v, a, b, c, logw, self.p, self.v, self.a, self.b, self.c, self.logw)
        self.p, self.v, self.a, self.b, self.c, self.logw = p, v, a, b, c, logw
        # the altitude: (altitude, vertical velocity) per UAV
        zz = z[..., 2]
        mean, prior_info, post = np.empty((B, L, 2)), np.empty((B, L, 2, 2)), np.empty((B, L, 2, 2))
        k.altitude_prior(zz[..., -1], fresh, self.z, self.zcov, HtH, std, PRIOR_POSITION_VAR, PRIOR_VELOCITY_VAR,
                         mean, prior_info, post)
        rhs = np.empty((B, L, 2))
        k.altitude_rhs(prior_info @ mean[..., None], zz @ Hm, std, rhs)
        new = (post @ rhs[..., None])[..., 0]
        self.z = np.where(vis[..., None], new, self.z)
        self.zcov = np.where(vis[..., None, None], post, self.zcov)
        return top + log_sum[..., 0]

    def _estimate(self) -> TrackState:
        B, L, K = self.p.shape
        w = np.exp(self.logw)
        turn, std_w, sharp = np.empty((B, L)), np.empty((B, L)), np.empty((B, L), dtype=bool)
        position, velocity, offset = np.empty((B, L, 3)), np.empty((B, L, 3)), np.empty((B, L, K), complex)
        spacing = self.turns[1] - self.turns[0]
        self._k.estimate(w, self.turns, self.logw, self.p, self.v, self.z, SHARP_SPACINGS * spacing,
                         self.limits.max_step_m, self.limits.max_turn_rad, self._fused,
                         turn, std_w, sharp, position, velocity, offset)
        self.broad = ~sharp
        pos_std = np.empty((B, L))
        self._k.position_std(w, self.a, np.abs(offset), pos_std)
        return TrackState(position, velocity, turn, pos_std, std_w, self.limits.dt_s)
