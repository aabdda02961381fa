"""The benchmark's task suite: named scenarios where methods differ, each with its rows.

A :class:`Task` is a preset plus configuration overrides (any field of
:func:`covert_env.config.make_config`), a seed block (episode e uses env seed
``seed + e``, the same for every row) and the rows to run on it. A *suite* is a
tuple of tasks in :data:`SUITES`; ``covert-uav benchmark --suite NAME`` runs one.
The rows are tokens as ``--controllers`` takes them (``controller+predictor[:variant]``,
see :mod:`covert_uav.benchmark`); a task without its own rows runs
:data:`DEFAULT_ROWS`. Adding a task is one entry below; adding a row to every task is
one token in :data:`DEFAULT_ROWS`::

    from covert_uav import suite

    task = suite.get_task("sparse_sensing")
    config = task.config()                     # the validated ScenarioConfig
    task.seeds()                               # [0, 1, ..., 15]
    suite.SUITES["default"]                    # the tasks `covert-uav benchmark` runs

Seeds below :data:`MAX_SEED` keep the benchmark's flights apart from the
validation flights the on-demand calibration uses (from 1,000,000 on, see
:mod:`predictors.training.windows`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping

from covert_env.config import PRESETS, ScenarioConfig, make_config
from covert_env.validation import check_integer, did_you_mean, unknown_name

#: the benchmark's seeds stay below the calibration's validation flights
MAX_SEED = 1_000_000
#: the bound and the safe baseline of the value of prediction (docs: covert_uav.frontier)
BOUND = "covert_first+oracle:nomargin"
BASELINE = "covert_first+last_seen:speedmargin"

#: rows of a task that names none: the bound, the baseline, the forecasters driving
#: covertness-first with their calibrated radii, the default-margin oracle, the closed
#: form (not covert) and the learned gates (skipped with a note where no policy fits)
DEFAULT_ROWS: tuple[str, ...] = (
    BOUND,
    BASELINE,
    "covert_first+gkae+tracker:calibrated",
    "covert_first+constant_turn:calibrated",
    "covert_first+oracle",
    "per_node+gkae+tracker",
    "rl",
    "rl_shared",
)
#: forecasters whose margin frontier a task sweeps when it names none
DEFAULT_FRONTIERS: tuple[str, ...] = ("last_seen", "constant_turn", "gkae+tracker")


@dataclass(frozen=True)
class Task:
    """One benchmark scenario. ``hard_because`` / ``why_care``: one line each, printed with
    its table. ``overrides``: configuration fields over ``preset``. ``rows``: row tokens
    (None: :data:`DEFAULT_ROWS`); ``frontiers``: forecasters to sweep the margin of (None:
    :data:`DEFAULT_FRONTIERS`, () none). Episodes use env seeds ``seed .. seed + episodes - 1``."""

    name: str
    hard_because: str
    why_care: str
    preset: str = "paper"
    overrides: Mapping[str, Any] = field(default_factory=dict)
    episodes: int = 16
    steps: int = 450
    seed: int = 0
    rows: tuple[str, ...] | None = None
    frontiers: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if not self.name or not self.name.replace("_", "").isalnum():
            raise ValueError(f"task name must be letters, digits and '_', got {self.name!r}")
        object.__setattr__(self, "overrides", dict(self.overrides))
        check_integer("episodes", self.episodes, minimum=1)
        check_integer("steps", self.steps, minimum=1)
        check_integer("seed", self.seed, minimum=0)
        if self.seed + self.episodes > MAX_SEED:
            raise ValueError(f"task {self.name!r}: seeds {self.seed} .. {self.seed + self.episodes - 1} reach the "
                             f"validation flights (from {MAX_SEED}); use seeds below {MAX_SEED}")
        try:
            self.config()
        except ValueError as err:
            raise ValueError(f"task {self.name!r}: {err}") from None
        for key in ("rows", "frontiers"):
            value = getattr(self, key)
            if value is not None:
                object.__setattr__(self, key, tuple(value))

    def config(self, **extra: Any) -> ScenarioConfig:
        """The task's validated config; ``extra`` fields (e.g. from ``--set``) go over its own."""
        return make_config(self.preset, **{**self.overrides, **extra})

    def seeds(self) -> list[int]:
        return [self.seed + e for e in range(self.episodes)]

    def row_tokens(self) -> tuple[str, ...]:
        return DEFAULT_ROWS if self.rows is None else self.rows

    def frontier_forecasters(self) -> tuple[str, ...]:
        return DEFAULT_FRONTIERS if self.frontiers is None else self.frontiers

    def replace(self, **changes: Any) -> "Task":
        """A copy with some fields changed (e.g. fewer episodes), validated."""
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "hard_because": self.hard_because, "why_care": self.why_care,
                "preset": self.preset, "overrides": dict(self.overrides), "episodes": self.episodes,
                "steps": self.steps, "seed": self.seed, "rows": list(self.row_tokens()),
                "frontiers": list(self.frontier_forecasters())}


