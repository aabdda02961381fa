"""The hot loops of a step and of a window build, as kernels with one backend switch.

A kernel writes its results into arrays it is given (one row of every sub-env at a
time); the step and the window build that call them live in
:mod:`covert_env.simulator`, once. Two implementations of every kernel:

* ``"numpy"``: the reference, plain vectorised numpy (this module);
* ``"numba"``: the same arithmetic compiled with numba (:mod:`covert_env._numba_kernels`),
  one loop per sub-env with no temporaries: the batch runs at the speed of its
  arithmetic, and a batch of one pays no numpy call overhead per operation.

Both give the same numbers bit for bit: the compiled loops do the same IEEE operations
in the same order (sums over nodes follow numpy's pairwise summation), and every
transcendental function (exp, log, log10, log1p, powers) stays in numpy, outside the
kernels, on both paths, with one exception: the float32 log of the fading draws in
:func:`window_thresholds`, which the compiled kernel computes with numpy's own SIMD
algorithm (:mod:`covert_env._numba_log`) where an import check finds it gives numpy's
bits (else numpy's log runs first, and ``FUSED_LOG`` is False). Random numbers are drawn
by each sub-env's own ``np.random.Generator`` into arrays, then handed to the kernels; on the
numba backend the window kernel draws the fading itself, numpy's numbers from the generators'
own states (:mod:`covert_env._numba_random`, where its import check holds).

Choosing: ``CovertSimulator(..., backend="numpy")`` (and the ``backend`` keyword of
every environment), else :data:`BACKEND`, which starts as the ``COVERT_BACKEND``
environment variable (default ``"numba"``). Without numba the numpy kernels run, with
one warning. Compiled code is cached on disk (numba's ``cache=True``: next to this
file, or in the user's cache folder when the package is installed read-only, or in
``NUMBA_CACHE_DIR``), so only the first process on a machine compiles.
"""

from __future__ import annotations

import functools
import importlib
import os
import types
import warnings

import numpy as np

BACKENDS = ("numba", "numpy")

#: the backend a simulator uses when none is given; "numba" or "numpy"
BACKEND: str = os.environ.get("COVERT_BACKEND", "numba").strip().lower() or "numba"

#: detector codes of :func:`detect`
DETECTOR_CODES = {"aggregate": 0, "per_node": 1, "radiometer": 2}

_loaded: dict[str, types.ModuleType] = {}


def check_backend(backend: object) -> str:
    """``backend`` as a valid name (None: :data:`BACKEND`); a ValueError names the choices."""
    name = BACKEND if backend is None else backend
    if not isinstance(name, str) or name.lower() not in BACKENDS:
        where = "covert_env.kernels.BACKEND (or COVERT_BACKEND)" if backend is None else "backend"
        raise ValueError(f"{where} must be one of {list(BACKENDS)}, got {name!r}")
    return name.lower()


def get(backend: str | None = None) -> types.ModuleType:
    """The kernel module of ``backend`` (None: :data:`BACKEND`): this module's numpy
    reference, or the compiled one (numba imported on first use; if it cannot be,
    a warning once and the numpy kernels)."""
    module = _loaded.get(backend)  # a resolved name: one lookup per step
    if module is not None:
        return module
    name = check_backend(backend)
    if name not in _loaded:
        if name == "numpy":
            _loaded[name] = _numpy_kernels()
        else:
            try:
                _loaded[name] = importlib.import_module(f"{__package__}._numba_kernels")
            except ImportError as err:
                warnings.warn(f"covert_env: numba is not available ({err}); the numpy kernels run instead "
                              f"(pip install numba for the compiled step)", RuntimeWarning, stacklevel=2)
                _loaded[name] = _numpy_kernels()
    return _loaded[name]


def _numpy_kernels() -> types.ModuleType:
    module = types.ModuleType("covert_env.kernels.numpy_reference")
    module.NAME = "numpy"
    module.FUSED_LOG = True  # window_thresholds takes numpy's log of the draws itself
    for fn in (window_thresholds, required_power, squared_distance, links, detect, reward, dense_pairs,
               power_argument, step, window_observation, gain_db_argument, scale_clip):
        setattr(module, fn.__name__, fn)
    return module


