"""Run tasks and summarise them: rows with intervals, paired differences, frontiers.

:func:`run_task` (one :class:`~covert_uav.suite.Task`) and :func:`run_tasks` (several,
all their episodes in one pool of workers) plan each row
(:class:`covert_uav.benchmark.Resources`: calibrated radii sized here, with a progress
bar, before any worker starts), run its episodes (:func:`covert_uav.runner.execute`) and
return one :class:`TaskResult` per task::

    from covert_uav import results, suite

    r = results.run_task(suite.get_task("sparse_sensing"), workers=2)
    r.estimate("covert_first+gkae:calibrated", "link_satisfaction")   # Estimate
    r.difference("covert_first+gkae:calibrated", "link_satisfaction")  # vs the bound, paired
    r.value_of_prediction("gkae")                                      # frontier.value_of_prediction
    r.json_rows()                                                              # what --json writes

Every row of a task uses one matrix of resampled episodes, drawn from a generator seeded
by the task's name (:func:`task_rng`), so intervals are reproducible and every
difference between two rows is paired.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from . import frontier as fr
from .benchmark import Pairing, Resources, RowPlan, parse_token
from .evaluation import METRIC_NAMES, Evaluation, concatenate
from .stats import Estimate, difference, metric_intervals, resample_indices
from .suite import BASELINE, BOUND, Task

#: seed of the bootstrap's generators (with the task's name)
STATS_SEED = 18
#: roles of named rows in tables and JSON
ROLES = {BOUND: "bound", BASELINE: "baseline", "covert_first+oracle": "oracle with default margin"}


def task_rng(name: str) -> np.random.Generator:
    """The generator of a task's resample indices: fixed by the task's name."""
    return np.random.default_rng([STATS_SEED, zlib.crc32(name.encode())])


@dataclass(frozen=True)
class RowResult:
    label: str
    plan: RowPlan
    evaluation: Evaluation
    intervals: Mapping[str, Estimate]
    role: str = ""  # "bound", "baseline", "frontier" (run for a frontier only), ...


@dataclass
class TaskResult:
    """A task's rows (label -> RowResult, in run order), frontiers and paired comparisons."""

    task: Task
    config: Any
    rows: dict[str, RowResult]
    indices: np.ndarray  # (B, E): the resampled episodes every row's intervals use
    frontiers: tuple[str, ...] = ()
    reference: str | None = BOUND  # the row every paired difference is against by default
    curves: dict[str, fr.Curve] = field(default_factory=dict)  # forecaster -> frontier (filled at construction)
    settings: Mapping[str, Any] = field(default_factory=dict)  # config fields set over the task's (--set)

    def __post_init__(self) -> None:
        for forecaster in self.forecasters():
            self.curve(forecaster)

    def estimate(self, label: str, metric: str) -> Estimate:
        if label not in self.rows:
            raise KeyError(f"no row {label!r} in task {self.task.name!r}; rows: {list(self.rows)}")
        return self.rows[label].intervals[metric]

    def difference(self, label: str, metric: str, against: str | None = None) -> Estimate:
        """Row ``label`` minus row ``against`` (default: the reference row) on ``metric``, paired."""
        against = against or self.reference
        if against is None or against not in self.rows:
            raise KeyError(f"no reference row {against!r} in task {self.task.name!r}")
        return difference(self.estimate(label, metric), self.estimate(against, metric))

    def curve(self, forecaster: str) -> fr.Curve | None:
        """The forecaster's frontier: every covert_first row it drives (any margin), silence last."""
        if forecaster not in self.curves:
            points = [(label, r.plan.pairing.scale if r.plan.pairing.variant in ("", fr.base_variant(forecaster))
                       else float("nan"), r.intervals)
                      for label, r in self.rows.items()
                      if r.plan.controller == "covert_first" and r.plan.predictor == forecaster
                      and r.plan.pairing.variant != "network"]
            if not points:
                return None
            self.curves[forecaster] = fr.make_curve(forecaster, points)
        return self.curves[forecaster]

    def forecasters(self) -> list[str]:
        """Forecasters (not the oracle) that drive a covert_first row here, frontiers first."""
        found = [r.plan.predictor for r in self.rows.values() if r.plan.controller == "covert_first"]
        return [f for f in dict.fromkeys([*self.frontiers, *found]) if f != "oracle" and f in found]

    def value_at_detection(self, forecaster: str, level: float = fr.DETECTION_LEVEL) -> Estimate | None:
        curve = self.curve(forecaster)
        return None if curve is None else fr.value_at_detection(curve, level)

    def value_of_prediction(self, forecaster: str, level: float = fr.DETECTION_LEVEL) -> Estimate | None:
        """The share of the links gap between the baseline (last_seen:speedmargin) and the bound
        (oracle:nomargin) the forecaster closes at <= ``level`` detection; None without both rows."""
        x = self.value_at_detection(forecaster, level)
        if x is None or BOUND not in self.rows or BASELINE not in self.rows:
            return None
        return fr.value_of_prediction(x, self.estimate(BASELINE, "link_satisfaction"),
                                      self.estimate(BOUND, "link_satisfaction"))

    def json_rows(self) -> list[dict[str, Any]]:
        """One dict per row: names, metrics, ``ci`` ({metric: [low, high]}) and, with a reference,
        ``difference`` ({"against": row, metric: {value, low, high}}: this row minus it, paired)."""
        out = []
        for label, r in self.rows.items():
            m = r.evaluation.metrics.as_dict()
            row = {"task": self.task.name, "controller": label, "role": r.role, "preset": self.task.preset,
                   "predictor": r.plan.predictor, "detector": self.config.detection.detector,
                   "episodes": len(r.evaluation.episodes), "steps_per_episode": self.task.steps,
                   "seed": self.task.seed, **m,
                   "ci": {k: [r.intervals[k].low, r.intervals[k].high] for k in METRIC_NAMES}}
            if self.reference in self.rows:
                row["difference"] = {"against": self.reference, **{
                    k: self.difference(label, k).as_dict() for k in METRIC_NAMES if k != "steps"}}
            out.append(row)
        return out

    def summary(self) -> dict[str, Any]:
        """The task, its frontiers and each forecaster's value of prediction (JSON-ready)."""
        forecasters = self.forecasters()
        return {"task": self.task.as_dict(), "config": self.config.to_dict(), "reference": self.reference,
                "frontiers": {f: self.curve(f).as_dict() for f in forecasters},
                "links_at_1pct_detection": {f: _plain(self.value_at_detection(f)) for f in forecasters},
                "value_of_prediction": {f: _plain(self.value_of_prediction(f)) for f in forecasters}}


