"""The shared frame of every learned forecaster: a correction to constant turn.

A learned predictor is a :class:`CorrectionNet` (torch) behind
:class:`LearnedPredictor`. The net maps features of the tracks
(:mod:`predictors.learned.features`) to a correction in each UAV's heading frame, in
units of ``residual_scale_m``, for steps 1..horizon; the predictor adds it,
rotated back into the area frame, to the constant-turn base. Where a net has
learned that nothing can be corrected it outputs zeros and the forecast is
constant turn. The trainer (:mod:`predictors.training.trainer`) and the file format
(:mod:`predictors.learned.fileio`) work on any such pair.

Behind the tracker (``NAME+tracker``) a model is fed, at each sensing instant,
the smoothed track the tracker's state implies and, if it was trained with them
(``config.state_features``), the tracker features of
:func:`~predictors.learned.features.tracker_features` (:class:`~predictors.learned.features.TrackerInput`).
Asked for a forecast from tracks alone, such a model treats them as the first
sensing instant of a fresh tracker: it never forecasts from inputs it was not
trained on.

A model may carry a :class:`~predictors.learned.gate.CorrectionGate` (``gate``, stored in its
file): each UAV's correction is multiplied by the gate's g in [0, 1], so that it vanishes
where the UAV's turn rate holds steady and constant turn is already right.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from predictors.base import Predictor, check_horizon, check_tracks
from predictors.learned.features import (HISTORY_FEATURES, STATE_FEATURES, TrackerInput, constant_turn_base,
                                        corrected_forecast, headings, turn_history_features)
from predictors.tracking.limits import project, violations
from predictors.tracking.tracker import Tracker, TrackerConfig
from predictors.learned.fileio import load_model, load_state, save_model
from predictors.learned.clean_blend import CleanTrackBlend, turn_miss
from predictors.learned.consistency_blend import ConsistencyBlend
from predictors.learned.gate import CorrectionGate, check_gate_for

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
#: swarms per forward pass at inference (the temporaries of a chunk stay in cache)
CHUNK = 256


class CorrectionNet(nn.Module):
    """Interface of the networks: features in, heading-frame corrections out.

    Shapes:
        ``features(tracks (B, H, L, 3), theta (B, L))`` -> dict of float32 arrays;
        ``forward(features as tensors, horizon)`` -> (corrections (B, horizon, L, 2), auxiliary loss);
        ``forecast(features as arrays, horizon)`` -> corrections as a float32 array.
    """

    config: Any

    def features(self, tracks: np.ndarray, theta: np.ndarray, state: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """``state``: (B, L, config.state_features) tracker features, for a model trained with them."""
        raise NotImplementedError

    def forward(self, feats: dict[str, torch.Tensor], horizon: int) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    def forecast(self, feats: dict[str, np.ndarray], horizon: int) -> np.ndarray:
        """Inference; the default runs :meth:`forward` under ``torch.no_grad()``."""
        with torch.no_grad():
            out, _ = self(tensors(feats), horizon)
        return out.numpy()

    def reset_parameters(self, generator: torch.Generator) -> None:
        """Every parameter from ``generator`` or a constant (reproducible): matrices
        Uniform(+-1/sqrt(fan_in)), biases 0, other vectors (norm scales) 1.
        Subclasses override what needs another start (Koopman eigenvalues)."""
        with torch.no_grad():
            for name, p in self.named_parameters():
                if p.dim() >= 2:
                    bound = 1.0 / float(np.sqrt(p.shape[-1]))
                    p.uniform_(-bound, bound, generator=generator)
                elif "bias" in name.rsplit(".", 1)[-1]:
                    p.zero_()
                else:
                    p.fill_(1.0)


def checked_state(state: np.ndarray | None, width: int, tracks: np.ndarray) -> np.ndarray | None:
    """``state`` as a model with ``state_features = width`` needs it: None for 0, else (B, L, width) float32."""
    if width == 0:
        return None
    expected = tracks.shape[:1] + tracks.shape[2:3] + (width,)
    if state is None or np.shape(state) != expected:
        raise ValueError(f"this model reads tracker features of shape (B, L, {width}) = {expected}, got "
                         f"{None if state is None else np.shape(state)}")
    return np.asarray(state, dtype=np.float32)


def with_state(own: np.ndarray, state: np.ndarray | None, width: int) -> np.ndarray:
    """Own features (B, L, F) with the tracker features appended (a model with ``state_features = width``)."""
    state = checked_state(state, width, np.empty(own.shape[:1] + (1,) + own.shape[1:2]))
    return own if state is None else np.concatenate([own, state], -1)


#: through the tracker, a learned forecast's first SETTLE_STEPS steps may correct the tracker's estimate of
#: where each UAV is, by up to START_CORRECTION_STDS of its position std (plus the distance it can fly)
SETTLE_STEPS = 10
START_CORRECTION_STDS = 3.0


def tracked_violations(start: np.ndarray, forecast: np.ndarray, position_std_m: np.ndarray, limits
                       ) -> tuple[np.ndarray, np.ndarray]:
    """How the UAV forecasts (B, L) of a model fed by the tracker break the bounds: (``jump``: within
    the first ``SETTLE_STEPS`` steps it leaves where a UAV can be, ``START_CORRECTION_STDS`` x
    ``position_std_m`` (B, L) from the tracker's position ``start`` (B, L, 3) plus the distance it can
    fly by then; ``flight``: after them its flight breaks ``limits`` as any forecast may). At noise a
    model corrects where a UAV is as well as how it will fly, and a correction of the position is a
    jump, not a flight."""
    settle = min(SETTLE_STEPS, forecast.shape[1] - 1)  # forecasts of >= 2 steps
    flight = violations(forecast[:, settle - 1], forecast[:, settle:], limits)
    k = np.arange(1, settle + 1)[None, :, None]
    reach = START_CORRECTION_STDS * position_std_m[:, None] + k * limits.max_step_m
    off = np.sqrt(((forecast[:, :settle] - start[:, None]) ** 2).sum(-1))
    return (off > reach * (1.0 + 1e-9)).any(axis=1), flight


def checked_horizon_gain(gain: Any) -> np.ndarray:
    """A model's per-step correction multipliers (:attr:`LearnedPredictor.horizon_gain`): a 1-D array
    of finite values in [0, 10], at least one step."""
    arr = np.asarray(gain, dtype=float)
    if arr.ndim != 1 or not len(arr) or not np.isfinite(arr).all() or (arr < 0).any() or (arr > 10).any():
        raise ValueError(f"horizon_gain must be a 1-D list of finite values in [0, 10], one per horizon step, "
                         f"got shape {arr.shape} with values in [{np.nanmin(arr) if arr.size else 'none'}, "
                         f"{np.nanmax(arr) if arr.size else 'none'}]")
    return arr


def horizon_gains(gain: np.ndarray, horizon: int) -> np.ndarray:
    """The multipliers of steps 1..horizon, float32: ``gain``'s, the last one held past its end."""
    out = np.full(horizon, gain[-1], dtype=np.float32)
    k = min(horizon, len(gain))
    out[:k] = gain[:k]
    return out