# ---------------------------------------------------------------- the numpy reference

@functools.lru_cache(maxsize=8)
def _dense_flat(num_nodes: int) -> np.ndarray:
    """:func:`covert_env.channel.dense_pair_index`, flat (N*N,), read-only."""
    from .channel import dense_pair_index

    out = dense_pair_index(num_nodes).ravel()
    out.setflags(write=False)
    return out


#: -10 / ln 10 in float32: a threshold in dBm is ``mean_dbm + DB_PER_NEPER * ln(nu)``
DB_PER_NEPER = np.float32(-10.0 / np.log(10.0))


def window_thresholds(values: np.ndarray, mean_dbm: np.ndarray, links_needed: int, threshold: np.ndarray,
                      first: int, first_step: int, take_log: bool, required: np.ndarray) -> None:
    """Link thresholds of a block of m window steps in dBm, ``mean_dbm - 10 log10(nu)`` computed
    as ``ln(nu) * DB_PER_NEPER + mean_dbm`` (float32), for the n sub-envs from ``first`` on and
    the steps from ``first_step`` on, into ``threshold[first_step : first_step + m, first : first + n, :P]``
    (step-major, (S, B, P+1)), from ``values`` (n, m, P) float32 (overwritten): their fading draws
    nu with ``take_log`` (``ln(max(nu, 1e-30))`` is taken here: a float32 draw can be exactly 0),
    else ln(nu) already; and their mean thresholds (n, P); and, when ``links_needed > 0``,
    tau_i(C) into ``required[:, first_step : first_step + m]`` (``required``: (n, S, N))."""
    n, m, P = values.shape
    log_nu = values
    if take_log:
        np.maximum(log_nu, np.float32(1e-30), out=log_nu)
        np.log(log_nu, out=log_nu)
    log_nu *= DB_PER_NEPER
    log_nu += mean_dbm[:, None, :]
    part = threshold[first_step : first_step + m, first : first + n]
    part[..., :P] = log_nu.transpose(1, 0, 2)
    if links_needed > 0:
        required_power(part, links_needed, required[:, first_step : first_step + m])


def required_power(threshold: np.ndarray, links_needed: int, required: np.ndarray) -> None:
    """tau_i(C): the C-th smallest link threshold of each node, (n, S, N) float32, from
    step-major pair thresholds (S, n, P+1) with the diagonal's +inf last."""
    N = required.shape[-1]
    S, n = threshold.shape[:2]
    dense = np.take(threshold.transpose(1, 0, 2), _dense_flat(N), axis=-1).reshape(n, S, N, N)
    required[...] = np.partition(dense, links_needed - 1, axis=-1)[..., links_needed - 1]


def squared_distance(uav: np.ndarray, nodes: np.ndarray, out: np.ndarray) -> None:
    """Squared UAV-node distances (n, S, L, N) m^2 for UAV positions (n, S, L, 3) and node
    positions (n, N, 3): ``((0 + dx^2) + dy^2) + dz^2``, coordinate by coordinate."""
    d2 = 0.0
    for k in range(3):
        diff = uav[..., :, k, None] - nodes[:, None, None, :, k]
        d2 = d2 + diff * diff
    out[...] = d2


def floor_f32(x: np.ndarray) -> np.ndarray:
    """The largest float32 <= x: for a float32 threshold t, ``x >= t`` exactly when
    ``floor_f32(x) >= t``, so powers compare with float32 thresholds without rounding error."""
    y = x.astype(np.float32)
    above = y > x
    if above.any():
        y[above] = np.nextafter(y[above], np.float32(-np.inf))
    return y


