"""Training data as a tracked forecaster sees it at run time: sensed flights through the tracker.

Through the tracker (``NAME+tracker``, and every learned name on a scenario
with imperfect sensing, :func:`predictors.for_scenario`) a learned predictor is
fed, at each sensing instant, the smoothed track that the tracker's state
implies (:meth:`predictors.base.Predictor._forecast_tracked`), not the sensed
track. :func:`make_tracked_dataset` flies the family's flights (the same
flights, seeds and swarm sizes as :func:`predictors.training.datasets.make_dataset`
with the same :class:`DatasetConfig`), senses each one as the env does (every
``S`` steps a ``track_length``-position track with Gaussian noise per
coordinate, each UAV missed at an instant with probability ``dropout``, never
at the first) and drives a recording predictor through ``reset``/``sense``
behind :func:`predictors.base.tracked`: the code path of run time, so a window's
input is exactly what the predictor is given there, and its target the true
positions after the track's last one.

Per flight, :class:`SensingDraw` draws the noise (none with probability
``clean_share``, else log-uniform over ``noise_range_m``), the dropout rate (none
with probability ``full_share``, else uniform up to ``max_dropout``) and the
interval S (from ``intervals``). Each flight is sensed in several phases (the
first instant at 0, ``stride``, 2 ``stride``, ... < S, each its own episode), so a
flight gives about as many windows as its untracked windows every ``stride``
steps. A sensing delay d needs no data of its own: the delayed track is the
same track, the tracker fuses it by the same elapsed steps, and the forecast is
read d steps later (:mod:`covert_env.simulator`), so it changes nothing the
forecaster sees.

The file holds per split and swarm size the true flights, the windows' inputs
(``tracks``, and the tracker features ``state``,
:func:`predictors.learned.features.tracker_features`), their flight row and start
step, their loss-normaliser group (member and noise class: a clean flight's
errors are centimetres where a noisy one's are tens of metres, so the trainer
weighs each against constant turn on its own kind), and per flight the drawn
settings; :func:`load_training_data` reads it, or an untracked data set, as
:class:`~predictors.training.datasets.Split` objects the trainer and
:mod:`predictors.evaluation.family` use unchanged.
"""

from __future__ import annotations

import dataclasses
import json
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from covert_env.config import make_config
from covert_env.validation import check_integer, check_positive, check_real

from predictors.base import Predictor, tracked
from predictors.learned.features import TURN_HISTORY, TrackerInput
from predictors.learned.fileio import atomic_write
from predictors.tracking.limits import SPEED_FACTOR, PhysicalLimits
from predictors.tracking.tracker import TrackerConfig
from predictors.training.datasets import SPLITS, DatasetConfig, Split, flight_rng, load_dataset
from predictors.training.families import MEMBERS, PRESET_MEMBERS, simulate_flight, turn_rate_bound

TRACKED_FORMAT = "covert-uav-tracked-flights-v1"
#: the stream of the sensing generator: flights never change with the sensing settings
SENSING_STREAM = 101


@dataclass(frozen=True)
class SensingDraw:
    """How each flight is sensed: drawn per flight (see the module docstring)."""

    noise_range_m: tuple[float, float] = (0.2, 8.0)  # log-uniform std per coordinate, m
    clean_share: float = 0.2  # share of flights sensed without noise
    max_dropout: float = 0.3  # largest probability that a UAV is missed at an instant
    full_share: float = 0.5  # share of flights with no dropout
    intervals: tuple[int, ...] = (40, 80, 80, 160)  # sensing intervals S (steps), one drawn per flight

    def validate(self) -> None:
        lo, hi = self.noise_range_m
        check_positive("noise_range_m[0]", lo, maximum=1000.0, unit="m")
        check_real("noise_range_m[1]", hi, minimum=lo, maximum=1000.0)
        check_real("clean_share", self.clean_share, minimum=0.0, maximum=1.0)
        check_real("max_dropout", self.max_dropout, minimum=0.0, maximum=0.9)
        check_real("full_share", self.full_share, minimum=0.0, maximum=1.0)
        if not self.intervals:
            raise ValueError("intervals must name at least one sensing interval")
        for s in self.intervals:
            check_integer("intervals", s, minimum=1, maximum=10_000)

    def draw(self, rng: np.random.Generator) -> tuple[float, float, int]:
        """(noise std m, dropout probability, interval S) of one flight."""
        lo, hi = self.noise_range_m
        noise = 0.0 if rng.random() < self.clean_share else float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        dropout = 0.0 if rng.random() < self.full_share else float(rng.uniform(0.0, self.max_dropout))
        return noise, dropout, int(self.intervals[rng.integers(len(self.intervals))])