def _plain(est: Estimate | None) -> dict[str, Any] | None:
    return None if est is None else est.as_dict()


def _pairings(items: Sequence[str | Pairing], preset: str) -> list[Pairing]:
    """Rows from tokens (a bare controller name: with its own forecaster if learned, else the
    oracle) or Pairings (those limited to other presets dropped), duplicates removed."""
    out: list[Pairing] = []
    for item in items:
        parsed = item if isinstance(item, Pairing) else parse_token(item)
        if isinstance(parsed, str):
            parsed = Pairing(parsed, None if parsed.startswith("rl") else "oracle")
        if parsed.runs_on(preset):
            out.append(parsed)
    return list(dict.fromkeys(out))


def run_tasks(
    tasks: Sequence[Task],
    rows: Mapping[str, Sequence[str | Pairing]] | Sequence[str | Pairing] | None = None,
    frontiers: Sequence[str] | None = None,
    scales: Sequence[float] = fr.SCALES,
    overrides: Mapping[str, Any] | None = None,
    workers: int | None = 1,
    address: str | None = None,
    note: Callable[[str], None] = print,
    progress: bool = True,
    model_paths: Mapping[str, str] | None = None,
    reference: str | None = BOUND,
) -> list[TaskResult]:
    """Run every task's rows and frontiers. ``rows``: tokens or Pairings for every task, or
    {task name: rows}; None: each task's own. ``frontiers``: forecasters to sweep (None: each
    task's own). ``overrides``: config fields over every task's (``--set``). ``reference``: the
    row paired differences are against (when it ran)."""
    from tqdm import tqdm

    from .runner import Job, check_workers, chunk_seeds, execute

    workers = check_workers(workers)
    resources = Resources(note, model_paths, progress)
    planned: list[tuple[Task, Any, dict[str, RowPlan], tuple[str, ...], set[str]]] = []
    for task in tasks:
        config = task.config(**dict(overrides or {}))  # a bad override fails before anything runs
        own = rows.get(task.name, task.row_tokens()) if isinstance(rows, Mapping) else (rows or task.row_tokens())
        sweeps = task.frontier_forecasters() if frontiers is None else tuple(frontiers)
        core = _pairings(own, task.preset)
        extra = [p for f in sweeps for p in _pairings(fr.sweep_tokens(f, scales), task.preset) if p not in core]
        plans: dict[str, RowPlan] = {}
        core_labels: set[str] = set()
        for k, p in enumerate(core + list(dict.fromkeys(extra))):
            plan = resources.plan(p, config, task.preset, task.policies)
            if plan is not None and plan.label not in plans:
                plans[plan.label] = plan
                if k < len(core):
                    core_labels.add(plan.label)
        planned.append((task, config, plans, tuple(sweeps), core_labels))
    jobs, owners = [], []
    total_rows = sum(len(p[2]) for p in planned)
    for t, (task, config, plans, _, _) in enumerate(planned):
        flat = config.to_dict()
        for label, plan in plans.items():
            for chunk in chunk_seeds(task.seeds(), total_rows, workers):
                jobs.append(Job(len(owners), plan, flat, chunk, task.steps))
                owners.append((t, label))
    with tqdm(total=sum(j.total_steps for j in jobs), unit="step", smoothing=0.05, disable=not progress,
              desc=f"{len(tasks)} task(s), {total_rows} rows, {workers} worker(s)") as bar:
        parts = execute(jobs, workers, address, bar.update)
    out = []
    for t, (task, config, plans, sweeps, core_labels) in enumerate(planned):
        idx = resample_indices(task.episodes, task_rng(task.name))
        results = {}
        for label, plan in plans.items():
            evaluation = concatenate([part for (owner, part) in zip(owners, parts) if owner == (t, label)])
            role = ROLES.get(label, "" if label in core_labels else "frontier")
            results[label] = RowResult(label, plan, evaluation, metric_intervals(evaluation, idx), role)
        if reference not in (None, BOUND) and reference not in results:  # a reference the user named
            note(f"note: the reference row {reference} did not run on task {task.name}; no paired differences there")
        out.append(TaskResult(task, config, results, idx, sweeps, reference if reference in results else None,
                              settings=dict(overrides or {})))
    return out