# the measured tasks (docs/benchmark.md shows the measurements they were chosen from)
_SPARSE = {"num_uavs": 8, "uav_altitude_m": 100.0, "sensing_interval": 150, "prediction_horizon": 150}

TASKS: dict[str, Task] = {t.name: t for t in (
    Task("sparse_sensing",
         "8 manoeuvring UAVs at 100 m, seen only every 15 s: forecasts age far beyond a turn",
         "a central unit that tracks the swarm rarely must forecast, not guess from the last fix",
         "hard_flocking", _SPARSE, seed=100),
)}
#: covert connectivity (covert_connected against the controllers that ask for links or for
#: covertness), the same forecasters and margins for each; two_way's MILP is slow: two rows
_CONNECTIVITY_ROWS = (
    "covert_connected+oracle:nomargin", BOUND, "two_way+oracle", "per_node+oracle",
    "covert_connected+gkae+tracker:calibrated", "covert_first+gkae+tracker:calibrated", "two_way+gkae+tracker",
    "per_node+gkae+tracker",
    "covert_connected+gkae", "covert_first+gkae", "per_node+gkae",
    "covert_connected+constant_turn:calibrated", "covert_first+constant_turn:calibrated", "per_node+constant_turn",
    "covert_connected+last_seen:speedmargin", BASELINE, "per_node+last_seen",
)
CONNECTIVITY_TASKS: dict[str, Task] = {t.name: t for t in (
    Task("connectivity",
         "the covertness-first plan serves nodes one by one: its two-way graph falls apart near a UAV",
         "an operator needs the nodes to reach each other (and a command post, node 0) over links no UAV hears",
         "hard_flocking", {"sink_nodes": (0,)}, episodes=16, steps=400, seed=0, rows=_CONNECTIVITY_ROWS, frontiers=()),
    Task("connectivity_noisy",
         "as connectivity, with 1 m of sensing noise: forecasts from noisy tracks need calibrated margins",
         "the same operator, with a realistic sensor",
         "hard_flocking_noisy", {"sink_nodes": (0,)}, episodes=16, steps=400, seed=0, rows=_CONNECTIVITY_ROWS,
         frontiers=()),
)}
#: the shipped presets as tasks (the ``paper`` family)
PAPER_TASKS: dict[str, Task] = {
    f"preset_{name}": Task(f"preset_{name}", f"preset {name!r} as shipped", "the paper's setting and its variants",
                           name, {}, episodes=16, steps=400, seed=0, frontiers=())
    for name in ("paper", "hard", "hard_flocking", "hard_flocking_noisy")
}

SUITES: dict[str, tuple[Task, ...]] = {
    "default": tuple(TASKS.values()),
    "paper": tuple(PAPER_TASKS.values()),
    "full": tuple(TASKS.values()) + tuple(PAPER_TASKS.values()) + tuple(CONNECTIVITY_TASKS.values()),
    "connectivity": tuple(CONNECTIVITY_TASKS.values()),
}


def get_suite(name: str) -> tuple[Task, ...]:
    if name not in SUITES:
        raise unknown_name("suite", name, sorted(SUITES))
    return SUITES[name]


def get_task(name: str) -> Task:
    """A task of any suite by name (``preset_NAME`` for each preset of :data:`PRESETS`)."""
    known = {**TASKS, **PAPER_TASKS, **CONNECTIVITY_TASKS}
    if name in known:
        return known[name]
    if name.startswith("preset_") and name[len("preset_"):] in PRESETS:
        preset = name[len("preset_"):]
        return Task(name, f"preset {preset!r} as shipped", "one of the shipped scenarios", preset, frontiers=())
    raise ValueError(f"unknown task {name!r}; expected one of {sorted(known)} or preset_<preset>"
                     + did_you_mean(name, [*known, *(f"preset_{p}" for p in PRESETS)]))


def task_config(task: Task | str, **extra: Any) -> ScenarioConfig:
    """The config of a task (or task name), with ``extra`` fields over it."""
    return (get_task(task) if isinstance(task, str) else task).config(**extra)
