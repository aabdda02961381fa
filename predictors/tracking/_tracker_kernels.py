"""The elementwise and reduction parts of :class:`predictors.tracking.tracker.Tracker`,
compiled with numba (imported on first use by :mod:`predictors.tracking.compiled`).

Each kernel does the IEEE operations of the numpy reference in the same order
(:mod:`predictors.tracking._numpy_order`), so the results are the same bit for bit: sums
along the turn grid and along a track in numpy's pairwise order, complex products and
divisions as numpy's loops compute them, maxima with numpy's NaN rules. Everything numpy
does through BLAS (matmul), and every transcendental function (exp, log, complex abs),
stays in numpy, outside the kernels. No fast-math, no threads.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from predictors.tracking._numpy_order import (_OPTIONS, _argmax, _cdiv, _cmul, _cpsum, _maximum, _minimum,  # noqa: F401
                                              _psum, _rowmax, complex_products)


# --- the tracker's steps: each the reference's expressions, in its order ---------------


@njit(**_OPTIONS)
def predict(p, v, a, b, c, C, R, absC2, Qpp, Qpv, Qvv, fused, p2, v2, a2, b2, c2, logw, shifted):
    """:func:`~predictors.tracking.tracker.predict` over the bank, and ``logw - max(logw)``."""
    B, L, K = p.shape
    for i in range(B):
        for j in range(L):
            for k in range(K):
                Cr, Ci, Rr, Ri = C[k].real, C[k].imag, R[k].real, R[k].imag
                vr, vi = v[i, j, k].real, v[i, j, k].imag
                cr, ci = c[i, j, k].real, c[i, j, k].imag
                bb = b[i, j, k]
                xr, xi = _cmul(Cr, Ci, vr, vi, fused)
                p2[i, j, k] = complex(p[i, j, k].real + xr, p[i, j, k].imag + xi)
                yr, yi = _cmul(Rr, Ri, vr, vi, fused)
                v2[i, j, k] = complex(yr, yi)
                tr, _ = _cmul(Cr, Ci, cr, -ci, fused)
                a2[i, j, k] = ((a[i, j, k] + 2.0 * tr) + absC2[k] * bb) + Qpp[k]
                ur, ui = _cmul(Cr, Ci, bb, 0.0, fused)
                wr, wi = _cmul(cr + ur, ci + ui, Rr, -Ri, fused)
                c2[i, j, k] = complex(wr + Qpv[k].real, wi + Qpv[k].imag)
                b2[i, j, k] = bb + Qvv[k]
            top = _rowmax(logw[i, j])
            for k in range(K):
                shifted[i, j, k] = logw[i, j, k] - top


@njit(**_OPTIONS)
def mix_normalise(w, out):
    """``maximum(w / w.sum(-1), 1e-300)`` (the log follows in numpy)."""
    B, L, K = w.shape
    for i in range(B):
        for j in range(L):
            s = 0.0 + _psum(w[i, j], 0, K)
            for k in range(K):
                out[i, j, k] = _maximum(w[i, j, k] / s, 1e-300)


@njit(**_OPTIONS)
def noise_std(rss, dof, configured, value, default, floor, out):
    """:attr:`Tracker.measurement_std_m` (B,)."""
    for i in range(out.shape[0]):
        if configured:
            std = value
        else:
            root = np.sqrt(rss[i] / _maximum(dof[i], 1.0))
            std = root if dof[i] > 0 else default
        out[i] = _maximum(std, floor)


@njit(**_OPTIONS)
def correct_prior(z, fresh, p, v, a, b, c, logw, prior_a, prior_b, uniform, fused,
                  y, ysum, yy, ref, p0, v0, a0, b0, c0, logw0):
    """The first half of ``Tracker._correct`` up to the track's matmul, from the positions z
    (B, m, L, 3): positions relative to the newest (``y``, their sum and squared norm) and the
    priors (a vague one at first sight)."""
    B, m, L, _ = z.shape
    K = p.shape[2]
    re, im = np.empty(m), np.empty(m)
    for i in range(B):
        for j in range(L):
            for t in range(m):  # xy = z0 + 1j * z1
                qr, qi = _cmul(0.0, 1.0, z[i, t, j, 1], 0.0, fused)
                re[t], im[t] = z[i, t, j, 0] + qr, 0.0 + qi
            rr, ri = re[m - 1], im[m - 1]
            ref[i, j] = complex(rr, ri)
            # xy, y and y's squares are laid out (B, m, L) in numpy (its moveaxis'd input's order),
            # so numpy sums them over the track one position after another, not pairwise
            sr, si, sq = 0.0, 0.0, 0.0
            for t in range(m):
                yr, yi = re[t] - rr, im[t] - ri
                y[i, j, t] = complex(yr, yi)
                sr, si, sq = sr + yr, si + yi, sq + (yr * yr + yi * yi)
            ysum[i, j] = complex(sr, si)
            yy[i, j] = sq
            first = fresh[i, j]
            nr, ni = _cdiv(re[m - 1] - re[0], im[m - 1] - im[0], float(max(m - 1, 1)), 0.0)
            for k in range(K):
                if first:
                    p0[i, j, k] = 0.0
                    v0[i, j, k] = complex(nr, ni)
                    a0[i, j, k], b0[i, j, k], c0[i, j, k], logw0[i, j, k] = prior_a, prior_b, 0.0, uniform
                else:
                    p0[i, j, k] = complex(p[i, j, k].real - rr, p[i, j, k].imag - ri)
                    v0[i, j, k], a0[i, j, k], b0[i, j, k] = v[i, j, k], a[i, j, k], b[i, j, k]
                    c0[i, j, k], logw0[i, j, k] = c[i, j, k], logw[i, j, k]


@njit(inline="always", **_OPTIONS)
def _two_products(ar, ai, br, bi, cr, ci, dr, di, fused):
    """numpy's ``a * b + c * d`` for complex a, b, c, d (a real operand has imaginary part 0)."""
    xr, xi = _cmul(ar, ai, br, bi, fused)
    yr, yi = _cmul(cr, ci, dr, di, fused)
    return xr + yr, xi + yi