def sense_flight(truth: np.ndarray, interval: int, track_length: int, noise_m: float, dropout: float,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What the central unit receives from flights ``truth`` (B, T, L, 3) m sensed at steps
    H - 1, H - 1 + S, ...: (instant steps (I,), tracks (I, B, H, L, 3) m with noise and
    NaN rows where missed, visible (I, B, L)); every UAV is seen at the first instant."""
    B, T, L, _ = truth.shape
    H = check_integer("track_length", track_length, minimum=2)
    steps = np.arange(H - 1, T, check_integer("interval", interval, minimum=1))
    idx = steps[:, None] + np.arange(-H + 1, 1)[None]  # (I, H)
    tracks = np.moveaxis(truth[:, idx], 0, 1).copy()  # (I, B, H, L, 3)
    if noise_m > 0:
        tracks += rng.normal(0.0, noise_m, tracks.shape)
    visible = rng.random((len(steps), B, L)) >= dropout
    visible[0] = True
    tracks = np.where(visible[:, :, None, :, None], tracks, np.nan)
    return steps, tracks, visible


class _Recorder(Predictor):
    """Keeps what a learned model is fed from the tracker at each instant (its smoothed track and
    the tracker features, :class:`~predictors.learned.features.TrackerInput`) and forecasts last_seen."""

    def __init__(self, length: int):
        self.min_track_length = length
        self.seen: list[np.ndarray] = []
        self.states: list[np.ndarray] = []
        self.broad: list[np.ndarray] = []
        self.turns: list[np.ndarray] = []
        self._input = TrackerInput(with_state=True)

    def tracker_input(self, tracker, length: int) -> tuple[np.ndarray, None]:
        tracks, state = self._input(tracker, length)
        self.seen.append(tracks.copy())
        self.states.append(state)
        self.broad.append(tracker.broad.copy())  # set by the state TrackerInput just read
        self.turns.append(tracker.state.turn.astype(np.float32))
        return tracks, None

    def reset_tracked(self) -> None:
        self._input.reset()

    def _predict_batch(self, tracks: np.ndarray, horizon: int) -> np.ndarray:
        return np.repeat(tracks[:, -1:], horizon, axis=1)


def tracker_for(member: str, num_uavs: int, scale_preset: str = "paper") -> TrackerConfig:
    """The tracker settings a member's flights are tracked with: a preset member's scenario's
    (what ``for_scenario`` sets at run time), else the family's bounds."""
    if member in PRESET_MEMBERS:
        p = tracked(_Recorder(2)).for_scenario(make_config(member, num_uavs=num_uavs))
        return p.tracker_config
    cfg = make_config(scale_preset)
    bound = turn_rate_bound(member, cfg)
    limits = PhysicalLimits(SPEED_FACTOR * cfg.uav.uav_speed_mps, bound, cfg.dt_s)
    return TrackerConfig(limits=limits, turn_range_radps=(-bound, bound))


def tracked_inputs(truth: np.ndarray, member: str, interval: int, track_length: int, noise_m: float,
                   dropout: float, rng: np.random.Generator, scale_preset: str = "paper", with_history: bool = False
                   ) -> tuple[np.ndarray, ...]:
    """Drive a tracked recorder through every instant of flights ``truth`` (B, T, L, 3): (the track
    it is fed at each instant (I, B, H, L, 3) m, the tracker features (I, B, L, STATE_FEATURES),
    instant steps (I,), visible (I, B, L)); ``with_history``: also whether the tracker's turn
    weights were broad (I, B, L) and its turn estimates (rad/step) at this and the
    :data:`TURN_HISTORY` - 1 earlier instants, oldest first, NaN before the first (I, B, L, TURN_HISTORY)."""
    B, _, L, _ = truth.shape
    steps, tracks, visible = sense_flight(truth, interval, track_length, noise_m, dropout, rng)
    recorder = _Recorder(track_length)
    p = tracked(recorder, tracker_for(member, L, scale_preset))
    p.limits = recorder.limits = PhysicalLimits(1e9, 1e9)  # the recorder's last_seen forecast needs no bounds
    p.reset(B)
    for i in range(len(steps)):
        p.sense(tracks[i], 1, visible=None if visible[i].all() else visible[i], elapsed_steps=0 if i == 0 else interval)
    out = (np.stack(recorder.seen), np.stack(recorder.states), steps, visible)
    if not with_history:
        return out
    turns = np.stack(recorder.turns)  # (I, B, L)
    padded = np.concatenate([np.full((TURN_HISTORY - 1,) + turns.shape[1:], np.nan, np.float32), turns])
    history = np.stack([padded[k : k + len(turns)] for k in range(TURN_HISTORY)], -1)  # (I, B, L, K)
    return out + (np.stack(recorder.broad), history)


@dataclass(frozen=True)
class WindowGroup:
    """Tracked windows of one swarm size, in the interface of
    :class:`~predictors.training.datasets.FlightGroup` (window rows instead of flight rows)."""

    positions: np.ndarray  # (F, T, L, 3) m, true flights
    tracks: np.ndarray  # (M, H, L, 3) m, each window's tracked input
    state: np.ndarray  # (M, L, STATE_FEATURES) float32, each window's tracker features
    row: np.ndarray  # (M,) flight row of each window
    start: np.ndarray  # (M,) step of each window's first future position
    member: np.ndarray  # (M,) member name of each window
    flight: np.ndarray  # (M,) flight number of each window within its member and split
    norm_group: np.ndarray  # (M,) "member/noise class": the trainer's loss normaliser groups
    broad: np.ndarray | None = None  # (M, L) bool: the tracker's turn weights were broad (None: not recorded)
    turns: np.ndarray | None = None  # (M, L, TURN_HISTORY) float32: its turn estimates, this instant last

    FIELDS = ("positions", "tracks", "state", "row", "start", "member", "flight", "norm_group")
    OPTIONAL = ("broad", "turns")  # data sets made before round 4 lack them

    def window_index(self, track_length: int, horizon: int, stride: int) -> np.ndarray:
        """(M, 2) int: (window row, 0) of every window whose future fits in its flight."""
        if track_length != self.tracks.shape[1]:
            raise ValueError(f"tracked windows hold {self.tracks.shape[1]}-position tracks, asked for {track_length}")
        ok = np.nonzero(self.start + horizon <= self.positions.shape[1])[0]
        return np.stack([ok, np.zeros_like(ok)], -1)

    def cut(self, index: np.ndarray, track_length: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        w = index[:, 0]
        futures = self.positions[self.row[w, None], self.start[w, None] + np.arange(horizon)]
        return self.tracks[w], futures

    def state_of(self, index: np.ndarray) -> np.ndarray:
        """The tracker features (M, L, STATE_FEATURES) of ``index`` rows."""
        return self.state[index[:, 0]]


#: upper edges (m) of the noise classes the loss is normalised within: 0, (0, 0.3], (0.3, 1], (1, 2.5], above
NOISE_CLASSES_M = (0.0, 0.3, 1.0, 2.5)


def noise_class(noise_m: float) -> int:
    return int(np.searchsorted(NOISE_CLASSES_M, noise_m))


def fly_tracked_split(config: DatasetConfig, sensing: SensingDraw, split: str) -> tuple[dict[int, WindowGroup], list[dict]]:
    """One split's flights (as :func:`predictors.training.datasets.fly_split`) through the tracker:
    window groups by swarm size, and one record per flight of what was drawn."""
    scale = make_config(config.scale_preset)
    H, horizon, T = config.track_length, config.horizon, config.flight_steps
    rows: dict[int, list] = {}
    records = []
    for member, n in config.flights(split).items():
        for i in range(n):
            rng = flight_rng(config, split, member, i)
            L = int(rng.integers(config.min_uavs, config.max_uavs + 1))
            pos = simulate_flight(member, L, T, rng, scale)
            srng = np.random.default_rng([config.seed, SPLITS.index(split), zlib.crc32(member.encode()), i, SENSING_STREAM])
            noise, dropout, S = sensing.draw(srng)
            phases = np.arange(0, S, config.stride)
            span = T - int(phases[-1])
            truth = np.stack([pos[o : o + span] for o in phases])  # one episode per phase
            inputs, states, steps, visible, broad, turns = tracked_inputs(truth, member, S, H, noise, dropout, srng,
                                                                          config.scale_preset, with_history=True)
            keep = steps + 1 + horizon <= span
            start = (phases[None, :] + steps[keep, None] + 1).ravel()  # (I' * P,), instant-major
            flat = lambda a: a[keep].reshape((-1,) + a.shape[2:])  # noqa: E731
            rows.setdefault(L, []).append((pos, flat(inputs), flat(states), start, member, i,
                                           f"{member}/{noise_class(noise)}", flat(broad), flat(turns)))
            records.append({"member": member, "flight": i, "num_uavs": L, "noise_m": noise, "dropout": dropout,
                            "interval": S, "windows": int(len(start)),
                            "missed": float(1.0 - visible[1:].mean()) if len(visible) > 1 else 0.0})
    groups = {}
    for L, rs in sorted(rows.items()):
        counts = [len(r[3]) for r in rs]
        per_flight = lambda k: np.repeat(np.array([r[k] for r in rs]), counts)  # noqa: E731
        groups[L] = WindowGroup(np.stack([r[0] for r in rs]), np.concatenate([r[1] for r in rs]),
                                np.concatenate([r[2] for r in rs]), np.repeat(np.arange(len(rs)), counts),
                                np.concatenate([r[3] for r in rs]), per_flight(4), per_flight(5), per_flight(6),
                                np.concatenate([r[7] for r in rs]), np.concatenate([r[8] for r in rs]))
    return groups, records


def make_tracked_dataset(path: str | Path, config: DatasetConfig = DatasetConfig(),
                         sensing: SensingDraw = SensingDraw(), progress: bool = True) -> dict[str, int]:
    """Fly, sense, track and save every split atomically; returns the windows per split."""
    config.validate()
    sensing.validate()
    if config.sensing_noise_m:
        raise ValueError(f"sensing_noise_m must be 0 for a tracked data set (SensingDraw sets the noise), got {config.sensing_noise_m}")
    arrays: dict[str, np.ndarray] = {}
    counts, flights = {}, {}
    for split in SPLITS:
        groups, records = fly_tracked_split(config, sensing, split)
        for L, g in groups.items():
            for field in WindowGroup.FIELDS + WindowGroup.OPTIONAL:
                value = getattr(g, field)
                arrays[f"{split}_L{L}_{field}"] = value.astype("U24") if value.dtype.kind == "U" else value
        counts[split] = sum(len(g.tracks) for g in groups.values())
        flights[split] = records
        if progress:
            print(f"{split}: {counts[split]} tracked windows from {len(records)} flights", flush=True)
    meta = {"format": TRACKED_FORMAT, "config": dataclasses.asdict(config), "sensing": dataclasses.asdict(sensing),
            "members": {m: dataclasses.asdict(MEMBERS[m]) for m in config.members}, "flights": flights, "windows": counts}
    arrays["meta"] = np.array(json.dumps(meta))
    atomic_write(path, lambda fh: np.savez(fh, **arrays))
    return counts


def load_training_data(path: str | Path, horizon: int | None = None) -> dict[str, Split]:
    """A tracked data set (:func:`make_tracked_dataset`) or an untracked one
    (:func:`predictors.training.datasets.load_dataset`), as splits; ``horizon``: cut windows with
    that many future steps instead of the data set's own (windows whose future does not fit in
    their flight are left out)."""
    splits = _load(path)
    if horizon is None:
        return splits
    horizon = check_integer("horizon", horizon, minimum=1, maximum=100_000)
    return {k: dataclasses.replace(v, horizon=horizon) for k, v in splits.items()}


def _load(path: str | Path) -> dict[str, Split]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"dataset {path} does not exist (make one with `covert-uav make-dataset`)")
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            if meta.get("format") != TRACKED_FORMAT:
                return load_dataset(path)
            cfg = meta["config"]
            out = {}
            for split in SPLITS:
                groups = {}
                for key in data.files:
                    if key.startswith(f"{split}_L") and key.endswith("_tracks"):
                        pre = key[: -len("tracks")]
                        optional = {f: data[pre + f] for f in WindowGroup.OPTIONAL if pre + f in data.files}
                        groups[int(pre[len(split) + 2 : -1])] = WindowGroup(*(data[pre + f] for f in WindowGroup.FIELDS), **optional)
                out[split] = Split(dict(sorted(groups.items())), cfg["track_length"], cfg["horizon"], cfg["stride"], meta["members"])
    except (KeyError, ValueError, OSError, json.JSONDecodeError, zlib.error) as err:
        raise ValueError(f"{path}: not a readable dataset ({err})") from None
    return out


def tracked_meta(path: str | Path) -> dict:
    """The settings and the per-flight draws of a tracked data set."""
    with np.load(Path(path), allow_pickle=False) as data:
        return json.loads(str(data["meta"]))
