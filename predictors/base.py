"""The predictor interface shared by the env, the controllers and the benchmark.

Stateless forecasting, one swarm or a batch::

    forecast = predictor.predict(track, horizon)          # (H, L, 3) -> (horizon, L, 3)
    forecasts = predictor.predict_batch(tracks, horizon)  # (B, H, L, 3) -> (B, horizon, L, 3)

``track[-1]`` is the position at the sensing instant t; ``forecast[k]`` is the
position at t + k + 1. Positions are metres in the area frame.

Stateful forecasting, as the env drives it (B sub-envs with a shared clock)::

    predictor.reset(B)                                    # at every env reset
    forecasts = predictor.sense(tracks, horizon, visible=visible, elapsed_steps=n)

called at every sensing instant in order. ``tracks`` (B, H, L, 3) m are as
sensed (noisy); the rows of a UAV not sensed at this instant are NaN and
``visible[b, l]`` is False (None: all visible; at the first instant after a
reset every UAV must be visible). ``elapsed_steps`` is the number of steps since
the previous instant (0 at the first). Any other NaN is an error.

By default ``sense`` forecasts from the sensed tracks as they are, and a UAV not
sensed keeps its last sensed track, forecast further ahead by its age: this is
what makes every stateless predictor work unchanged. A predictor with a
``tracker_config`` (``constant_turn``, ``constant_velocity`` and ``dmd`` by
default; any predictor through :func:`tracked`) instead fuses every instant in a
:class:`~predictors.tracking.tracker.Tracker` and forecasts from its estimates: the
classical ones from the filtered state directly, any other by forecasting from
the smoothed track that the filtered state implies.

``predictor.for_scenario(config)`` tells a predictor the scenario it serves: its
physical bounds and its tracker's range of turn rates then come from the config
(without it, the loosest bounds over every preset). The env should call it once
at construction; the calibrated error radii (:mod:`predictors.evaluation.calibration`)
assume it. ``predictor.error_radius(config)`` gives those radii.

A new predictor is one file with a subclass that implements
:meth:`Predictor._predict_batch` (batched) or only :meth:`Predictor.predict`
(one swarm; batches then loop over it). Input checking lives here, once, and
every forecast is held to :class:`~predictors.tracking.limits.PhysicalLimits`: a forecast
that implies a faster speed or a sharper turn is replaced (by default projected
onto the bounds), counted in ``limited_forecasts`` and flagged per UAV in
``last_limited``, without a warning.
"""

from __future__ import annotations

import dataclasses
from functools import lru_cache
from typing import Any

import numpy as np

from covert_env.validation import MAX_HORIZON_STEPS, check_horizon as _check_horizon, check_integer, check_real_array

from predictors.learned.consistency_blend import blend_tracked
from predictors.swarm_geometry import swarm_alignment  # noqa: F401  (re-exported)
from predictors.tracking.limits import PhysicalLimits, project, turn_range, violations
from predictors.tracking.compiled import new_tracker
from predictors.tracking.tracker import Tracker, TrackerConfig


@lru_cache(maxsize=1)
def default_limits() -> PhysicalLimits:
    """:meth:`PhysicalLimits.default`, computed once."""
    return PhysicalLimits.default()


