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
    task.seeds()                               # [200, 201, ..., 215]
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
#: covertness-first with their calibrated radii, the closed form (not covert), the learned
#: gates and the plain RL power policies (skipped with a note where no policy fits). ``gkae``
#: is resolved per task as the env resolves it (:func:`predictors.scenario_name`): the clean-track
#: model where sensing is perfect, the tracked one (``gkae+tracker``) where it is not
DEFAULT_ROWS: tuple[str, ...] = (
    BOUND,
    BASELINE,
    "covert_first+gkae:calibrated",
    "covert_first+constant_turn:calibrated",
    "per_node+gkae",
    "rl_gate",
    "rl_gate_shared",
    "rl_power",
    "rl_power_shared",
)
#: forecasters whose margin frontier a task sweeps when it names none (``gkae`` resolved per task, as above)
DEFAULT_FRONTIERS: tuple[str, ...] = ("last_seen", "constant_turn", "gkae")


@dataclass(frozen=True)
class Task:
    """One benchmark scenario. ``hard_because`` / ``why_care``: one line each, printed with
    its table. ``overrides``: configuration fields over ``preset``. ``rows``: row tokens
    (None: :data:`DEFAULT_ROWS`); ``frontiers``: forecasters to sweep the margin of (None:
    :data:`DEFAULT_FRONTIERS`, () none); ``policies``: {learned controller: policy file trained
    on this task's config} (a learned row without one loads its base preset's policy, which
    refuses a scenario it was not trained on: the row is skipped with a note). Episodes use
    env seeds ``seed .. seed + episodes - 1``."""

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
    policies: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.name or not self.name.replace("_", "").isalnum():
            raise ValueError(f"task name must be letters, digits and '_', got {self.name!r}")
        object.__setattr__(self, "overrides", dict(self.overrides))
        object.__setattr__(self, "policies", dict(self.policies))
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
                "frontiers": list(self.frontier_forecasters()), "policies": dict(self.policies)}


# the measured tasks (benchmarks/suite_selection.py measured the candidates; docs/benchmark.md)
_EIGHT_LOW = {"num_uavs": 8, "uav_altitude_m": 100.0}
_EVERY_15_S = {"sensing_interval": 150, "prediction_horizon": 150}
_EVERY_12_S = {"sensing_interval": 120, "prediction_horizon": 120}

TASKS: dict[str, Task] = {t.name: t for t in (
    Task("sparse_circling",
         "8 UAVs at 100 m circling in consensus, sensed every 15 s: regular, but far from the last fix",
         "what prediction buys at most: a model of the motion forecasts it almost exactly",
         "hard", {**_EIGHT_LOW, **_EVERY_15_S}, seed=100),
    Task("sparse_sensing",
         "8 manoeuvring UAVs at 100 m, sensed every 15 s: a forecast must hold through several turns",
         "rare tracks are the common case; the forecast decides how many nodes may talk",
         "hard_flocking", {**_EIGHT_LOW, **_EVERY_15_S}, seed=200),
    Task("sparse_patrol",
         "8 UAVs patrolling waypoints at 100 m, sensed every 15 s: the next turn is unseen",
         "a surveillance pattern the forecasters do not capture: the gap to the bound stays open",
         "patrol", {**_EIGHT_LOW, "target_snr_db": 15.0, **_EVERY_15_S}, seed=300),
    Task("noisy_tracks",
         "tracks 5 m noisy, 20% dropped, 2 s late, every 12 s: calibrated radii grow with the noise",
         "real sensing is imperfect; can a forecaster beat the guaranteed speed bound despite it?",
         "hard_flocking", {**_EIGHT_LOW, "uav_altitude_m": 120.0, **_EVERY_12_S, "sensing_noise_m": 5.0,
                           "sensing_dropout": 0.2, "sensing_delay_steps": 20}, seed=400),
    Task("low_dense_swarm",
         "12 manoeuvring UAVs at 80 m, sensed every 10 s: almost every node is near some UAV",
         "dense, low surveillance is where covertness costs the most links",
         "hard_flocking", {"num_uavs": 12, "uav_altitude_m": 80.0, "sensing_interval": 100,
                           "prediction_horizon": 100}, seed=600),
    Task("large_network",
         "50 nodes in 350 m under 8 UAVs at 120 m, sensed every 12 s: more nodes near each UAV",
         "networks grow: does the value of forecasting hold at twice the nodes?",
         "hard_flocking", {**_EIGHT_LOW, "uav_altitude_m": 120.0, **_EVERY_12_S, "num_nodes": 50,
                           "cluster_side_m": 350.0}, seed=700),
)}
#: the main job's tasks, graded by how much of the gap forecasting closes (no frontier sweeps:
#: each forecaster's value is read off its calibrated row; the full suite sweeps the margins)
DEFAULT_TASKS = ("sparse_circling", "sparse_sensing", "sparse_patrol")
#: the main job's episode length: two sensing cycles of 150 steps (the tasks themselves, as
#: ``--task NAME`` and the full suite run them: 450), so that the default run stays a few
#: minutes on two cores with 16 episodes per row
DEFAULT_STEPS = 300
#: rows of the shipped presets (the ``paper`` family)
PAPER_ROWS: tuple[str, ...] = (
    "uniform+oracle", "per_node+oracle", BOUND, "covert_first+oracle", BASELINE,
    "covert_first+gkae", "covert_first+gkae+tracker:calibrated", "covert_first+constant_turn:calibrated",
    "per_node+gkae", "full_power", "silence", "rl", "rl_shared",
)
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
    f"preset_{name}": Task(f"preset_{name}", f"preset {name!r} as shipped (docs/environments.md)",
                           "the paper's setting and its variants, where the shipped policies run",
                           name, {}, episodes=16, steps=400, seed=0, frontiers=(),
                           rows=PAPER_ROWS + (("two_way+oracle",) if name == "paper" else ()))
    for name in ("paper", "hard", "hard_flocking", "hard_flocking_noisy")
}

SUITES: dict[str, tuple[Task, ...]] = {
    "default": tuple(TASKS[n].replace(frontiers=(), steps=DEFAULT_STEPS) for n in DEFAULT_TASKS),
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
