"""Data sets of swarm flights from the behaviour family (:mod:`predictors.training.families`).

``make_dataset`` flies ``train/val/test_flights`` flights of every selected
member (times its weight), each with a swarm size drawn uniformly in
[``min_uavs``, ``max_uavs``], and saves them atomically as one .npz, grouped
by swarm size, with the settings and a table of what it holds (member, size,
flights, windows) in ``meta``. Windows (a ``track_length``-position track and
the ``horizon`` true positions after it, every ``stride`` steps) are cut from
the flights when used, so overlapping windows cost no storage. With
``sensing_noise_m`` > 0 the tracks are sensed with Gaussian noise of that std
per coordinate (the futures stay true).

Flight seeds: flight i of member m in a split draws from
``np.random.default_rng([seed, split, crc32(m), i])``, so flights do not
depend on which other members are selected, and splits never share a flight.
"""

from __future__ import annotations

import dataclasses
import json
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from covert_env.config import make_config
from covert_env.validation import check_integer, check_nonnegative, check_positive, unknown_name

from predictors.training.families import MEMBERS, simulate_flight
from predictors.learned.fileio import atomic_write

SPLITS = ("train", "val", "test")
DATASET_FORMAT = "covert-uav-flights-v1"


@dataclass(frozen=True)
class DatasetConfig:
    """What :func:`make_dataset` flies. Flight counts are per member, at weight 1."""

    members: tuple[str, ...] = tuple(MEMBERS)
    weights: tuple[float, ...] = ()  # relative flight counts per member (empty: all 1)
    train_flights: int = 24
    val_flights: int = 4
    test_flights: int = 8
    min_uavs: int = 2
    max_uavs: int = 12
    flight_steps: int = 600  # steps per flight (0.1 s each) after a 50-step warm-up
    track_length: int = 10  # sensed positions per window
    horizon: int = 80  # forecast steps per window
    stride: int = 20  # steps between window starts
    sensing_noise_m: float = 0.0  # Gaussian std per coordinate of the sensed tracks, m
    scale_preset: str = "paper"  # physical scale: speed, altitude, dt, turn-rate bound
    seed: int = 0

    def validate(self) -> None:
        if not self.members:
            raise ValueError("members must name at least one family member")
        for m in self.members:
            if m not in MEMBERS:
                raise unknown_name("member", m, sorted(MEMBERS), prefix="members: ",
                                   hint=" (the paper's swarm is 'circles')" if m == "paper" else "")
        if len(set(self.members)) != len(self.members):
            raise ValueError(f"members must not repeat, got {self.members}")
        if self.weights and len(self.weights) != len(self.members):
            raise ValueError(f"weights must give one number per member ({len(self.members)}), got {len(self.weights)}")
        for w in self.weights:
            check_positive("weights", w, maximum=1000.0)
        for name in ("train_flights", "val_flights", "test_flights"):
            check_integer(name, getattr(self, name), minimum=1, maximum=100_000)
        check_integer("min_uavs", self.min_uavs, minimum=1, maximum=64)
        check_integer("max_uavs", self.max_uavs, minimum=self.min_uavs, maximum=64)
        check_integer("track_length", self.track_length, minimum=3, maximum=1000)
        check_integer("horizon", self.horizon, minimum=1, maximum=10_000)
        check_integer("flight_steps", self.flight_steps, minimum=self.track_length + self.horizon, maximum=1_000_000)
        check_integer("stride", self.stride, minimum=1, maximum=1_000_000)
        check_nonnegative("sensing_noise_m", self.sensing_noise_m, maximum=1000.0, unit="m")
        check_integer("seed", self.seed, minimum=0, maximum=2**31 - 1)
        make_config(self.scale_preset)

    def flights(self, split: str) -> dict[str, int]:
        n = {"train": self.train_flights, "val": self.val_flights, "test": self.test_flights}[split]
        weights = self.weights or (1.0,) * len(self.members)
        return {m: max(1, round(n * w)) for m, w in zip(self.members, weights)}