class Predictor:
    """Forecasts UAV positions from sensed tracks."""

    #: registry name, e.g. ``"constant_velocity"``
    name: str = ""
    #: the shortest track the predictor accepts
    min_track_length: int = 2
    #: fuse every sensing instant in a tracker when used through :meth:`sense` (None: no tracker)
    tracker_config: TrackerConfig | None = None
    #: bounds every forecast is held to (None: :func:`default_limits`, the loosest over every preset;
    #: pass e.g. ``PhysicalLimits(1e9, 1e9)`` for practically none)
    limits: PhysicalLimits | None = None
    #: UAV forecasts corrected to the bounds since construction
    limited_forecasts: int = 0
    #: (B, L) bool: which UAV forecasts of the last batch were corrected
    last_limited: np.ndarray | None = None

    def __new__(cls, *args: Any, **kwargs: Any) -> "Predictor":
        if cls.predict is Predictor.predict and cls._predict_batch is Predictor._predict_batch:
            raise TypeError(f"{cls.__name__} must define predict(track, horizon) or _predict_batch(tracks, horizon)")
        return super().__new__(cls)

    @property
    def bounds(self) -> PhysicalLimits:
        """The bounds in force: :attr:`limits`, else :func:`default_limits`."""
        return self.limits if self.limits is not None else default_limits()

    def for_scenario(self, config) -> "Predictor":
        """Tell the predictor which scenario it serves (a config or a preset name): the physical
        bounds and the tracker's range of turn rates then come from it (:mod:`predictors.tracking.limits`),
        as a radar tracker's model set comes from the target class. Returns self."""
        from covert_env.config import make_config

        cfg = make_config(config) if isinstance(config, str) else config
        self.limits = PhysicalLimits.from_config(cfg)
        if self.tracker_config is not None:
            self.tracker_config = dataclasses.replace(self.tracker_config, limits=self.limits, turn_range_radps=turn_range(cfg))
        inner = getattr(self, "inner", None)
        if isinstance(inner, Predictor):
            Predictor.for_scenario(inner, cfg)  # its bounds only: the wrapper decides how it is fed
        return self

    # --- stateless ---------------------------------------------------------------------

    def predict(self, track: np.ndarray, horizon: int) -> np.ndarray:
        """Forecast one swarm. ``track``: (H, L, 3) m. Returns (horizon, L, 3) m."""
        track = check_real_array("track", track)
        if track.ndim != 3 or track.shape[-1] != 3:
            raise ValueError(f"track must have shape (H, L, 3), got {track.shape}")
        return self.predict_batch(track[None], horizon)[0]

    def predict_batch(self, tracks: np.ndarray, horizon: int) -> np.ndarray:
        """Forecast B swarms at once. ``tracks``: (B, H, L, 3) m. Returns (B, horizon, L, 3) m."""
        tracks = check_tracks(tracks, self.min_track_length)
        horizon = check_horizon(horizon)
        return self._checked_forecast(tracks, self._predict_batch(tracks, horizon), horizon)

    def _checked_forecast(self, tracks: np.ndarray, raw: np.ndarray, horizon: int, fresh: bool = False) -> np.ndarray:
        """An implementation's forecast for validated ``tracks``: its shape and finiteness checked,
        held to the bounds. ``fresh``: ``raw`` is a new float64 array of the caller's own, corrected
        in place (else it is copied first)."""
        out = raw if fresh and isinstance(raw, np.ndarray) and raw.dtype == np.float64 else np.array(raw, dtype=float)
        expected = (tracks.shape[0], horizon, tracks.shape[2], 3)
        if out.shape != expected:  # a bug in the implementation, not in the input
            raise RuntimeError(f"{type(self).__name__} returned shape {out.shape}, expected {expected}")
        if not np.isfinite(out).all():
            step = int(np.argwhere(~np.isfinite(out))[0][1]) + 1
            extent = f"tracks with coordinates up to {float(np.abs(tracks).max()):.3g} m"
            if step == 1:  # the horizon cannot be the cause
                raise ValueError(f"tracks: {type(self).__name__} returned a non-finite forecast from step 1 on for "
                                 f"{extent}: these tracks are beyond what it can compute with (metres in the area frame)")
            raise ValueError(
                f"{type(self).__name__} returned a non-finite forecast at step {step} of horizon {horizon} for "
                f"{extent}: ask for a shorter horizon, or check the tracks"
            )
        return self._limit(tracks, out)

    def _predict_batch(self, tracks: np.ndarray, horizon: int) -> np.ndarray:
        """Implementation: validated float tracks (B, H, L, 3) -> (B, horizon, L, 3).

        The default loops over the subclass's :meth:`predict`, one swarm at a time."""
        return np.stack([np.asarray(type(self).predict(self, track, horizon), dtype=float) for track in tracks])

    def _limit(self, tracks: np.ndarray, out: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """Hold ``out`` to the bounds: correct the UAV forecasts that break them and count them.
        ``rows`` (B,) bool: check only those swarms (the others are within the bounds by construction)."""
        limits = self.bounds
        if rows is not None:
            bad = np.zeros(out.shape[::2][:1] + out.shape[2:3], dtype=bool)
            if rows.any():
                bad[rows] = violations(tracks[rows, -1], out[rows], limits)
        else:
            bad = violations(tracks[:, -1], out, limits)
        self.last_limited = bad
        if bad.any():
            rows = bad.any(axis=1)
            fixed = self._within_limits(tracks[rows], out[rows], limits)
            out[rows] = np.where(bad[rows][:, None, :, None], fixed, out[rows])
            self.limited_forecasts += int(bad.sum())
        return out

    def _within_limits(self, tracks: np.ndarray, forecast: np.ndarray, limits: PhysicalLimits) -> np.ndarray:
        """A replacement for forecasts that break the bounds; the default projects them onto the bounds."""
        return project(tracks[:, -1], forecast, limits)

    # --- stateful ----------------------------------------------------------------------

    def reset(self, batch_size: int) -> None:
        """Start an episode for ``batch_size`` swarms (sub-envs): forget every earlier instant."""
        self._batch_size = check_integer("batch_size", batch_size, minimum=1)
        self._kept: np.ndarray | None = None
        self._age: np.ndarray | None = None
        self._tracker: Tracker | None = None
        if self.tracker_config is not None:
            config = self.tracker_config
            if config.limits is None:
                config = dataclasses.replace(config, limits=self.bounds)
            self._tracker = new_tracker(config)  # compiled where numba is (the same numbers as Tracker)
            self._tracker.reset(self._batch_size)

    def sense(
        self,
        tracks: np.ndarray,
        horizon: int,
        *,
        visible: np.ndarray | None = None,
        elapsed_steps: int = 0,
    ) -> np.ndarray:
        """One sensing instant for every swarm: (B, H, L, 3) m -> forecasts (B, horizon, L, 3) m of
        steps t_s + 1 .. t_s + horizon, t_s the time of ``tracks[:, -1]``. See the module docstring."""
        arr = check_sensed_tracks(tracks, self.min_track_length if self.tracker_config is None else 2)
        B, H, L, _ = arr.shape
        if getattr(self, "_batch_size", None) is None:
            self.reset(B)  # first use without a reset: start an episode
        if B != self._batch_size:
            raise ValueError(f"tracks hold {B} swarms but reset() was called with batch_size={self._batch_size}")
        horizon = check_horizon(horizon)
        elapsed = check_integer("elapsed_steps", elapsed_steps, minimum=0)
        vis = check_visible(visible, B, L)
        finite = np.isfinite(arr).all(axis=(1, 3))
        if (vis & ~finite).any():
            b, l = np.argwhere(vis & ~finite)[0]
            raise ValueError(
                f"tracks[{b}, :, {l}] holds NaN or inf but visible[{b}, {l}] is True: a UAV not sensed "
                f"at this instant must have visible=False, any other NaN is an error"
            )
        seen = self._age is not None or (self._tracker is not None and self._tracker.num_uavs is not None)
        if not seen and not vis.all():
            b, l = np.argwhere(~vis)[0]
            raise ValueError(f"visible[{b}, {l}] is False at the first sensing instant after reset: nothing to forecast from")
        if self._tracker is not None:
            self._tracker.update(np.where(vis[:, None, :, None], arr, np.nan), vis, elapsed)
            return self._forecast_tracked(self._tracker, H, horizon)
        return self._forecast_kept(arr, vis, elapsed, horizon)

    def _forecast_kept(self, arr: np.ndarray, vis: np.ndarray, elapsed: int, horizon: int) -> np.ndarray:
        """Stateless default: each UAV's last sensed track, forecast further ahead by its age."""
        oldest = self._keep(arr, vis, elapsed, horizon)
        return self._aged(self.predict_batch(self._kept, horizon + oldest), horizon)

    def _keep(self, arr: np.ndarray, vis: np.ndarray, elapsed: int, horizon: int) -> int:
        """Keep each visible UAV's newest track (``_kept``) and every UAV's age, the steps since its
        track ended (``_age``); returns the oldest age, refusing one that needs a forecast too long."""
        if self._kept is None:
            self._kept, self._age = arr.copy(), np.zeros(vis.shape, dtype=int)
        elif self._kept.shape != arr.shape:
            raise ValueError(f"tracks shape {arr.shape} differs from the earlier instants' {self._kept.shape}")
        else:
            self._kept[vis.nonzero()[0], :, vis.nonzero()[1]] = arr[vis.nonzero()[0], :, vis.nonzero()[1]]
            self._age = np.where(vis, 0, self._age + elapsed)
        oldest = int(self._age.max())
        if horizon + oldest > MAX_HORIZON_STEPS:
            raise ValueError(
                f"a UAV unseen for {oldest} steps needs a forecast of {horizon + oldest} steps, "
                f"beyond MAX_HORIZON_STEPS={MAX_HORIZON_STEPS}"
            )
        return oldest

    def _aged(self, full: np.ndarray, horizon: int) -> np.ndarray:
        """The ``horizon`` steps from now of forecasts (B, horizon + oldest age, L, 3) from the kept tracks."""
        if int(self._age.max()) == 0:
            return full
        idx = np.arange(horizon)[None, :, None] + self._age[:, None, :]  # (B, horizon, L)
        return np.take_along_axis(full, idx[..., None], axis=1)

    def _forecast_tracked(self, tracker: Tracker, track_length: int, horizon: int) -> np.ndarray:
        """Forecast from the tracker's estimates; the default forecasts from the smoothed track
        (``max(track_length, min_track_length)`` positions) that the filtered state implies."""
        length = max(track_length, self.min_track_length)
        return self.predict_batch(tracker.state.track(length), horizon)

    def error_radius(self, config, noise_m: float | None = None, coverage: float = 0.95) -> np.ndarray:
        """Calibrated error radii (p,) m per horizon step at ``coverage``, for this predictor's
        registry name with its default settings, used through :meth:`sense`
        (:func:`predictors.tracking.radii.error_radius`)."""
        from predictors.tracking.radii import error_radius

        return error_radius(self.name, config, noise_m, coverage)

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


# --- wrappers ----------------------------------------------------------------------------


class _Adapter(Predictor):
    """Any object with ``predict(track, horizon)`` (and optionally ``predict_batch``) as a Predictor."""

    #: (B, L) :func:`swarm_alignment` at the last instant where some UAV was broad (None: none yet)
    last_alignment: np.ndarray | None = None

    def __init__(self, inner: Any, tracker_config: TrackerConfig | None = None):
        self.inner = inner
        self.name = str(getattr(inner, "name", "") or type(inner).__name__) + ("+tracker" if tracker_config else "")
        self.min_track_length = int(getattr(inner, "min_track_length", 2))
        self.tracker_config = tracker_config
        self.limits = getattr(inner, "limits", None)

    def _predict_batch(self, tracks: np.ndarray, horizon: int) -> np.ndarray:
        if callable(getattr(self.inner, "predict_batch", None)):
            return self.inner.predict_batch(tracks, horizon)
        return np.stack([np.asarray(self.inner.predict(track, horizon), dtype=float) for track in tracks])

    def reset(self, batch_size: int) -> None:
        super().reset(batch_size)
        if callable(getattr(self.inner, "reset_tracked", None)):
            self.inner.reset_tracked()
        if self._tracker is not None and getattr(self.inner, "consistency_blend", None) is not None:
            self._tracker.record_consistency = True

    def _forecast_tracked(self, tracker: Tracker, track_length: int, horizon: int) -> np.ndarray:
        """A learned model is fed what it was trained on (its ``tracker_input``: the smoothed track and,
        for a model trained with them, the tracker features); any other forecasts from the smoothed track."""
        source = getattr(self.inner, "tracker_input", None)
        if not callable(source):
            return super()._forecast_tracked(tracker, track_length, horizon)
        tracks, state = source(tracker, max(track_length, self.min_track_length))
        if state is None:
            out = self.predict_batch(tracks, horizon)
        else:
            before = self.inner.limited_forecasts
            out = self.inner.predict_batch(tracks, horizon, state=state)  # checked and held to the bounds the tracked way
            self.last_limited = self.inner.last_limited
            self.limited_forecasts += self.inner.limited_forecasts - before
        if getattr(self.inner, "mixture_where_broad", False):
            out = self._mixture_where_broad(tracker, out, horizon, tracks, state)
        if getattr(self.inner, "consistency_blend", None) is not None:  # predictors.learned.consistency_blend
            out = blend_tracked(self, tracker, out, horizon, tracks, state, self.inner.consistency_blend)
        return out

    def _mixture_where_broad(self, tracker: Tracker, out: np.ndarray, horizon: int, tracks: np.ndarray,
                             state: np.ndarray | None) -> np.ndarray:
        """Where the tracker's turn weights are broad (no one turn rate yet: a UAV's first noisy
        instant), the tracker's own forecast, the mixture's mean over its turn grid, as
        ``constant_turn`` gives it; a single smoothed track and a correction to it cannot
        stand for a mixture (docs/predictors.md, "Broad instants"). A model with a fitted
        ``broad_blend`` g (per horizon step, :mod:`predictors.training.broad_blend`) forecasts
        mixture + g (learned - mixture) there instead, with its ``broad_blend_aligned`` gains for
        a UAV flying with its swarm (``last_alignment``, :func:`swarm_alignment`, at least
        ``broad_alignment``), held to the bounds as its learned forecasts are (``tracks``,
        ``state``: what it was fed)."""
        broad = tracker.broad
        if not broad.any():
            return out
        rows = broad.any(axis=1)
        keep, count = self.last_limited, self.limited_forecasts
        mixture = self._limit(tracker.state.position[rows][:, None], tracker.forecast(horizon)[rows])
        gain = blend_gain(getattr(self.inner, "broad_blend", None), horizon)
        aligned_gain = blend_gain(getattr(self.inner, "broad_blend_aligned", None), horizon)
        self.last_alignment = swarm_alignment(tracker.state.velocity)
        if (gain is not None or aligned_gain is not None) and horizon >= 2:
            g = np.zeros((1, horizon, 1)) if gain is None else gain[None, :, None]
            if aligned_gain is not None:
                aligned = self.last_alignment[rows] >= self.inner.broad_alignment  # (rows, L)
                g = np.where(aligned[:, None, :], aligned_gain[None, :, None], g)
            mixture = self._held_blend(mixture + g[..., None] * (out[rows] - mixture), tracks[rows],
                                       None if state is None else state[rows], tracker.state.position[rows][:, None])
        limited = np.zeros(broad.shape, dtype=bool)
        limited[rows] = self.last_limited & broad[rows]
        self.limited_forecasts = count + int(limited.sum())  # only the mixture forecasts that are used
        out[rows] = np.where(broad[rows][:, None, :, None], mixture, out[rows])
        self.last_limited = np.where(broad, limited, False if keep is None else keep)
        return out

    def _held_blend(self, blend: np.ndarray, tracks: np.ndarray, state: np.ndarray | None, start: np.ndarray) -> np.ndarray:
        """A blend held to the bounds: the tracked way (a start within the tracker's position std,
        ``LearnedPredictor._checked_tracked``) for a model fed tracker features, else as any forecast;
        sets ``last_limited`` for its rows."""
        check = getattr(self.inner, "_checked_tracked", None)
        if state is None or not callable(check):
            return self._limit(start, blend)
        count = self.inner.limited_forecasts
        held = check(tracks, blend, 10.0 ** np.asarray(state, dtype=np.float32)[..., 1])
        self.inner.limited_forecasts, self.last_limited = count, self.inner.last_limited
        return held

    def __repr__(self) -> str:
        kind = "tracked" if self.tracker_config is not None else "as_predictor"
        return f"{kind}({self.inner!r})"


def blend_gain(gains: Any, horizon: int) -> np.ndarray | None:
    """The broad-instant blend gains (horizon,) of a model's ``broad_blend`` (None: none, the mixture
    alone); past the fitted steps the last gain holds."""
    if gains is None:
        return None
    g = np.asarray(gains, dtype=float)
    if g.ndim != 1 or g.size == 0 or not np.isfinite(g).all() or (g < 0).any() or (g > 1).any():
        raise ValueError(f"broad_blend must be a non-empty 1-D array of gains in [0, 1], got {gains!r}")
    return g[np.minimum(np.arange(horizon), g.size - 1)]


def as_predictor(obj: Any) -> Predictor:
    """``obj`` itself if it is a :class:`Predictor`, else a Predictor around any object with
    ``predict(track, horizon)`` (its ``predict_batch`` is used when it has one)."""
    if isinstance(obj, Predictor):
        return obj
    if not callable(getattr(obj, "predict", None)):
        raise TypeError(f"a predictor needs a predict(track, horizon) method, got {obj!r} ({type(obj).__name__})")
    return _Adapter(obj)


def tracked(predictor: Any, config: TrackerConfig | None = None) -> Predictor:
    """A predictor that, through :meth:`Predictor.sense`, forecasts from the smoothed track of a
    :class:`~predictors.tracking.tracker.Tracker` fusing every instant (e.g. ``tracked(predictors.get("gkae"))``).
    ``predict``/``predict_batch`` stay those of ``predictor``."""
    if config is not None and not isinstance(config, TrackerConfig):
        raise ValueError(f"config must be a TrackerConfig or None, got {config!r}")
    return _Adapter(as_predictor(predictor), config or TrackerConfig())


# --- input checks ------------------------------------------------------------------------


def check_horizon(horizon: int) -> int:
    """A forecast length: an integer in 1 .. MAX_HORIZON_STEPS."""
    return _check_horizon(horizon)


def check_tracks(tracks: np.ndarray, min_length: int = 2) -> np.ndarray:
    """Validate a (B, H, L, 3) batch of finite real tracks (dtype checked before converting); float64."""
    arr = check_real_array("tracks", tracks)
    _check_track_shape(arr, min_length)
    return arr


def check_sensed_tracks(tracks: np.ndarray, min_length: int = 2) -> np.ndarray:
    """As :func:`check_tracks`, but NaN is allowed (the rows of UAVs not sensed); inf is not."""
    check_real_array("tracks", np.asarray(tracks).reshape(-1)[:0])  # the dtype check alone, before converting
    if isinstance(tracks, np.ma.MaskedArray):
        raise TypeError("tracks must be a plain numeric array, got a masked array")
    arr = np.asarray(tracks, dtype=np.float64)
    _check_track_shape(arr, min_length)
    if np.isinf(arr).any():
        bad = np.argwhere(np.isinf(arr))[0].tolist()
        raise ValueError(f"tracks must be finite or NaN (not sensed), found {arr[tuple(bad)]} at index {bad}")
    return arr


def check_visible(visible: Any, batch_size: int, num_uavs: int) -> np.ndarray:
    """The (B, L) bool mask of UAVs sensed at an instant (None: all)."""
    if visible is None:
        return np.ones((batch_size, num_uavs), dtype=bool)
    arr = np.asarray(visible)
    if arr.dtype != np.bool_:
        raise TypeError(f"visible must be a bool array, got dtype {arr.dtype}")
    if arr.shape != (batch_size, num_uavs):
        raise ValueError(f"visible must have shape (B, L) = {(batch_size, num_uavs)}, got {arr.shape}")
    return arr


def _check_track_shape(arr: np.ndarray, min_length: int) -> None:
    if arr.ndim != 4 or arr.shape[-1] != 3:
        raise ValueError(f"tracks must have shape (B, H, L, 3), got {arr.shape}")
    B, H, L, _ = arr.shape
    if B < 1 or L < 1:
        raise ValueError(f"tracks must hold at least one swarm and one UAV, got shape {arr.shape}")
    if H < min_length:
        raise ValueError(f"track length H must be at least {min_length}, got H={H} (tracks shape {arr.shape}); "
                         f"an environment's tracks hold track_length positions: set track_length >= {min_length}")
