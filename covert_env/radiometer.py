"""The radiometer warden (docs/model.md section 4): detection probability under noise uncertainty.

Each UAV is a radiometer. It measures the power it receives, noise plus the
network's signal, and compares it with a threshold t it picks optimally. It
does not know its own noise power x: x is log-uniform on ``[a, b]`` with

    a = s0 / rho,   b = rho * s0,   rho = 10^(noise_uncertainty_db / 10) > 1,

``s0`` the nominal noise power (:func:`nominal_noise_w`) and ``a`` the lower
end of the support (:func:`noise_lower_w`). All formulas below are in terms
of ``a``. With s the aggregate power R_l received at UAV l:

* **closed form** (infinitely many samples, the default): the statistic is x
  under H0 and x + s under H1; P_FA(t) = P(x > t), P_MD(t) = P(x + s < t);
  the smallest detection error is ``xi*(s) = 1 - ln(1 + s/a) / (2 ln rho)``
  at t = a + s (0 once s >= b - a = a (rho^2 - 1)), and the warden's
  detection probability is

      p_l = 1 - xi*(R_l) = min(1, ln(1 + R_l / a) / (2 ln rho));

* **finite samples** (``radiometer_samples = n``): the statistic is the mean
  power of n complex Gaussian samples, ``T = x G`` under H0 and ``(x + s) G'``
  under H1 with G, G' ~ Gamma(n, 1/n) (a chi-square with 2n degrees of freedom
  over 2n); P_FA(t) = E_G[P(x > t / G)], P_MD(t) = E_G'[P(x < t / G' - s)], the
  threshold t is optimised numerically, and p_l = 1 - min_t (P_FA + P_MD).
  p depends on s / a only; it is tabulated once per (rho, n) on a grid of
  ln(1 + s/a) and interpolated linearly, so a step costs one ``np.interp``.
  As n grows it tends to the closed form.

The network is detected at a step with probability ``1 - prod_l (1 - p_l)``
(independent wardens, :func:`network_detection_probability`).

Nominal noise: ``warden_noise_dbm`` sets s0 (so a = s0 / rho). By default
(None) a is the one for which p(P_det) = ``covertness_epsilon``: in closed form
``a = P_det / (rho^(2 epsilon) - 1)``, with finite samples the same condition
solved on the table. Then "p_l <= epsilon" is exactly "R_l <= P_det", so the
paper's P_det and every controller's constraint keep their meaning
(:func:`received_power_bound` is P_det).

Pure numpy (SciPy only to place the quadrature nodes of the finite-sample
table); every function takes any leading batch shape.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from .config import DetectionConfig, ScenarioConfig

#: quadrature nodes over the chi-square factor G (equal-probability midpoints)
_GAMMA_NODES = 512
#: table over g = ln(1 + s/a): this many points on [0, 2 * 2 ln rho], then a geometric tail
_TABLE_POINTS = 321
_TAIL_POINTS = 48
_TAIL_FACTOR = 40.0  # the table ends at g = _TAIL_FACTOR * 2 ln rho; p is held constant beyond
_COARSE_THRESHOLDS = 64
_GOLDEN_ITERATIONS = 48


def _detection(config: DetectionConfig | ScenarioConfig) -> DetectionConfig:
    if isinstance(config, ScenarioConfig):
        return config.detection
    if isinstance(config, DetectionConfig):
        return config
    raise ValueError(f"config must be a DetectionConfig or a ScenarioConfig, got {type(config).__name__}")


def _check_epsilon(epsilon: Any, name: str = "epsilon") -> float:
    if isinstance(epsilon, bool) or not isinstance(epsilon, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name} must be a number in (0, 1), got {epsilon!r}")
    eps = float(epsilon)
    if not (0.0 < eps < 1.0):
        raise ValueError(f"{name} must lie in (0, 1), got {epsilon!r}")
    return eps


# --- the normalised warden: noise lower end a = 1 -----------------------------------------

def uncertainty_factor(config: DetectionConfig | ScenarioConfig) -> float:
    """rho = 10^(noise_uncertainty_db / 10): the noise power lies in [s0 / rho, rho s0]."""
    return 10.0 ** (_detection(config).noise_uncertainty_db / 10.0)


def _log_span(rho: float) -> float:
    """K = 2 ln rho, the width of ln x's support."""
    return 2.0 * math.log(rho)


@functools.lru_cache(maxsize=16)
def _gamma_nodes(n: int) -> np.ndarray:
    """Equal-probability midpoints of G ~ Gamma(n, 1/n) (mean 1): E[h(G)] ~ mean h(nodes)."""
    from scipy.special import gammaincinv

    q = (np.arange(_GAMMA_NODES) + 0.5) / _GAMMA_NODES
    nodes = gammaincinv(float(n), q) / n
    nodes.setflags(write=False)
    return nodes