@dataclass(frozen=True)
class FlightGroup:
    """Flights of one swarm size L: true positions, sensed positions, member, flight number."""

    positions: np.ndarray  # (F, T, L, 3) m, true
    sensed: np.ndarray  # (F, T, L, 3) m, what the sensor reports (positions when noise-free)
    member: np.ndarray  # (F,) member name
    flight: np.ndarray  # (F,) flight number within its member and split

    def window_index(self, track_length: int, horizon: int, stride: int) -> np.ndarray:
        """(M, 2) int: (flight row, start step) of every window."""
        T = self.positions.shape[1]
        starts = np.arange(0, T - track_length - horizon + 1, stride)
        return np.stack(np.meshgrid(np.arange(len(self.positions)), starts, indexing="ij"), -1).reshape(-1, 2)

    def cut(self, index: np.ndarray, track_length: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        """Tracks (M, track_length, L, 3) sensed and futures (M, horizon, L, 3) true for ``index`` rows."""
        f, s = index[:, 0, None], index[:, 1, None]
        tracks = self.sensed[f, s + np.arange(track_length)]
        futures = self.positions[f, s + track_length + np.arange(horizon)]
        return tracks, futures


@dataclass(frozen=True)
class Split:
    """One split: flight groups by swarm size, and the window settings."""

    groups: dict[int, FlightGroup]
    track_length: int
    horizon: int
    stride: int
    member_info: dict[str, dict] = field(default_factory=dict)

    def windows(self, member: str | None = None) -> Iterator[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
        """(L, tracks, futures, member, flight) per swarm size, all windows or one member's."""
        for L, g in sorted(self.groups.items()):
            idx = g.window_index(self.track_length, self.horizon, self.stride)
            if member is not None:
                idx = idx[g.member[idx[:, 0]] == member]
            if len(idx):
                tracks, futures = g.cut(idx, self.track_length, self.horizon)
                yield L, tracks, futures, g.member[idx[:, 0]], g.flight[idx[:, 0]]

    @property
    def members(self) -> list[str]:
        return sorted({m for g in self.groups.values() for m in g.member.tolist()})

    def num_windows(self) -> int:
        return sum(len(g.window_index(self.track_length, self.horizon, self.stride)) for g in self.groups.values())


def flight_rng(config: DatasetConfig, split: str, member: str, i: int) -> np.random.Generator:
    return np.random.default_rng([config.seed, SPLITS.index(split), zlib.crc32(member.encode()), i])


def fly_split(config: DatasetConfig, split: str) -> dict[int, FlightGroup]:
    """Simulate one split's flights, grouped by swarm size."""
    scale = make_config(config.scale_preset)
    steps = config.flight_steps
    rows: dict[int, list] = {}
    for member, n in config.flights(split).items():
        for i in range(n):
            rng = flight_rng(config, split, member, i)
            L = int(rng.integers(config.min_uavs, config.max_uavs + 1))
            pos = simulate_flight(member, L, steps, rng, scale)
            sensed = pos + rng.normal(0.0, config.sensing_noise_m, pos.shape) if config.sensing_noise_m > 0 else pos
            rows.setdefault(L, []).append((pos, sensed, member, i))
    return {
        L: FlightGroup(np.stack([r[0] for r in rs]), np.stack([r[1] for r in rs]),
                       np.array([r[2] for r in rs]), np.array([r[3] for r in rs]))
        for L, rs in sorted(rows.items())
    }


def make_dataset(path: str | Path, config: DatasetConfig = DatasetConfig(), progress: bool = True) -> dict[str, int]:
    """Fly and save every split; returns the number of windows per split."""
    config.validate()
    arrays: dict[str, np.ndarray] = {}
    counts, holds = {}, []
    for split in SPLITS:
        groups = fly_split(config, split)
        for L, g in groups.items():
            arrays[f"{split}_L{L}_positions"] = g.positions
            if config.sensing_noise_m > 0:
                arrays[f"{split}_L{L}_sensed"] = g.sensed
            arrays[f"{split}_L{L}_member"] = g.member.astype("U16")
            arrays[f"{split}_L{L}_flight"] = g.flight
        s = Split(groups, config.track_length, config.horizon, config.stride)
        counts[split] = s.num_windows()
        for L, g in groups.items():
            per = len(g.window_index(config.track_length, config.horizon, config.stride)) // len(g.positions)
            for m in sorted(set(g.member.tolist())):
                holds.append({"split": split, "member": m, "num_uavs": L, "flights": int((g.member == m).sum()),
                              "windows": int((g.member == m).sum()) * per})
        if progress:
            print(f"{split}: {counts[split]} windows from {sum(len(g.positions) for g in groups.values())} flights")
    meta = {
        "format": DATASET_FORMAT,
        "config": dataclasses.asdict(config),
        "members": {m: dataclasses.asdict(MEMBERS[m]) for m in config.members},
        "holds": holds,
        "windows": counts,
    }
    arrays["meta"] = np.array(json.dumps(meta))
    atomic_write(path, lambda fh: np.savez_compressed(fh, **arrays))
    return counts


def load_dataset(path: str | Path) -> dict[str, Split]:
    """Read a :func:`make_dataset` file; a damaged or foreign file is a ValueError naming it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"dataset {path} does not exist (make one with `covert-uav make-dataset`)")
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            if meta.get("format") != DATASET_FORMAT:
                raise ValueError(f"format {meta.get('format')!r} is not {DATASET_FORMAT!r}")
            cfg = meta["config"]
            out = {}
            for split in SPLITS:
                groups = {}
                for key in data.files:
                    if key.startswith(f"{split}_L") and key.endswith("_positions"):
                        L = int(key[len(split) + 2 : -len("_positions")])
                        pre = f"{split}_L{L}_"
                        pos = data[pre + "positions"]
                        sensed = data[pre + "sensed"] if pre + "sensed" in data.files else pos
                        groups[L] = FlightGroup(pos, sensed, data[pre + "member"], data[pre + "flight"])
                out[split] = Split(dict(sorted(groups.items())), cfg["track_length"], cfg["horizon"], cfg["stride"],
                                   meta["members"])
    except (KeyError, ValueError, OSError, json.JSONDecodeError, zlib.error) as err:
        raise ValueError(f"{path}: not a readable dataset ({err})") from None
    return out


def dataset_meta(path: str | Path) -> dict:
    """The settings and the table of what a dataset holds."""
    with np.load(Path(path), allow_pickle=False) as data:
        return json.loads(str(data["meta"]))