@njit(inline="always", **_OPTIONS)
def _inverse_times(a, b, cr, ci, xr, xi, yr, yi, fused):
    """The inverse of the Hermitian [[a, c], [c*, b]] (det, a', b', c' = b/det, a/det, -c/det, as
    ``update`` writes them) and its product with (x, y): ``a' x + c' y``, ``conj(c') x + b' y``."""
    det = a * b - (cr * cr + ci * ci)
    ia, ib = b / det, a / det
    icr, ici = _cdiv(-cr, -ci, det, 0.0)
    ur, ui = _two_products(ia, 0.0, xr, xi, icr, ici, yr, yi, fused)
    wr, wi = _two_products(icr, -ici, xr, xi, ib, 0.0, yr, yi, fused)
    return det, ia, ib, icr, ici, ur, ui, wr, wi


@njit(**_OPTIONS)
def information_update(p0, v0, a0, b0, c0, ysum, ey, yy, m, S1, S2, std, fused,
                       p, v, a2, b2, c2, quad, detprod, pis2):
    """:func:`~predictors.tracking.tracker.update` up to its logarithms: the posterior, the
    quadratic part of the log-likelihood and the arguments of its two logs."""
    B, L, K = p0.shape
    for i in range(B):
        s2 = 2.0 * (std[i] * std[i])
        pis2[i] = np.pi * s2
        inv_s2 = 1.0 / s2
        for j in range(L):
            for k in range(K):
                pr, pi_, vr, vi = p0[i, j, k].real, p0[i, j, k].imag, v0[i, j, k].real, v0[i, j, k].imag
                a, b = a0[i, j, k], b0[i, j, k]
                cr, ci = c0[i, j, k].real, c0[i, j, k].imag
                det0, L00, L11, L01r, L01i, e0r, e0i, e1r, e1i = _inverse_times(a, b, cr, ci, pr, pi_, vr, vi, fused)
                prior_quad = (pr * e0r + pi_ * e0i) + (vr * e1r + vi * e1i)
                M00, M11 = L00 + m * inv_s2, L11 + S2[k] * inv_s2
                xr, xi = _cmul(S1[k].real, S1[k].imag, inv_s2, 0.0, fused)
                M01r, M01i = L01r - xr, L01i - xi
                xr, xi = _cmul(ysum[i, j].real, ysum[i, j].imag, inv_s2, 0.0, fused)
                e0r, e0i = e0r + xr, e0i + xi
                xr, xi = _cmul(ey[i, j, k].real, ey[i, j, k].imag, inv_s2, 0.0, fused)
                e1r, e1i = e1r - xr, e1i - xi
                det, A2, B2, C2r, C2i, Pr, Pi, Vr, Vi = _inverse_times(M00, M11, M01r, M01i, e0r, e0i, e1r, e1i, fused)
                post_quad = (e0r * Pr + e0i * Pi) + (e1r * Vr + e1i * Vi)
                p[i, j, k], v[i, j, k] = complex(Pr, Pi), complex(Vr, Vi)
                a2[i, j, k], b2[i, j, k], c2[i, j, k] = A2, B2, complex(C2r, C2i)
                quad[i, j, k] = (yy[i, j] * inv_s2 + prior_quad) - post_quad
                detprod[i, j, k] = det0 * det


