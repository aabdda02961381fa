"""Track/future windows cut from simulated swarm flights, split by seed.

A *window* is a sensed track of ``track_length`` positions followed by the
``horizon`` true positions after it: what a predictor sees and what it must
forecast. Windows come from :func:`covert_env.mobility.simulate_trajectory`,
one flight per seed. Splits use disjoint seed ranges, so no flight appears in
two splits:

=========  ==========================
split      flight seeds
=========  ==========================
train      ``SPLIT_SEED_BASE["train"] + i``
val        ``SPLIT_SEED_BASE["val"] + i``
test       ``SPLIT_SEED_BASE["test"] + i``
=========  ==========================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covert_env.config import ScenarioConfig, make_config
from covert_env.mobility import simulate_trajectory

SPLIT_SEED_BASE = {"train": 0, "val": 1_000_000, "test": 2_000_000}


@dataclass(frozen=True)
class Windows:
    """``tracks`` (M, H, L, 3) m and ``futures`` (M, horizon, L, 3) m, with the preset they came from."""

    tracks: np.ndarray
    futures: np.ndarray
    preset: str

    def __len__(self) -> int:
        return len(self.tracks)


def flight_seeds(split: str, num_flights: int) -> list[int]:
    if split not in SPLIT_SEED_BASE:
        raise ValueError(f"split must be one of {sorted(SPLIT_SEED_BASE)}, got {split!r}")
    return [SPLIT_SEED_BASE[split] + i for i in range(num_flights)]


def cut_windows(trajectory: np.ndarray, track_length: int, horizon: int, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """All windows of one trajectory (T, L, 3) starting every ``stride`` steps."""
    T = len(trajectory)
    span = track_length + horizon
    if T < span:
        raise ValueError(f"trajectory of {T} steps is shorter than track_length + horizon = {span}")
    starts = np.arange(0, T - span + 1, stride)
    idx = starts[:, None] + np.arange(span)[None, :]
    windows = trajectory[idx]  # (M, span, L, 3)
    return windows[:, :track_length], windows[:, track_length:]


def make_windows(
    preset: str | ScenarioConfig,
    split: str,
    num_flights: int,
    flight_steps: int = 1200,
    track_length: int = 10,
    horizon: int = 80,
    stride: int = 20,
) -> Windows:
    """Windows from ``num_flights`` flights of ``flight_steps`` steps of one preset's swarm."""
    config = make_config(preset) if isinstance(preset, str) else preset
    name = preset if isinstance(preset, str) else config.uav.mobility
    tracks, futures = [], []
    for seed in flight_seeds(split, num_flights):
        trajectory = simulate_trajectory(config, flight_steps, np.random.default_rng(seed))
        tr, fu = cut_windows(trajectory, track_length, horizon, stride)
        tracks.append(tr)
        futures.append(fu)
    return Windows(np.concatenate(tracks), np.concatenate(futures), name)


def fit_default_dmd(flights: int = 3):
    """The shipped DMD (``predictors/models/dmd.json``) fitted afresh: ``flights`` train-split
    flights each of "paper" and "flocking", cut into disjoint 90-step windows. Deterministic;
    ``python -m predictors.training.windows`` writes it."""
    from predictors.classical.dmd import DelayDMD

    return DelayDMD().fit([make_windows(preset, "train", flights, stride=90) for preset in ("paper", "flocking")])


if __name__ == "__main__":
    from predictors.classical.dmd import DEFAULT_PATH

    print(f"wrote {fit_default_dmd().save(DEFAULT_PATH)}")