def links(threshold: np.ndarray, row: int, log10_power: np.ndarray, links_needed: int, sinks: np.ndarray,
          out_links: np.ndarray, satisfied: np.ndarray, connected_pairs: np.ndarray, largest_component: np.ndarray,
          sink_reach: np.ndarray) -> None:
    """One step's links for every sub-env from the pair thresholds ``threshold[row]``
    (step-major, (S, B, P+1) float32 dBm) and ``log10(max(P, 1e-300))`` of the powers P (B, N) W (the
    powers in dBm are ``10 x + 30``): out-links per node (B, N), nodes with at least
    ``links_needed`` (B,), the fraction of node pairs joined by two-way links (B,), the
    largest two-way component's share of the nodes (B,), and the share of nodes in a
    component with one of ``sinks`` (int64 node indices; none: the largest component's share) (B,)."""
    from . import channel

    B, N = log10_power.shape
    power_dbm = log10_power * 10.0
    power_dbm += 30.0
    thr = np.take(threshold[row], _dense_flat(N), axis=1).reshape(B, N, N)
    reach = floor_f32(power_dbm)[:, :, None] >= thr
    out_links[...] = reach.sum(axis=2, dtype=np.intp)
    satisfied[...] = (out_links >= links_needed).sum(axis=1)
    two_way = reach & reach.transpose(0, 2, 1)
    connected_pairs[...], largest_component[...], _ = channel.connectivity_metrics(two_way)
    sink_reach[...] = channel.sink_reach(two_way, tuple(int(k) for k in sinks), largest_component)


def detect(gain: np.ndarray, row: int, power: np.ndarray, detector: int, threshold_w: float, received: np.ndarray,
           rx_ratio: np.ndarray, total_power: np.ndarray, uav_probability: np.ndarray, probability: np.ndarray,
           detected: np.ndarray) -> None:
    """One step's received powers at every UAV (B, L) W from the gains ``gain[:, row]``
    (B, S, L, N) and the powers (B, N) W, max_l R_l / P_det (B,), the total power (B,) W;
    under a threshold detector (:data:`DETECTOR_CODES` 0 aggregate, 1 per node) each UAV's
    detection (0 or 1, (B, L)), the network's (the largest, (B,)) and the flag (B,) bool.
    The radiometer's probabilities (code 2) are left to :mod:`covert_env.radiometer`."""
    contribution = gain[:, row] * power[:, None, :]
    received[...] = contribution.sum(axis=-1)
    rx_ratio[...] = received.max(axis=1) / threshold_w
    total_power[...] = power.sum(axis=1)
    if detector == 2:
        return
    level = received if detector == 0 else contribution.max(axis=-1)
    uav_probability[...] = level > threshold_w
    probability[...] = uav_probability.max(axis=1)
    detected[...] = probability > 0.5


def weighted_reward(num_satisfied, probability, total_power_w, weights):
    """``w0 (num_satisfied / w3) - w1 probability - w2 total_power_w / w4`` with
    ``weights`` = (satisfaction reward, detection penalty, power penalty, N, N Pmax):
    the reward of :func:`covert_env.simulator.reward`, scalars or arrays."""
    satisfaction, detection, power, num_nodes, max_total_power = weights
    return satisfaction * (num_satisfied / num_nodes) - detection * probability - power * total_power_w / max_total_power


def reward(num_satisfied: np.ndarray, probability: np.ndarray, total_power_w: np.ndarray, weights: np.ndarray,
           out: np.ndarray) -> None:
    """One step's rewards (B,) (:func:`weighted_reward`, ``weights`` float64 (5,))."""
    out[...] = weighted_reward(num_satisfied, probability, total_power_w, tuple(weights.tolist()))


def dense_pairs(pairs: np.ndarray, row: int, first: int, low: float, high: float, divisor: float,
                out: np.ndarray) -> None:
    """The symmetric (n, N, N) matrices of the pair values ``pairs[row, first : first + n]``
    (step-major, (S, B, P+1) float32; diagonal: the last entry), clipped to [low, high] and
    divided by ``divisor``, into ``out``."""
    n, N = out.shape[:2]
    dense = np.take(pairs[row, first : first + n], _dense_flat(N), axis=1).reshape(n, N, N)
    np.maximum(dense, np.float32(low), out=dense)
    np.minimum(dense, np.float32(high), out=dense)
    out[...] = dense / np.float32(divisor)