@njit(**_OPTIONS)
def log_weights(logw0, log_pis2, log_det, quad, m, out, top):
    """``logw0 + loglik``, less its maximum over the bank, which goes to ``top`` (B, L) (the
    log-sum-exp follows in numpy)."""
    B, L, K = logw0.shape
    for i in range(B):
        for j in range(L):
            for k in range(K):
                out[i, j, k] = logw0[i, j, k] + ((-m * log_pis2[i] - log_det[i, j, k]) - quad[i, j, k])
            top[i, j] = _rowmax(out[i, j])
            for k in range(K):
                out[i, j, k] -= top[i, j]


@njit(**_OPTIONS)
def keep_visible(vis, log_sum, ref, p, v, a, b, c, logw, old_p, old_v, old_a, old_b, old_c, old_logw):
    """``logw -= log_sum``, ``p += ref``, then the new filters where visible, the old elsewhere (in place)."""
    B, L, K = p.shape
    for i in range(B):
        for j in range(L):
            keep = vis[i, j]
            for k in range(K):
                if keep:
                    logw[i, j, k] -= log_sum[i, j, 0]
                    p[i, j, k] = complex(p[i, j, k].real + ref[i, j].real, p[i, j, k].imag + ref[i, j].imag)
                else:
                    p[i, j, k], v[i, j, k], a[i, j, k] = old_p[i, j, k], old_v[i, j, k], old_a[i, j, k]
                    b[i, j, k], c[i, j, k], logw[i, j, k] = old_b[i, j, k], old_c[i, j, k], old_logw[i, j, k]


@njit(inline="always", **_OPTIONS)
def _inv2(a, b, c, d, out):
    """``_inv2`` of [[a, b], [c, d]] into out (2, 2)."""
    det = a * d - b * c
    out[0, 0], out[0, 1], out[1, 0], out[1, 1] = d / det, -b / det, -c / det, a / det


@njit(**_OPTIONS)
def altitude_prior(zz_last, fresh, z, zcov, HtH, std, prior_a, prior_b, mean, prior_info, post):
    """The prior mean, its information and the posterior covariance of ``Tracker._correct_altitude``."""
    B, L = fresh.shape
    for i in range(B):
        s2 = std[i] * std[i]
        h00, h01, h10, h11 = HtH[0, 0] / s2, HtH[0, 1] / s2, HtH[1, 0] / s2, HtH[1, 1] / s2
        for j in range(L):
            if fresh[i, j]:
                mean[i, j, 0], mean[i, j, 1] = zz_last[i, j], 0.0
                _inv2(prior_a, 0.0, 0.0, prior_b, prior_info[i, j])
            else:
                mean[i, j, 0], mean[i, j, 1] = z[i, j, 0], z[i, j, 1]
                q = zcov[i, j]
                _inv2(q[0, 0], q[0, 1], q[1, 0], q[1, 1], prior_info[i, j])
            q = prior_info[i, j]
            _inv2(q[0, 0] + h00, q[0, 1] + h01, q[1, 0] + h10, q[1, 1] + h11, post[i, j])


@njit(**_OPTIONS)
def altitude_rhs(info_mean, track, std, out):
    """``(prior_info @ mean)[..., 0] + (zz @ Hm) / s2``."""
    B, L, _ = out.shape
    for i in range(B):
        s2 = std[i] * std[i]
        for j in range(L):
            out[i, j, 0] = info_mean[i, j, 0, 0] + track[i, j, 0] / s2
            out[i, j, 1] = info_mean[i, j, 1, 0] + track[i, j, 1] / s2