def run_task(task: Task, rows: Sequence[str | Pairing] | None = None, frontiers: Sequence[str] | None = None,
             **options: Any) -> TaskResult:
    """:func:`run_tasks` for one task."""
    return run_tasks([task], rows=rows, frontiers=frontiers, **options)[0]


def payload(results: Sequence[TaskResult], command: Sequence[str] = (), suite: str | None = None,
            overrides: Mapping[str, Any] | None = None, run: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """What ``covert-uav benchmark`` writes as JSON: the settings (``set``: the --set fields), how
    intervals are computed, each task's summary and headline, every row; ``run`` holds what
    depends on the machine (workers, wall time), like the rows' timing metrics."""
    from .evaluation import INTERVALS, TIMING_METRICS
    from .stats import LEVEL, RESAMPLES
    from .tables import headline

    return {
        "command": list(command), "suite": suite, "set": dict(overrides or {}),
        "intervals": {"level": LEVEL, "resamples": RESAMPLES, "unit": "episode", "seed": STATS_SEED,
                      "method": dict(INTERVALS), "timing_metrics": list(TIMING_METRICS)},
        "tasks": [r.summary() for r in results],
        "headline": {r.task.name: headline(r) for r in results},
        "rows": [row for r in results for row in r.json_rows()],
        "run": dict(run or {}),
    }


def csv_keys() -> list[str]:
    """The CSV columns: the row's names, each metric with its interval, each paired difference."""
    from .benchmark import ROW_KEYS

    metrics = [k for m in METRIC_NAMES for k in (m, f"{m}_low", f"{m}_high")]
    differences = [k for m in METRIC_NAMES if m != "steps" for k in (f"{m}_minus_ref", f"{m}_minus_ref_low",
                                                                      f"{m}_minus_ref_high")]
    return [*ROW_KEYS, *metrics, "reference", *differences]


def csv_rows(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """JSON rows flattened to :func:`csv_keys`."""
    out = []
    for row in rows:
        flat = {k: v for k, v in row.items() if k not in ("ci", "difference")}
        for m, (low, high) in row.get("ci", {}).items():
            flat[f"{m}_low"], flat[f"{m}_high"] = low, high
        diff = row.get("difference") or {}
        flat["reference"] = diff.get("against")
        for m, d in diff.items():
            if m != "against":
                flat[f"{m}_minus_ref"], flat[f"{m}_minus_ref_low"], flat[f"{m}_minus_ref_high"] = d["value"], d["low"], d["high"]
        out.append(flat)
    return out