def window_observation(required_dbm: np.ndarray, forecast: np.ndarray, centre: np.ndarray, span: float,
                       dbm_low: float, dbm_high: float, action_offset: float, action_scale: float, lowest: float,
                       out_required: np.ndarray, out_action: np.ndarray, out_forecast: np.ndarray) -> None:
    """The central observation's power-independent blocks of a window for n sub-envs
    (:class:`covert_env.observation.CentralObserver`): tau_i(C) (n, S, N) float32 dBm clipped to
    [dbm_low, dbm_high]; its action ``min(max(((x - 30) / 10 + action_offset) * action_scale + 1,
    lowest), 1)`` in float64, then float32; the forecast positions (n, S, L, 3) as float32 with
    ``centre`` (2,) float32 taken off x and y, clipped to [-span, span]. Clips are numpy's
    ``maximum`` then ``minimum`` (NaN stays NaN; at a tie the bound)."""
    out_required[...] = np.minimum(np.maximum(required_dbm, np.float32(dbm_low)), np.float32(dbm_high))
    a = required_dbm.astype(np.float64) - 30.0
    a /= 10.0
    a += action_offset
    a *= action_scale
    a += 1.0
    np.maximum(a, lowest, out=a)
    out_action[...] = np.minimum(a, 1.0, out=a)
    rel = forecast.astype(np.float32)
    rel[..., :2] -= centre
    out_forecast[...] = np.minimum(np.maximum(rel, np.float32(-span)), np.float32(span))


def gain_db_argument(values: np.ndarray, squared: bool, out: np.ndarray) -> None:
    """``min(1 / g, 1e20)`` as float32 of air-ground gains g (any shape, float64), into ``out``:
    the argument of the observation's ``ln`` (:func:`covert_env.observation.gain_db`). With
    ``squared`` the values are squared distances d^2 and ``g = 1 / d^2`` (exponent 2)."""
    with np.errstate(divide="ignore"):
        gain = np.divide(1.0, values) if squared else values
        out[...] = np.minimum(np.divide(1.0, gain), 1e20)


def scale_clip(x: np.ndarray, factor: float, low: float, high: float) -> None:
    """``x <- min(max(x * factor, low), high)`` in place, float32 (numpy's maximum, minimum)."""
    x *= np.float32(factor)
    np.maximum(x, np.float32(low), out=x)
    np.minimum(x, np.float32(high), out=x)


# ------------------------------------------------ fused: one call per step (a batch of one pays no overheads)

def power_argument(action: np.ndarray, half_span: float, offset: float, out: np.ndarray) -> bool:
    """The exponent of the action mapping (:func:`covert_env.actions.action_to_power`) for flat
    actions (float32 or float64): ``half_span * a + offset`` with a clipped to [-1, 1], -inf where
    a <= -1 (silence: exp gives 0 W), into ``out`` (float64). False, with ``out`` unspecified,
    when an action is not finite (the caller then raises the detailed error)."""
    a = action.astype(np.float64)
    if not (np.isfinite(np.maximum.reduce(a, initial=0.0)) and np.isfinite(np.minimum.reduce(a, initial=0.0))):
        return False
    a = np.minimum(np.maximum(a, -1.0), 1.0)
    arg = half_span * a + offset
    arg[a <= -1.0] = -np.inf
    out[...] = arg
    return True


def step(threshold, row, log10_power, power, links_needed, sinks, uav, nodes, gain, compute_gain, detector,
         threshold_w, weights, out_links, satisfied, connected_pairs, largest_component, sink_reach, connected,
         received, rx_ratio, total_power, uav_probability, probability, detected, reward_out) -> None:
    """A whole step's outcome in one call: :func:`links`, ``connected`` (largest component
    1.0), the true air-ground gains ``1 / d^2`` (B, 1, L, N) of the UAV positions ``uav``
    (B, 1, L, 3) when ``compute_gain`` (air path-loss exponent 2; else ``gain`` holds them),
    :func:`detect` and, under a threshold detector, :func:`reward`."""
    links(threshold, row, log10_power, links_needed, sinks, out_links, satisfied, connected_pairs, largest_component,
          sink_reach)
    connected[...] = largest_component == 1.0
    if compute_gain:
        squared_distance(uav, nodes, gain)
        np.divide(1.0, gain, out=gain)
    detect(gain, 0, power, detector, threshold_w, received, rx_ratio, total_power, uav_probability, probability,
           detected)
    if detector != 2:
        reward(satisfied, probability, total_power, weights, reward_out)