@njit(**_OPTIONS)
def estimate(w, turns, logw, p, v, z, sharp_below, max_step, max_turn, fused,
             turn, std_w, sharp, position, velocity, offset):
    """``Tracker._estimate`` up to the complex abs of each filter's offset from the estimate."""
    B, L, K = p.shape
    spacing = turns[1] - turns[0]
    t1, t2, wr, wi = np.empty(K), np.empty(K), np.empty(K), np.empty(K)
    for i in range(B):
        for j in range(L):
            for k in range(K):
                t1[k] = w[i, j, k] * turns[k]
            mean_w = 0.0 + _psum(t1, 0, K)
            for k in range(K):
                d = turns[k] - mean_w
                t2[k] = w[i, j, k] * (d * d)
            sd = np.sqrt(_maximum(0.0 + _psum(t2, 0, K), 0.0))
            for k in range(K):
                wr[k], wi[k] = _cmul(w[i, j, k], 0.0, p[i, j, k].real, p[i, j, k].imag, fused)
            mpr, mpi = _cpsum(wr, wi, 0, K)
            for k in range(K):
                wr[k], wi[k] = _cmul(w[i, j, k], 0.0, v[i, j, k].real, v[i, j, k].imag, fused)
            mvr, mvi = _cpsum(wr, wi, 0, K)
            at = min(max(_argmax(logw[i, j]), 1), K - 2)
            lm, l0, lp = logw[i, j, at - 1], logw[i, j, at], logw[i, j, at + 1]
            curv = (lm - 2.0 * l0) + lp
            delta = (0.5 * (lm - lp)) / curv if curv < 0 else 0.0
            delta = _minimum(_maximum(delta, -0.5), 0.5)
            is_sharp = sd < sharp_below
            std_w[i, j], sharp[i, j] = sd, is_sharp
            if is_sharp:
                t = turns[at] + delta * spacing
                er, ei = _at_mode(p[i, j], at, delta, fused)
                fr, fi = _at_mode(v[i, j], at, delta, fused)
            else:
                t = 0.0 + mean_w
                er, ei, fr, fi = 0.0 + mpr, 0.0 + mpi, 0.0 + mvr, 0.0 + mvi
            vz = z[i, j, 1]
            scale = _minimum(1.0, max_step / _maximum(np.sqrt((fr * fr + fi * fi) + vz * vz), 1e-300))
            fr, fi = _cmul(fr, fi, scale, 0.0, fused)
            vz = vz * scale
            turn[i, j] = _minimum(_maximum(t, -max_turn), max_turn)
            position[i, j, 0], position[i, j, 1], position[i, j, 2] = er, ei, z[i, j, 0]
            velocity[i, j, 0], velocity[i, j, 1], velocity[i, j, 2] = fr, fi, vz
            for k in range(K):
                offset[i, j, k] = complex(p[i, j, k].real - er, p[i, j, k].imag - ei)


@njit(inline="always", **_OPTIONS)
def _at_mode(x, at, delta, fused):
    """x0 + delta (xp - xm) / 2 + delta^2 (xp - 2 x0 + xm) / 2 at the mode, numpy's way."""
    xmr, xmi, x0r, x0i, xpr, xpi = x[at - 1].real, x[at - 1].imag, x[at].real, x[at].imag, x[at + 1].real, x[at + 1].imag
    ar, ai = _cmul(delta, 0.0, xpr - xmr, xpi - xmi, fused)
    ar, ai = _cdiv(ar, ai, 2.0, 0.0)
    tr, ti = _cmul(2.0, 0.0, x0r, x0i, fused)
    br, bi = _cmul(delta * delta, 0.0, (xpr - tr) + xmr, (xpi - ti) + xmi, fused)
    br, bi = _cdiv(br, bi, 2.0, 0.0)
    return (x0r + ar) + br, (x0i + ai) + bi


@njit(**_OPTIONS)
def position_std(w, a, distance, out):
    """``sqrt(max(sum(w (a + |offset|^2)), 0) / 2)``."""
    B, L, K = w.shape
    t = np.empty(K)
    for i in range(B):
        for j in range(L):
            for k in range(K):
                d = distance[i, j, k]
                t[k] = w[i, j, k] * (a[i, j, k] + d * d)
            out[i, j] = np.sqrt(_maximum(0.0 + _psum(t, 0, K), 0.0) / 2.0)