def config_state_features(config: Any) -> int:
    return int(getattr(config, "state_features", 0))


def tensors(feats: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in feats.items()}


class LearnedPredictor(Predictor):
    """A trained :class:`CorrectionNet` behind the Predictor interface (numpy in, numpy out).

    Subclasses set ``name`` (the registry name), ``kind`` (the file's model
    kind; defaults to ``name``), ``config_class`` and ``net_class``.
    """

    kind: ClassVar[str] = ""
    config_class: ClassVar[type]
    net_class: ClassVar[type]
    #: the correction gate (None: ungated); set with :meth:`set_gate`, stored by :meth:`save`
    gate: CorrectionGate | None = None
    #: through the tracker, forecast the tracker's own mixture forecast for a UAV whose turn
    #: weights are broad (:meth:`predictors.base._Adapter._mixture_where_broad`); False: the learned
    #: forecast everywhere (the behaviour before round 4, for ablations)
    mixture_where_broad: bool = True
    #: at those broad instants, the share g (per horizon step) of the learned correction to the mixture
    #: that is kept, mixture + g (learned - mixture), fitted on the family
    #: (:mod:`predictors.training.broad_blend`; stored in the model file's info); None: the mixture alone
    broad_blend: np.ndarray | None = None
    #: the same share for a broad UAV flying with its swarm (its heading's dot product with the
    #: mean heading of the others at least ``broad_alignment``, :func:`predictors.base.swarm_alignment`):
    #: a swarm that holds one heading has not shown turns yet that the family's prior expects;
    #: None: ``broad_blend`` for every broad UAV
    broad_blend_aligned: np.ndarray | None = None
    broad_alignment: float = 0.8
    #: from a UAV's second instant on, the learned forecast moved toward constant turn or the straight
    #: line by the tracker's track consistency (:mod:`predictors.learned.consistency_blend`; stored in
    #: the model file's info); None: the learned forecast
    consistency_blend: ConsistencyBlend | None = None
    #: per horizon step k, a multiplier h_k on the (gated) correction: the forecast is constant turn
    #: + h_k g correction, so that a network that shrinks its long-horizon corrections is scaled back
    #: (:mod:`predictors.training.horizon_gain`, fitted on the family's clean flights for a clean-track
    #: model; stored in the model file's info; past its last step the last gain holds); None: h = 1
    horizon_gain: np.ndarray | None = None
    #: through ``sense`` without a tracker (a clean-track model), from a UAV's second instant on, the
    #: learned forecast moved toward constant turn or the straight line by how far constant turn from
    #: its previous track missed its newest position (:mod:`predictors.learned.clean_blend`; stored in
    #: the model file's info); None: the learned forecast
    clean_blend: CleanTrackBlend | None = None

    def __init__(self, net: CorrectionNet | None = None, info: dict[str, Any] | None = None):
        """``net=None``: an untrained default network (weights from seed 0)."""
        if net is None:
            net = self.new_net(self.config_class(), seed=0)
        if not isinstance(net, self.net_class):
            raise ValueError(f"{type(self).__name__} needs a {self.net_class.__name__}, got {type(net).__name__}")
        self.net = net.eval()
        self.config = net.config
        self.min_track_length = max(3, net.config.history + 1)
        self.info = dict(info or {})
        blend = self.info.get("broad_blend")
        if blend is not None:
            self.broad_blend = np.asarray(blend["gain"], dtype=float)
            if blend.get("aligned_gain") is not None:
                self.broad_blend_aligned = np.asarray(blend["aligned_gain"], dtype=float)
                self.broad_alignment = float(blend["alignment"])
        self.consistency_blend = ConsistencyBlend.from_info(self.info.get("consistency_blend"))
        if self.info.get("horizon_gain") is not None:
            self.horizon_gain = checked_horizon_gain(self.info["horizon_gain"]["gain"])
        self.clean_blend = CleanTrackBlend.from_info(self.info.get("clean_blend"))
        self._tracker_input = TrackerInput(with_state=bool(getattr(net.config, "state_features", 0)))

    @classmethod
    def new_net(cls, config: Any, seed: int = 0) -> CorrectionNet:
        net = cls.net_class(config)
        net.reset_parameters(torch.Generator().manual_seed(seed))
        return net

    @classmethod
    def untrained(cls, config: Any = None, seed: int = 0, **options: Any) -> "LearnedPredictor":
        """A randomly initialised predictor (tests, smoke runs)."""
        return cls(cls.new_net(config if config is not None else cls.config_class(), seed), **options)

    def predict_batch(self, tracks: np.ndarray, horizon: int, state: np.ndarray | None = None) -> np.ndarray:
        """As :meth:`Predictor.predict_batch`; ``state`` (B, L, STATE_FEATURES): the tracker features
        of a model trained with them (None: the tracks are tracked as a first sensing instant), or
        (B, L, STATE_FEATURES + HISTORY_FEATURES) with the turn-history features appended (what
        :meth:`tracker_input` gives; without them a gate that reads them sees a first instant)."""
        tracks = check_tracks(tracks, self.min_track_length)
        history = None
        if getattr(self.config, "state_features", 0):
            if state is None:
                tracks, state = self._first_instant(tracks)
            if np.ndim(state) == 3 and np.shape(state)[-1] == STATE_FEATURES + HISTORY_FEATURES:
                state, history = np.asarray(state)[..., :STATE_FEATURES], np.asarray(state)[..., STATE_FEATURES:]
            state = checked_state(state, self.config.state_features, tracks)
            if history is None and self.reads_history:
                history = turn_history_features(np.full(state.shape[:2] + (2,), np.nan))  # no earlier instant
        horizon = check_horizon(horizon)
        out = self._predict_batch(tracks, horizon, state, history)
        if state is None or horizon < 2:
            return self._checked_forecast(tracks, out, horizon, fresh=True)
        return self._checked_tracked(tracks, out, 10.0 ** state[..., 1])

    def _checked_tracked(self, tracks: np.ndarray, out: np.ndarray, position_std_m: np.ndarray) -> np.ndarray:
        """A forecast from the tracker's input, held to the bounds as :func:`tracked_violations` says: a
        UAV forecast whose flight breaks them after the settling steps has that flight projected onto
        them (from its position then); one that jumps where no UAV can be is replaced by the tracker's
        constant turn (the base), projected likewise."""
        if not np.isfinite(out).all():
            return self._checked_forecast(tracks, out, out.shape[1], fresh=True)  # its error message
        jump, flight = tracked_violations(tracks[:, -1], out, position_std_m, self.bounds)
        settle = min(SETTLE_STEPS, out.shape[1] - 1)
        self.last_limited = jump | flight
        if jump.any():  # first ease the correction in over the settling steps: the flight then starts where the UAV is
            rows = jump.any(axis=1)
            base = constant_turn_base(tracks[rows], out.shape[1])[0]
            ramp = np.minimum(1.0, np.arange(1, out.shape[1] + 1) / settle)[None, :, None, None]
            eased = base + ramp * (out[rows] - base)
            out[rows] = np.where(jump[rows][:, None, :, None], eased, out[rows])
            jump, flight = tracked_violations(tracks[:, -1], out, position_std_m, self.bounds)
        if (flight & ~jump).any():
            rows = (flight & ~jump).any(axis=1)
            fixed = project(out[rows, settle - 1], out[rows, settle:], self.bounds)
            out[rows, settle:] = np.where((flight & ~jump)[rows][:, None, :, None], fixed, out[rows, settle:])
        if jump.any():
            rows = jump.any(axis=1)
            fixed = project(tracks[rows, -1], constant_turn_base(tracks[rows], out.shape[1])[0], self.bounds)
            out[rows] = np.where(jump[rows][:, None, :, None], fixed, out[rows])
        self.limited_forecasts += int(self.last_limited.sum())
        return out

    def _first_instant(self, tracks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The smoothed track and the tracker features of a fresh tracker fed ``tracks`` as its first instant."""
        tracker = Tracker(TrackerConfig(limits=self.bounds))
        tracker.reset(len(tracks))
        tracker.update(tracks)
        return TrackerInput(with_state=True, with_history=self.reads_history)(tracker, tracks.shape[1])

    @property
    def reads_history(self) -> bool:
        """Whether this model's gate reads the turn-history features (only then are they computed)."""
        return self.gate is not None and self.gate.reads_history

    def tracker_input(self, tracker: Tracker, length: int) -> tuple[np.ndarray, np.ndarray | None]:
        """What this model is fed from ``tracker`` at a sensing instant (:class:`TrackerInput`); the
        turn-history features only for a gate that reads them (the turns are remembered either way)."""
        self._tracker_input.with_history = self._tracker_input.with_state and self.reads_history
        return self._tracker_input(tracker, max(length, self.min_track_length))

    def reset_tracked(self) -> None:
        """Forget the earlier instants' estimates (a new episode)."""
        self._tracker_input.reset()

    def _predict_batch(self, tracks: np.ndarray, horizon: int, state: np.ndarray | None = None,
                       history: np.ndarray | None = None) -> np.ndarray:
        out = np.empty((len(tracks), horizon, tracks.shape[2], 3))
        with np.errstate(all="ignore"):  # non-finite tracks are refused below
            gate = None if self.gate is None else self.gate(tracks, state, history)[:, None, :, None]  # one call per batch
        steps = None if self.horizon_gain is None else horizon_gains(self.horizon_gain, horizon)[None, :, None, None]
        for i in range(0, len(tracks), CHUNK):
            part = tracks[i : i + CHUNK]
            extra = None if state is None else state[i : i + CHUNK]
            with np.errstate(all="ignore"):  # non-finite features are refused below, naming the tracks
                feats = self.net.features(part, headings(part), extra)
                bad = [k for k, v in feats.items() if not np.isfinite(v).all()]
                if not bad:
                    corr = self.net.forecast(feats, horizon)
                    if gate is not None or steps is not None:  # in place: the net's layout (often a transposed view) is kept
                        corr = np.asarray(corr)
                        if not corr.flags.writeable:
                            corr = corr.copy()
                        if gate is not None:
                            corr *= gate[i : i + CHUNK]
                        if steps is not None:
                            corr *= steps
                    corrected_forecast(part, corr, self.config.residual_scale_m, out=out[i : i + CHUNK])
            if bad or not np.isfinite(out[i : i + CHUNK]).all():
                raise ValueError(
                    f"tracks: {type(self).__name__} cannot compute with tracks whose coordinates reach "
                    f"{float(np.abs(part).max()):.3g} m and steps {float(np.abs(np.diff(part, axis=1)).max()):.3g} m "
                    f"(its {'features ' + str(bad) if bad else 'constant-turn base'} overflow); positions are metres "
                    f"in the area frame, steps of a few metres"
                )
        return out

    def _forecast_kept(self, arr: np.ndarray, vis: np.ndarray, elapsed: int, horizon: int) -> np.ndarray:
        """As :meth:`Predictor._forecast_kept`, with the :attr:`clean_blend` (if any) from a UAV's second instant on."""
        blend = self.clean_blend
        if blend is None:
            return super()._forecast_kept(arr, vis, elapsed, horizon)
        first = self._kept is None
        previous, steps = (None, None) if first else (self._kept.copy(), self._age + elapsed)
        oldest = self._keep(arr, vis, elapsed, horizon)
        turn, straight = self._plain_forecasters()
        if first:
            self._turn_miss = np.full(vis.shape, np.nan)
        else:  # a UAV seen now gets a new miss; one not seen keeps the miss of its last sight
            miss = turn_miss(turn, previous, np.where(vis, steps, 0), arr[:, -1], blend.reference_steps)
            self._turn_miss = np.where(vis, miss, self._turn_miss)
        length = horizon + oldest
        full = self.predict_batch(self._kept, length)
        if np.isfinite(self._turn_miss).any():
            full = self._limit(self._kept, blend.apply(full, turn.predict_batch(self._kept, length),
                                                       straight.predict_batch(self._kept, length), self._turn_miss))
        return self._aged(full, horizon)

    def _plain_forecasters(self) -> tuple[Predictor, Predictor]:
        """Constant turn and the straight line, as the registry gives them, held to this model's bounds."""
        from predictors.classical.constant_turn import ConstantTurn
        from predictors.classical.constant_velocity import ConstantVelocity

        plain = getattr(self, "_plain", None)
        if plain is None:
            plain = self._plain = (ConstantTurn(), ConstantVelocity())
        for p in plain:
            p.limits = self.limits
        return plain

    # -- files ---------------------------------------------------------------

    def set_gate(self, gate: CorrectionGate | None) -> "LearnedPredictor":
        """Gate this model's corrections with ``gate`` (None: ungated); returns self."""
        self.gate = check_gate_for(gate, getattr(self.config, "state_features", 0))
        return self

    def save(self, path: str | Path) -> Path:
        """One checked file (:mod:`predictors.learned.fileio`): settings, weights, training info, the gate; written atomically."""
        return save_model(path, self.file_kind(), dataclasses.asdict(self.config), self.net.state_dict(), self.info,
                          None if self.gate is None else self.gate.to_dict())

    @classmethod
    def load(cls, path: str | Path, **options: Any) -> "LearnedPredictor":
        settings, state, info, gate = load_model(path, cls.file_kind(), with_gate=True)
        try:
            config = cls.config_class(**settings)
            config.validate()
        except (TypeError, ValueError) as err:
            raise ValueError(f"{path}: settings are not a valid {cls.config_class.__name__} ({err})") from None
        net = cls.net_class(config)
        load_state(net, state, path)
        try:
            gate = None if gate is None else check_gate_for(CorrectionGate.from_dict(gate), config_state_features(config))
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from None
        return cls(net, info=info, **options).set_gate(gate)

    @classmethod
    def file_kind(cls) -> str:
        return cls.kind or cls.name

    @classmethod
    def default_path(cls, tracked: bool = False) -> Path:
        """The shipped model: ``<kind>.pt`` (clean tracks) or ``<kind>_tracked.pt`` (the tracker's input)."""
        return MODELS_DIR / f"{cls.file_kind()}{'_tracked' if tracked else ''}.pt"

    @classmethod
    def load_default(cls, path: str | Path | None = None, tracked: bool = False, **options: Any) -> "LearnedPredictor":
        """The shipped model (:meth:`default_path`), or the file at ``path``."""
        return cls.load(cls.default_path(tracked) if path is None else path, **options)

    def for_scenario(self, config) -> "LearnedPredictor":
        """As :meth:`Predictor.for_scenario`; warns when this model reads sensed tracks as they are
        on a scenario with imperfect sensing, which it was not trained on."""
        from covert_env.config import make_config

        cfg = make_config(config) if isinstance(config, str) else config
        s = cfg.sensing
        if self.tracker_config is None and (s.sensing_noise_m > 0 or s.sensing_dropout > 0 or s.sensing_delay_steps > 0):
            import warnings

            warnings.warn(f"{self.name!r} forecasts from the sensed tracks as they are, but this scenario's sensing is "
                          f"imperfect (noise {s.sensing_noise_m} m, dropout {s.sensing_dropout}, delay "
                          f"{s.sensing_delay_steps} steps): use {self.name + '+tracker'!r} (predictors.for_scenario "
                          f"picks it for a name)", UserWarning, stacklevel=2)
        return super().for_scenario(cfg)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.config})"
