"""A batched multiple-model tracker over every sensing instant (docs/model.md section 5).

The central unit senses each UAV every ``sensing_interval`` steps as a short
noisy track. One instant alone says little about the turn rate (ten positions
2 m apart under metres of noise), but the heading change between two instants
80 steps apart says a lot. :class:`Tracker` fuses them with the simulator's own
motion model (docs/model.md section 2): each step ``p <- p + v`` and the horizontal
velocity ``v`` rotates by the turn ``w`` (rad per step); the altitude has a
constant vertical velocity.

For a fixed ``w`` that model is linear, so the tracker runs a bank of Kalman
filters, one per turn on a grid of ``turn_grid`` values over the physical bound
(``w = 0`` is the constant-velocity model, the others coordinated turns), and
weighs them by the likelihood of each new track (a multiple-model filter in the
manner of an IMM; between instants the weights diffuse along the grid as a
random walk of the turn rate, ``turn_accel_std_radps2``; each filter's velocity
follows a random walk too, ``accel_std_mps2``). A grid rather than one extended
Kalman filter because the turn over 80 steps is ambiguous by whole turns: a
linearised filter locks onto a wrong one, a bank sees every one.

Each horizontal filter is complex: position and velocity as ``x + iy``, so a
turn is a multiplication and, with isotropic noise, a covariance is one 2x2
Hermitian matrix; a whole track is one measurement, its sums over the grid
precomputed. The estimate is the refined mode when the weights are sharp (a
parabola through the log-weights around the best filter, its state interpolated
alike) and the weighted mean otherwise. Speeds and turns stay within
:class:`~predictors.tracking.limits.PhysicalLimits` by construction of the grid and by
clipping. The measurement noise is ``measurement_std_m`` if given, else estimated
from the residuals of a cubic fit to each track (pooled over UAVs and instants
since reset), so a tracker needs no scenario.

Everything is numpy over a leading (B, L) batch: B swarms with a shared clock.
Stone Soup and filterpy filter one target at a time through Python objects: a
(B, L) batch with a bank of models would be a Python loop over B L K filters per
instant, too slow for the env's sensing instants. The filters here are closed-form 2x2
algebra, tested against a hand-computed step and least squares.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covert_env.validation import check_integer, check_nonnegative, check_positive, check_real

from predictors.tracking.limits import PhysicalLimits
from predictors.tracking.consistency import fresh_start_evidence, from_evidence
from predictors.tracking.kalman import (PRIOR_POSITION_VAR, PRIOR_VELOCITY_VAR, _inv2, lag_sums,  # noqa: F401  (re-exported)
                                        predict, transition, update)

#: the turn weights count as sharp (one mode) when their std is below this many grid spacings
SHARP_SPACINGS = 2.0


@dataclass(frozen=True)
class TrackerConfig:
    """Settings of :class:`Tracker`.

    Attributes:
        measurement_std_m: sensing noise std per coordinate (m); None: estimated from the tracks.
        min_measurement_std_m: floor on the noise (m), so noise-free tracks stay well-posed.
        default_measurement_std_m: used while no estimate exists (tracks shorter than 5 positions).
        accel_std_mps2: std of the white acceleration driving each filter's velocity (m/s^2).
        turn_accel_std_radps2: std of the white turn acceleration moving weight along the grid (rad/s^2).
        turn_grid: number of turn rates in the bank (odd, >= 3), uniform over ``turn_range_radps``.
        turn_range_radps: (low, high) turn rates the bank covers, rad/s, within the bound
            (None: the whole bound, -max .. max); :meth:`for_scenario` sets it from a config.
        limits: speed and turn-rate bounds (None: :meth:`PhysicalLimits.default`).
    """

    measurement_std_m: float | None = None
    min_measurement_std_m: float = 0.001
    default_measurement_std_m: float = 1.0
    accel_std_mps2: float = 1.0
    turn_accel_std_radps2: float = 0.003
    turn_grid: int = 25
    turn_range_radps: tuple[float, float] | None = None
    limits: PhysicalLimits | None = None

    def __post_init__(self) -> None:
        if self.measurement_std_m is not None:
            check_nonnegative("measurement_std_m", self.measurement_std_m, unit="m")
        check_positive("min_measurement_std_m", self.min_measurement_std_m, unit="m")
        check_positive("default_measurement_std_m", self.default_measurement_std_m, unit="m")
        check_nonnegative("accel_std_mps2", self.accel_std_mps2, unit="m/s^2")
        check_nonnegative("turn_accel_std_radps2", self.turn_accel_std_radps2, unit="rad/s^2")
        check_integer("turn_grid", self.turn_grid, minimum=3, maximum=4001)
        if self.turn_grid % 2 == 0:
            raise ValueError(f"turn_grid must be odd (so that w = 0 is on the full grid), got {self.turn_grid}")
        if self.turn_range_radps is not None:
            lo, hi = (check_real(f"turn_range_radps[{i}]", x, unit="rad/s") for i, x in enumerate(self.turn_range_radps))
            if not lo < hi:
                raise ValueError(f"turn_range_radps must be (low, high) with low < high, got {self.turn_range_radps!r}")
        if self.limits is not None and not isinstance(self.limits, PhysicalLimits):
            raise ValueError(f"limits must be a PhysicalLimits or None, got {self.limits!r}")

    @property
    def bounds(self) -> PhysicalLimits:
        return self.limits if self.limits is not None else PhysicalLimits.default()


@dataclass(frozen=True)
class TrackState:
    """Estimates at the last sensed time, per swarm and UAV: ``position`` (B, L, 3) m, ``velocity`` (B, L, 3) m per step
    (the next step's displacement), ``turn`` (B, L) rad per step, ``position_std`` (B, L) m (per horizontal
    coordinate: the posterior RMS error of ``position``), ``turn_std`` (B, L) rad per step, ``dt_s`` the step."""

    position: np.ndarray
    velocity: np.ndarray
    turn: np.ndarray
    position_std: np.ndarray
    turn_std: np.ndarray
    dt_s: float = 0.1

    @property
    def turn_rate_radps(self) -> np.ndarray:
        return self.turn / self.dt_s

    @property
    def speed_mps(self) -> np.ndarray:
        return np.sqrt((self.velocity**2).sum(axis=-1)) / self.dt_s

    def forecast(self, horizon: int, turning: bool = True) -> np.ndarray:
        """Positions 1..horizon steps ahead (B, horizon, L, 3): the constant turn (or,
        ``turning=False``, the straight line) from the estimated state."""
        k = np.arange(1, horizon + 1, dtype=float)
        h = self.velocity[..., 0] + 1j * self.velocity[..., 1]  # (B, L)
        if turning:
            powers = np.empty(self.turn.shape + (horizon,), complex)  # e^{ijw}, j < horizon
            powers[..., 0] = 1.0
            powers[..., 1:] = np.exp(1j * self.turn)[..., None]
            arc = np.cumsum(np.cumprod(powers, axis=-1), axis=-1) * h[..., None]
        else:
            arc = k * h[..., None]
        out = np.empty(self.position.shape[:2] + (horizon, 3))
        out[..., 0] = self.position[..., 0, None] + arc.real
        out[..., 1] = self.position[..., 1, None] + arc.imag
        out[..., 2] = self.position[..., 2, None] + k * self.velocity[..., 2, None]
        return np.moveaxis(out, 2, 1)

    def track(self, length: int) -> np.ndarray:
        """The smoothed track the state implies: positions at lags length-1 .. 0 (B, length, L, 3)."""
        lags = np.arange(length - 1, -1, -1)
        E = lag_sums(self.turn, lags)  # (B, L, length)
        h = self.velocity[..., 0] + 1j * self.velocity[..., 1]
        xy = (self.position[..., 0] + 1j * self.position[..., 1])[..., None] - E * h[..., None]
        z = self.position[..., 2, None] - lags * self.velocity[..., 2, None]
        return np.moveaxis(np.stack([xy.real, xy.imag, z], axis=-1), 2, 1)


class Tracker:
    """Batched multiple-model tracker for B swarms of L UAVs sensed at shared instants.

    Use: ``reset(B)``, then at every sensing instant in order
    ``update(tracks, visible, elapsed_steps)``; :attr:`state` holds the estimates at
    the instant's sensed time (a UAV not sensed is predicted forward)."""

    def __init__(self, config: TrackerConfig | None = None):
        if config is not None and not isinstance(config, TrackerConfig):
            raise ValueError(f"config must be a TrackerConfig or None, got {config!r}")
        self.config = config or TrackerConfig()
        self.limits = self.config.bounds
        dt = self.limits.dt_s
        self._qv = (self.config.accel_std_mps2 * dt * dt) ** 2  # (m/step)^2 per step, per coordinate
        self._qw = (self.config.turn_accel_std_radps2 * dt * dt) ** 2  # (rad/step)^2 per step
        bound = self.limits.max_turn_rad
        lo, hi = (-bound, bound) if self.config.turn_range_radps is None else (
            max(-bound, self.config.turn_range_radps[0] * dt), min(bound, self.config.turn_range_radps[1] * dt))
        if not lo < hi:  # the scenario's turn rates alias beyond a half turn per step: any turn is possible
            lo, hi = -bound, bound
        self.turns = np.linspace(lo, hi, self.config.turn_grid)
        self._cache: dict = {}
        self.batch_size = 0
        self.num_uavs: int | None = None
        #: compute :attr:`consistency` at each update (:mod:`predictors.tracking.consistency`)
        self.record_consistency = False

    def reset(self, batch_size: int) -> None:
        """Forget everything (the UAV count is taken from the next tracks)."""
        self.batch_size = check_integer("batch_size", batch_size, minimum=1)
        self.num_uavs = None
        self._rss = np.zeros(self.batch_size)
        self._dof = np.zeros(self.batch_size)
        self._state: TrackState | None = None

    def _allocate(self, L: int) -> None:
        B, K = self.batch_size, len(self.turns)
        self.num_uavs = L
        shape = (B, L, K)
        self.p = np.zeros(shape, complex)
        self.v = np.zeros(shape, complex)
        self.a = np.full(shape, 2.0 * PRIOR_POSITION_VAR)
        self.b = np.full(shape, 2.0 * PRIOR_VELOCITY_VAR)
        self.c = np.zeros(shape, complex)
        self.logw = np.full(shape, -np.log(K))
        self.z = np.zeros((B, L, 2))  # altitude and its velocity per step
        self.zcov = np.broadcast_to(np.diag([PRIOR_POSITION_VAR, PRIOR_VELOCITY_VAR]), (B, L, 2, 2)).copy()
        self.seen = np.zeros((B, L), dtype=bool)

    @property
    def measurement_std_m(self) -> np.ndarray:
        """The noise std (B,) m the updates use: configured, or estimated so far."""
        c = self.config
        if c.measurement_std_m is not None:
            std = np.full(self.batch_size, c.measurement_std_m)
        else:
            std = np.where(self._dof > 0, np.sqrt(self._rss / np.maximum(self._dof, 1)), c.default_measurement_std_m)
        return np.maximum(std, c.min_measurement_std_m)

    # --- one sensing instant -------------------------------------------------------

    def update(self, tracks: np.ndarray, visible: np.ndarray | None = None, elapsed_steps: int = 0) -> TrackState:
        """Fuse one sensing instant: ``tracks`` (B, H, L, 3) m (rows of UAVs not sensed may be
        NaN), ``visible`` (B, L) bool, ``elapsed_steps`` since the previous instant (0 at the first)."""
        if self.batch_size == 0:
            raise RuntimeError("call reset(batch_size) before update()")
        tracks = np.asarray(tracks, dtype=float)
        B, H, L, _ = tracks.shape
        if B != self.batch_size:
            raise ValueError(f"tracks hold {B} swarms but the tracker was reset for batch_size={self.batch_size}")
        vis = np.ones((B, L), dtype=bool) if visible is None else np.asarray(visible, dtype=bool)
        first = self.num_uavs is None
        if first:
            self._allocate(L)
        elif L != self.num_uavs:
            raise ValueError(f"tracks hold {L} UAVs but earlier instants held {self.num_uavs}")
        never = ~self.seen & ~vis
        if never.any():
            b, l = np.argwhere(never)[0]
            raise ValueError(f"UAV {l} of swarm {b} is not visible and was never sensed since reset: no state to forecast from")
        elapsed = check_integer("elapsed_steps", elapsed_steps, minimum=0)
        self._state = None
        if not first and elapsed > 0:
            self._propagate(elapsed)
        m = H if first else min(H, elapsed)
        self.consistency = np.full((B, L), np.nan)  # (predictors.tracking.consistency; only if recorded)
        if m > 0:
            z = np.where(vis[:, None, :, None], tracks[:, H - m:], 0.0)  # (B, m, L, 3), oldest first
            self._estimate_noise(z, vis)
            evidence = self._correct(np.moveaxis(z, 1, 2), vis)
            if self.record_consistency and not first:
                fresh = self._fresh_start_evidence(np.moveaxis(z, 1, 2))
                self.consistency = from_evidence(evidence, fresh, vis & self.seen)
            self.seen |= vis
        return self.state

    def _propagate(self, n: int) -> None:
        key = ("transition", n)
        if key not in self._cache:
            self._cache[key] = transition(self.turns, n, 2.0 * self._qv)
            tau = np.sqrt(self._qw * n)  # turn random walk over n steps, rad/step
            d = (self.turns[:, None] - self.turns[None, :]) / max(tau, 1e-12)
            T = np.exp(-0.5 * d**2) + 1e-9
            self._cache[("mix", n)] = T / T.sum(axis=0, keepdims=True)  # column j: where weight at j goes
        C, R, Qpp, Qpv, Qvv = self._cache[key]
        self.p, self.v, self.a, self.b, self.c = predict(self.p, self.v, self.a, self.b, self.c, C, R, Qpp, Qpv, Qvv)
        w = np.exp(self.logw - self.logw.max(axis=-1, keepdims=True)) @ self._cache[("mix", n)].T
        self.logw = np.log(np.maximum(w / w.sum(axis=-1, keepdims=True), 1e-300))
        F = np.array([[1.0, n], [0.0, 1.0]])
        q = self._qv * np.array([[(np.arange(n) ** 2).sum(), np.arange(n).sum()], [np.arange(n).sum(), n]])
        self.z = self.z @ F.T
        self.zcov = F @ self.zcov @ F.T + q

    def _estimate_noise(self, z: np.ndarray, vis: np.ndarray) -> None:
        """Pool the residual variance of a cubic fit to each new track (needs >= 5 positions)."""
        if self.config.measurement_std_m is not None or (m := z.shape[1]) < 5:
            return
        if ("residual", m) not in self._cache:  # the projection onto a cubic fit's residuals, once per track length
            V = np.vander((t := np.arange(m, dtype=float) - (m - 1) / 2.0) / max(1.0, t.max()), 4)
            self._cache[("residual", m)] = np.eye(m) - V @ np.linalg.pinv(V)
        r = np.einsum("ij,bjlc->bilc", self._cache[("residual", m)], z)
        self._rss += ((r**2).sum(axis=(1, 3)) * vis).sum(axis=1)
        self._dof += 3.0 * (m - 4) * vis.sum(axis=1)

    def lag_terms(self, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The bank's lag sums for a track of m positions, E (K, m) oldest position first, and
        their sums S1 = sum E_j and S2 = sum |E_j|^2 (K,): computed once per length."""
        key = ("lags", m)
        if key not in self._cache:
            E = lag_sums(self.turns, np.arange(m - 1, -1, -1))
            self._cache[key] = (E, E.sum(axis=1), (np.abs(E) ** 2).sum(axis=1))
        return self._cache[key]

    def _fresh_start_evidence(self, z: np.ndarray) -> np.ndarray:
        """(B, L): :func:`~predictors.tracking.consistency.fresh_start_evidence` of the track z (B, L, m, 3)."""
        return fresh_start_evidence(self, z)

    def _correct(self, z: np.ndarray, vis: np.ndarray) -> np.ndarray:
        """Update every filter of the bank on the m positions z (B, L, m, 3) ending at the state's time.
        Returns log sum_k w_k p_k(track) (B, L) under the bank before the update, the first term of
        the track consistency (:mod:`predictors.tracking.consistency`; meaningless where a UAV is
        fresh or not visible)."""
        m = z.shape[2]
        E, S1, S2 = self.lag_terms(m)
        s2 = (2.0 * self.measurement_std_m**2)[:, None, None]  # complex variance, (B, 1, 1)
        xy = z[..., 0] + 1j * z[..., 1]  # (B, L, m)
        ref = xy[..., -1:]  # reference point: the newest position
        y = xy - ref
        p0, v0, a0, b0, c0, logw0 = self.p - ref, self.v, self.a, self.b, self.c, self.logw
        fresh = vis & ~self.seen
        if fresh.any():  # first sight: a vague prior around the track, uniform weights
            f = fresh[..., None]
            p0 = np.where(f, 0.0, p0)
            v0 = np.where(f, (xy[..., -1:] - xy[..., :1]) / max(m - 1, 1), v0)
            a0 = np.where(f, 2.0 * PRIOR_POSITION_VAR, a0)
            b0 = np.where(f, 2.0 * PRIOR_VELOCITY_VAR, b0)
            c0 = np.where(f, 0.0, c0)
            logw0 = np.where(f, -np.log(len(self.turns)), logw0)
        ey = y @ np.conj(E).T  # (B, L, K)
        yy = (y.real**2 + y.imag**2).sum(-1, keepdims=True)
        p, v, a, b, c, loglik = update(p0, v0, a0, b0, c0, y.sum(-1, keepdims=True), ey, yy, m, S1, S2, s2)
        logw = logw0 + loglik
        top = logw.max(axis=-1, keepdims=True)
        logw -= top
        log_sum = np.log(np.exp(logw).sum(axis=-1, keepdims=True))
        logw -= log_sum
        p += ref
        if vis.all():
            self.p, self.v, self.a, self.b, self.c, self.logw = p, v, a, b, c, logw
        else:
            keep = vis[..., None]
            self.p, self.v = np.where(keep, p, self.p), np.where(keep, v, self.v)
            self.a, self.b, self.c = np.where(keep, a, self.a), np.where(keep, b, self.b), np.where(keep, c, self.c)
            self.logw = np.where(keep, logw, self.logw)
        self._correct_altitude(z[..., 2], vis)
        return (top + log_sum)[..., 0]

    def _correct_altitude(self, zz: np.ndarray, vis: np.ndarray) -> None:
        """Linear Kalman update of (altitude, vertical velocity) on the m altitudes (B, L, m)."""
        m = zz.shape[-1]
        lags = np.arange(m - 1, -1, -1, dtype=float)
        Hm = np.stack([np.ones(m), -lags], axis=-1)  # (m, 2)
        s2 = (self.measurement_std_m**2)[:, None, None, None]
        fresh = vis & ~self.seen
        cov = np.where(fresh[..., None, None], np.diag([PRIOR_POSITION_VAR, PRIOR_VELOCITY_VAR]), self.zcov)
        mean = np.where(fresh[..., None], np.stack([zz[..., -1], np.zeros_like(zz[..., -1])], -1), self.z)
        prior_info = _inv2(cov)
        post = _inv2(prior_info + (Hm.T @ Hm) / s2)
        rhs = (prior_info @ mean[..., None])[..., 0] + (zz @ Hm) / s2[..., 0]
        new = (post @ rhs[..., None])[..., 0]
        self.z = np.where(vis[..., None], new, self.z)
        self.zcov = np.where(vis[..., None, None], post, self.zcov)

    # --- the estimate ------------------------------------------------------------------

    def forecast(self, horizon: int) -> np.ndarray:
        """Constant-turn forecast (B, horizon, L, 3) m: from the refined mode where the turn
        weights are sharp, else the weighted mean of every filter's forecast (the
        minimum mean-square forecast of the mixture, which a single turn rate cannot give)."""
        state = self.state
        out = state.forecast(horizon)
        broad = self.broad
        if broad.any():
            w = np.exp(self.logw[broad])  # (n, K)
            C = np.cumsum(np.exp(1j * self.turns[:, None] * np.arange(horizon)), axis=1)  # (K, horizon)
            xy = (w * self.p[broad]).sum(-1)[:, None] + (w * self.v[broad]) @ C  # (n, horizon)
            b, l = np.nonzero(broad)
            out[b, :, l, 0] = xy.real
            out[b, :, l, 1] = xy.imag
        return out

    @property
    def state(self) -> TrackState:
        """The refined mode where the turn weights are sharp, else the weighted mean."""
        if self.num_uavs is None:
            raise RuntimeError("the tracker has no state yet: call update(tracks, ...) after reset(batch_size)")
        if self._state is None:
            self._state = self._estimate()
        return self._state

    def _estimate(self) -> TrackState:
        w = np.exp(self.logw)
        turns = self.turns
        spacing = turns[1] - turns[0]
        mean_w = (w * turns).sum(-1)
        std_w = np.sqrt(np.maximum((w * (turns - mean_w[..., None]) ** 2).sum(-1), 0.0))
        mean_p, mean_v = (w * self.p).sum(-1), (w * self.v).sum(-1)
        # the mode, refined by a parabola through the log-weights of its neighbours
        k = np.clip(np.argmax(self.logw, axis=-1), 1, len(turns) - 2)[..., None]
        lm, l0, lp = np.moveaxis(np.take_along_axis(self.logw, around := k + np.arange(-1, 2), -1), -1, 0)
        curv = lm - 2.0 * l0 + lp
        delta = np.clip(np.where(curv < 0, 0.5 * (lm - lp) / np.where(curv < 0, curv, -1.0), 0.0), -0.5, 0.5)

        def at_mode(x: np.ndarray) -> np.ndarray:
            xm, x0, xp = np.moveaxis(np.take_along_axis(x, around, -1), -1, 0)  # the mode and its neighbours
            return x0 + delta * (xp - xm) / 2.0 + delta**2 * (xp - 2.0 * x0 + xm) / 2.0

        sharp = std_w < SHARP_SPACINGS * spacing
        self.broad = ~sharp
        turn = np.where(sharp, turns[k[..., 0]] + delta * spacing, mean_w)
        p = np.where(sharp, at_mode(self.p), mean_p)
        v = np.where(sharp, at_mode(self.v), mean_v)
        vz = self.z[..., 1]
        scale = np.minimum(1.0, self.limits.max_step_m / np.maximum(np.sqrt(v.real**2 + v.imag**2 + vz**2), 1e-300))
        v, vz = v * scale, vz * scale  # 3-D speed within the bound
        turn = np.clip(turn, -self.limits.max_turn_rad, self.limits.max_turn_rad)
        position = np.stack([p.real, p.imag, self.z[..., 0]], axis=-1)
        velocity = np.stack([v.real, v.imag, vz], axis=-1)
        spread = np.abs(self.p - p[..., None]) ** 2  # a filter's mean off the estimate adds to its error
        pos_std = np.sqrt(np.maximum((w * (self.a + spread)).sum(-1), 0.0) / 2.0)
        return TrackState(position, velocity, turn, pos_std, std_w, self.limits.dt_s)