def finite_sample_error(threshold: np.ndarray, signal: np.ndarray, rho: float, n: int) -> np.ndarray:
    """P_FA + P_MD of the n-sample radiometer with threshold t, signal s (both over a), broadcast.

    P_FA = E_G[1 - F(t / G)], P_MD = E_G[F(t / G - s)], F(x) = clip(ln x / (2 ln rho), 0, 1)
    the log-uniform CDF of the noise on [1, rho^2]."""
    K = _log_span(rho)
    G = _gamma_nodes(n)
    x0 = np.asarray(threshold, dtype=float)[..., None] / G
    x1 = x0 - np.asarray(signal, dtype=float)[..., None]
    false_alarm = 1.0 - np.clip(np.log(x0) / K, 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        missed = np.where(x1 > 0.0, np.clip(np.log(np.where(x1 > 0.0, x1, 1.0)) / K, 0.0, 1.0), 0.0)
    return (false_alarm + missed).mean(axis=-1)


def finite_sample_probability(signal: np.ndarray, rho: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(p = 1 - min_t error, optimal threshold t), both over a, for signals s / a (1-D), computed
    directly: a coarse log-spaced search over t, then golden-section refinement."""
    s = np.atleast_1d(np.asarray(signal, dtype=float))
    G = _gamma_nodes(n)
    lo = np.full(s.shape, math.log(G[0]))
    hi = np.log(G[-1] * (rho * rho + s))
    grid = lo[:, None] + (hi - lo)[:, None] * np.linspace(0.0, 1.0, _COARSE_THRESHOLDS)[None, :]
    err = np.stack([finite_sample_error(np.exp(grid[:, k]), s, rho, n) for k in range(_COARSE_THRESHOLDS)], axis=1)
    best = err.argmin(axis=1)
    rows = np.arange(len(s))
    left = grid[rows, np.maximum(best - 1, 0)]
    right = grid[rows, np.minimum(best + 1, _COARSE_THRESHOLDS - 1)]
    phi = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = right - phi * (right - left), left + phi * (right - left)
    fc, fd = finite_sample_error(np.exp(c), s, rho, n), finite_sample_error(np.exp(d), s, rho, n)
    for _ in range(_GOLDEN_ITERATIONS):  # keep the minimum in [left, right]
        go_left = fc < fd  # the minimum lies in [left, d]
        left, right = np.where(go_left, left, c), np.where(go_left, d, right)
        probe = np.where(go_left, right - phi * (right - left), left + phi * (right - left))
        f_probe = finite_sample_error(np.exp(probe), s, rho, n)
        c, fc, d, fd = (
            np.where(go_left, probe, d), np.where(go_left, f_probe, fd),
            np.where(go_left, c, probe), np.where(go_left, fc, f_probe),
        )
    t = 0.5 * (left + right)
    error = np.minimum(finite_sample_error(np.exp(t), s, rho, n), err[rows, best])
    return np.clip(1.0 - error, 0.0, 1.0), np.exp(t)


@functools.lru_cache(maxsize=16)
def _table(rho: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(g grid, p on it) for the n-sample radiometer, g = ln(1 + s/a); p nondecreasing, p(0) = 0."""
    K = _log_span(rho)
    g = np.concatenate([
        np.linspace(0.0, 2.0 * K, _TABLE_POINTS),
        2.0 * K * np.geomspace(1.0, _TAIL_FACTOR / 2.0, _TAIL_POINTS + 1)[1:],
    ])
    p = np.zeros_like(g)
    p[1:] = finite_sample_probability(np.expm1(g[1:]), rho, n)[0]
    p = np.maximum.accumulate(p)
    g.setflags(write=False)
    p.setflags(write=False)
    return g, p


def _probability_normalised(signal: np.ndarray, rho: float, n: int | None) -> np.ndarray:
    """p as a function of s / a >= 0, any shape."""
    s = np.maximum(np.asarray(signal, dtype=float), 0.0)
    if n is None:
        return np.minimum(1.0, np.log1p(s) / _log_span(rho))
    g, p = _table(rho, n)
    return np.interp(np.log1p(s), g, p)


def _bound_normalised(epsilon: float, rho: float, n: int | None) -> float:
    """The largest s / a with p <= epsilon."""
    if n is None:
        return math.expm1(epsilon * _log_span(rho))
    g, p = _table(rho, n)
    if epsilon >= p[-1]:
        return math.inf
    k = int(np.searchsorted(p, epsilon, side="right"))  # p[k-1] <= epsilon < p[k]
    frac = (epsilon - p[k - 1]) / (p[k] - p[k - 1])
    return math.expm1(g[k - 1] + frac * (g[k] - g[k - 1]))


# --- the configured warden -------------------------------------------------------------------

def noise_lower_w(config: DetectionConfig | ScenarioConfig) -> float:
    """a = s0 / rho, W: the lower end of the noise support. From ``warden_noise_dbm`` (s0) if set,
    else the a for which p(P_det) = epsilon: ``P_det / (rho^(2 epsilon) - 1)`` in closed form."""
    det = _detection(config)
    rho = uncertainty_factor(det)
    if det.warden_noise_dbm is not None:
        return 10.0 ** ((det.warden_noise_dbm - 30.0) / 10.0) / rho
    return det.detection_threshold_w / _bound_normalised(det.covertness_epsilon, rho, det.radiometer_samples)


def nominal_noise_w(config: DetectionConfig | ScenarioConfig) -> float:
    """s0 = rho * a, W: the warden's nominal noise power (``warden_noise_dbm`` if set)."""
    return noise_lower_w(config) * uncertainty_factor(config)


def uav_detection_probability(received_w: np.ndarray, config: DetectionConfig | ScenarioConfig) -> np.ndarray:
    """p_l for aggregate received powers R_l (..., L) W: ``min(1, ln(1 + R_l/a) / (2 ln rho))`` in
    closed form, the tabulated n-sample radiometer with ``radiometer_samples = n``. Same shape."""
    det = _detection(config)
    signal = np.asarray(received_w, dtype=float) / noise_lower_w(det)
    return _probability_normalised(signal, uncertainty_factor(det), det.radiometer_samples)


def network_detection_probability(uav_probability: np.ndarray, axis: int = -1) -> np.ndarray:
    """``1 - prod_l (1 - p_l)`` over ``axis`` (independent wardens): (..., L) -> (...)."""
    p = np.asarray(uav_probability, dtype=float)
    return 1.0 - np.prod(1.0 - p, axis=axis)


def received_power_bound(epsilon: float, config: DetectionConfig | ScenarioConfig) -> float:
    """The largest R, W, with p(R) <= epsilon: ``a (rho^(2 epsilon) - 1)`` in closed form (P_det
    itself under the default nominal noise with epsilon = covertness_epsilon)."""
    det = _detection(config)
    eps = _check_epsilon(epsilon)
    if det.warden_noise_dbm is None and eps == det.covertness_epsilon:
        return det.detection_threshold_w  # exact, by the definition of the default a
    return noise_lower_w(det) * _bound_normalised(eps, uncertainty_factor(det), det.radiometer_samples)


def per_uav_budget(epsilon: float, num_uavs: int) -> float:
    """``1 - (1 - epsilon)^(1/L)``: holding every p_l at this holds the network's at epsilon."""
    eps = _check_epsilon(epsilon)
    if isinstance(num_uavs, bool) or not isinstance(num_uavs, (int, np.integer)) or num_uavs < 1:
        raise ValueError(f"num_uavs must be an integer >= 1, got {num_uavs!r}")
    return -math.expm1(math.log1p(-eps) / int(num_uavs))


def network_received_power_bound(epsilon: float, config: DetectionConfig | ScenarioConfig) -> float:
    """R_net, W, such that ``sum_l R_l <= R_net`` implies ``1 - prod_l (1 - p_l) <= epsilon``.

    With h(R) = -ln(1 - p(R)) the network condition is ``sum_l h(R_l) <= c = -ln(1 - epsilon)``.
    Take k = sup over 0 < R <= r_eps of h(R) / R (r_eps = :func:`received_power_bound`); then
    sum_l h(R_l) <= k sum_l R_l, so R_net = c / k suffices. When h is convex on [0, r_eps]
    (closed form with 2 ln rho <= 1, i.e. rho <= 2.17 dB) k = c / r_eps and R_net = r_eps: the
    whole budget can go to one UAV, while L equal loads get R_net / L each, about what the equal
    split :func:`per_uav_budget` allows. In closed form h / R peaks at an end of the interval
    (h is concave, then convex), so k is exact. One linear constraint: the MILPs stay MILPs."""
    eps = _check_epsilon(epsilon)
    r_eps = received_power_bound(eps, config)
    a = noise_lower_w(config)
    # h(R)/R on a grid dense near 0 (where a concave h peaks), plus the slope at 0
    R = r_eps * np.concatenate([np.geomspace(1e-6, 1e-2, 64), np.linspace(1e-2, 1.0, 2048)[1:]])
    h = -np.log1p(-np.minimum(uav_detection_probability(R, config), 1.0 - 1e-15))
    ratio = h / R
    c = -math.log1p(-eps)
    k = float(max(ratio.max(), c / r_eps))
    if _detection(config).radiometer_samples is None:
        k = max(k, 1.0 / (a * _log_span(uncertainty_factor(config))))  # h'(0) = p'(0) = 1/(a 2 ln rho)
    return c / k * (1.0 - 1e-9)
