"""The benchmark's rows: controller/predictor pairings, their variants, and how each is built.

A *pairing* (a row) is a controller from :mod:`baselines` and the predictor the
environment uses to forecast the UAVs for it (``"oracle"``: the true future), as a
token ``controller+predictor[:variant][*scale]``. Episode e of every row of a task
runs with the same env seed, so all rows see the same node layouts, fading and UAV
flights (the simulator draws them independently of the powers and of the predictor).
Each row's episodes are :func:`covert_uav.evaluation.run_episodes` calls; the tasks
are :mod:`covert_uav.suite`'s, the runs :mod:`covert_uav.results`', the statistics
:mod:`covert_uav.stats`'.

The bound is ``covert_first+oracle:nomargin`` (the true future, no margin: no
detection, the most links a covertness-first plan can have); ``covert_first+oracle``
pays the default 10 m + 2.5 m/s margin it does not need.

Python API::

    from covert_uav import benchmark
    rows, ratios = benchmark.run_benchmark(benchmark.parse_pairings("per_node,silence"), ["paper"],
                                           episodes=1, steps=100, seed=0)
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from covert_env.validation import did_you_mean, unknown_name

from .evaluation import METRIC_NAMES

#: controllers that load a trained policy per preset (a row is skipped with a note where none fits)
LEARNED_CONTROLLERS = ("rl_gate", "rl_gate_shared", "rl_power", "rl_power_shared")
HARD_PRESETS = ("hard", "hard_flocking", "hard_flocking_noisy")

#: (controller, predictor, variant, presets) of the preset rows (``--preset`` and the ``paper``
#: suite); predictor None: the RL policy's own choice; variant "": the controller's default
#: options; presets None: every preset, else only those (two_way's MILP takes tens of ms a
#: step, so it runs on the paper preset only).
DEFAULT_PAIRINGS: tuple[tuple[str, str | None, str, tuple[str, ...] | None], ...] = (
    ("uniform", "oracle", "", None),
    ("per_node", "oracle", "", None),
    ("two_way", "oracle", "", ("paper",)),
    ("covert_first", "oracle", "", None),
    ("covert_first", "oracle", "nomargin", None),
    ("per_node", "gkae", "", None),
    ("covert_first", "gkae", "", None),
    ("covert_first", "gkae", "nomargin", None),
    ("covert_first", "constant_turn", "", None),
    ("covert_first", "constant_turn", "nomargin", None),
    ("per_node", "last_seen", "", None),
    ("covert_first", "last_seen", "", None),
    ("covert_first", "last_seen", "speedmargin", None),
    ("covert_first", "gkae+tracker", "calibrated", None),
    ("covert_first", "constant_turn", "calibrated", None),
    ("full_power", "oracle", "", None),
    ("silence", "oracle", "", None),
    ("rl_gate", None, "", None),
    ("rl_gate", "last_seen", "", HARD_PRESETS),
    ("rl_gate", "gkae+tracker", "", ("hard_flocking_noisy",)),
    ("rl_gate_shared", None, "", HARD_PRESETS),
    ("rl_power", None, "", HARD_PRESETS),
    ("rl_power_shared", None, "", HARD_PRESETS),
)

VARIANTS = ("nomargin", "speedmargin", "calibrated", "network")
#: the controllers that take covert_first's margins (its variants and the margin scale)
MARGIN_CONTROLLERS = ("covert_first", "covert_connected")
#: variants whose radius a margin scale multiplies (the default margin too)
SCALABLE = ("", "speedmargin", "calibrated")
#: controllers whose result does not depend on the forecast: their rows drop "+predictor"
FORECAST_FREE = ("full_power", "silence")
DEFAULT_PRESETS = ("paper", "hard", "hard_flocking", "hard_flocking_noisy")
#: constructor options the benchmark passes: a node budget, never a wall-clock limit, so
#: that the same seed gives the same numbers on an idle and on a loaded machine
BENCHMARK_OPTIONS: dict[str, dict[str, Any]] = {"two_way": {"node_limit": 2000}}
#: the calibrated variant's coverage
CALIBRATED_COVERAGE = 0.95

#: the keys of a result row that name it, then its metrics (the CSV adds each metric's interval)
ROW_KEYS = ("task", "controller", "role", "preset", "predictor", "detector", "episodes", "steps_per_episode", "seed")
RESULT_KEYS = (*ROW_KEYS, *METRIC_NAMES)


def _variant_options(variant: str, config: Any, predictor: str | None = None) -> dict[str, Any]:
    """Constructor options of a named covert_first variant (row label ``...:variant``).

    * ``nomargin``: trust the forecast exactly (right for the oracle: the bound).
    * ``speedmargin``: the radius a UAV can cover since it was last seen,
      (v + v_wind) * dt * (age_steps + 1): a guaranteed bound for ``last_seen``
      forecasts (the observation describes the step after the age).
    * ``calibrated``: the row's predictor's calibrated 95% error radius at the
      forecast's age, from the shipped table or calibrated on demand for this scenario
      (:func:`predictors.evaluation.radius_cache.radius_for`).
    * ``network``: hold the network's detection probability at epsilon instead of
      each UAV's (radiometer; the same as the default under threshold detectors).
    """
    if variant == "nomargin":
        return {"margin_m": 0.0, "margin_rate_mps": 0.0}
    if variant == "speedmargin":
        speed = config.uav.uav_speed_mps + config.uav.wind_speed_mps
        return {"margin_m": speed * config.dt_s, "margin_rate_mps": speed}
    if variant == "calibrated":
        if predictor in (None, "oracle"):
            raise ValueError("the calibrated variant needs the row's predictor (not the oracle)")
        return {"calibrated": predictor}
    if variant == "network":
        return {"covertness": "network"}
    raise unknown_name("variant", variant, list(VARIANTS))


@dataclass(frozen=True)
class Pairing:
    """One row: ``controller+predictor[:variant][*scale]``; ``scale`` multiplies covert_first's
    margin radius (the frontier sweeps it); ``presets``: where the row runs (None: everywhere)."""

    controller: str
    predictor: str | None
    variant: str = ""
    presets: tuple[str, ...] | None = field(default=None, compare=False)
    scale: float = 1.0

    def runs_on(self, preset: str) -> bool:
        return self.presets is None or preset in self.presets

    @property
    def label(self) -> str:
        if self.controller in FORECAST_FREE:
            return self.controller
        text = f"{self.controller}+{self.predictor}" + (f":{self.variant}" if self.variant else "")
        return text + (f"*{self.scale:g}" if self.scale != 1.0 else "")


def pairing(controller: str, predictor: str | None, variant: str = "", scale: float = 1.0) -> Pairing:
    """A Pairing with the margin scale folded in: scale 0 is the ``nomargin`` variant."""
    if scale == 0.0 and variant in SCALABLE:
        return Pairing(controller, predictor, "nomargin")
    return Pairing(controller, predictor, variant, scale=float(scale))


def predictor_names() -> list[str]:
    """Predictor names a row may name: ``oracle`` and the registry's (each also as NAME+tracker)."""
    import predictors

    return ["oracle", *predictors.available(), *(f"{n}{predictors.TRACKED_SUFFIX}" for n in predictors.available())]


def parse_token(token: str) -> Pairing | str:
    """``controller+predictor[:variant][*scale]`` -> Pairing, or a bare controller name (str).
    An unknown controller, predictor, variant or scale is a ValueError naming it."""
    import baselines

    body, star, scale_text = token.partition("*")
    name, _, rest = body.partition("+")
    predictor, _, variant = rest.partition(":")
    name = baselines.canonical(name)  # an old name (rl, rl_shared) runs under its new one
    if name not in baselines.available():
        raise unknown_name("controller", name, baselines.available(), prefix=f"--controllers: in {token!r}: ")
    if predictor and predictor not in predictor_names():
        raise unknown_name("predictor", predictor, predictor_names(), prefix=f"--controllers: in {token!r}: ")
    if variant and (variant not in VARIANTS or name not in MARGIN_CONTROLLERS):
        raise ValueError(f"--controllers: unknown variant {variant!r} in {token!r}; {' and '.join(MARGIN_CONTROLLERS)} "
                         f"have {list(VARIANTS)}{did_you_mean(variant, VARIANTS)}")
    scale = 1.0
    if star:
        try:
            scale = float(scale_text)
        except ValueError:
            scale = -1.0
        if not (0.0 <= scale <= 1e3) or name not in MARGIN_CONTROLLERS or variant not in SCALABLE or not predictor:
            raise ValueError(f"--controllers: bad margin scale in {token!r}: covert_first+PREDICTOR[:variant]*S takes "
                             f"a number S in [0, 1000] with the variants {[v for v in SCALABLE if v]} or none")
    if not predictor:
        return name
    return pairing(name, predictor, variant, scale)


def parse_pairings(text: str | None) -> list[Pairing]:
    """``--controllers``: None for the preset defaults, else a comma list of controller names
    (every default pairing of that controller) or row tokens (:func:`parse_token`)."""
    defaults = [Pairing(*entry) for entry in DEFAULT_PAIRINGS]
    if text is None:
        return defaults
    out: list[Pairing] = []
    for token in (t.strip() for t in text.split(",")):
        if not token:
            continue
        parsed = parse_token(token)
        if isinstance(parsed, Pairing):
            out.append(parsed)
        else:
            matching = [Pairing(p.controller, p.predictor, p.variant) for p in defaults if p.controller == parsed]
            out.extend(matching or [Pairing(parsed, "oracle")])  # a controller with no default row: with the oracle
    if not out:
        raise ValueError(f"--controllers selected nothing from {text!r}")
    return list(dict.fromkeys(out))


def parse_presets(values: list[str] | None) -> list[str]:
    """``--preset`` (repeatable, each may be a comma list) -> preset names."""
    from covert_env.config import PRESETS

    if not values:
        return list(DEFAULT_PRESETS)
    names = [n.strip() for v in values for n in v.split(",") if n.strip()]
    for name in names:
        if name not in PRESETS:
            raise unknown_name("preset", name, sorted(PRESETS), prefix="--preset: ")
    return list(dict.fromkeys(names))


@dataclass(frozen=True)
class RowPlan:
    """A row ready to run anywhere (picklable): what a worker needs to rebuild it."""

    label: str
    pairing: Pairing
    controller: str
    options: dict[str, Any]
    predictor: str
    model_path: str | None

    def build(self, config: Any) -> tuple[Any, Any]:
        """(controller, predictor) for ``config``: the predictor fresh (a copy of one loaded per process)."""
        import baselines

        predictor = "oracle" if self.predictor == "oracle" else load_predictor(self.predictor, self.model_path)
        if predictor != "oracle":
            predictor.for_scenario(config)
        return baselines.get(self.controller, config, **self.options), predictor


_LOADED: dict[tuple[str, str | None], Any] = {}


def load_predictor(name: str, path: str | None = None) -> Any:
    """A fresh copy of predictor ``name`` (loaded once per process, from ``path`` if given)."""
    import predictors

    key = (name, path)
    if key not in _LOADED:
        _LOADED[key] = predictors.get(name, path=path) if path is not None else predictors.get(name)
    return copy.deepcopy(_LOADED[key])


class Resources:
    """Plans rows: loads each predictor once (from ``model_paths[name]`` when given), builds each
    controller once to check it, sizes calibrated radii (shipped or on demand); remembers what
    could not be loaded, so a missing optional model skips its rows with a note."""

    def __init__(self, note: Callable[[str], None] = print, model_paths: Mapping[str, str] | None = None,
                 progress: bool = True):
        self.note = note
        self.model_paths = dict(model_paths or {})
        self.progress = progress
        self._predictors: dict[str, Any] = {}
        self._failed: dict[str, str] = {}
        self._noted: set[str] = set()

    def predictor(self, name: str) -> Any | None:
        """``"oracle"``, a loaded predictor, or None (with a printed note) if unavailable."""
        if name == "oracle":
            return "oracle"
        if name in self._failed:
            return None
        if name not in self._predictors:
            try:
                self._predictors[name] = load_predictor(name, self.model_path(name))
            except (FileNotFoundError, ImportError, RuntimeError) as err:
                if self.model_path(name) is not None:  # a file the user named: any problem is an error
                    raise
                self._failed[name] = str(err)
                self.note(f"note: predictor {name!r} is not available ({err}); skipping its rows")
                return None
        return self._predictors[name]

    def note_predictor_file(self, controller: Any, name: str, config: Any) -> None:
        """Print, once per message, that a learned controller's policy was trained beside another
        model file of predictor ``name`` than this run loads (:mod:`baselines.predictor_record`)."""
        from baselines.predictor_record import mismatch_note

        meta = getattr(controller, "meta", None)
        if not isinstance(meta, Mapping):
            return
        where = f"{getattr(controller, 'name', 'the')} policy {str(getattr(controller, 'path', ''))!r}"
        text = mismatch_note(meta, name, config, self.model_path(self.run_name(name, config)), where,
                             hint=f"--model {name.split('+')[0]}=FILE")
        if text is not None and text not in self._noted:
            self._noted.add(text)
            self.note("note: " + text)

    def model_path(self, name: str) -> str | None:
        import predictors

        base = name[: -len(predictors.TRACKED_SUFFIX)] if name.endswith(predictors.TRACKED_SUFFIX) else name
        return self.model_paths.get(name, self.model_paths.get(base))

    def run_name(self, name: str | None, config: Any) -> str | None:
        """The predictor a row runs for ``name`` on ``config``, as the env resolves a name: a learned
        name on imperfect sensing runs through the tracker (:func:`predictors.scenario_name`; a model
        file of one's own for NAME then runs behind the tracker too)."""
        import predictors

        if name is None or name == "oracle":
            return name
        return predictors.scenario_name(name, config)

    def plan(self, p: Pairing, config: Any, preset: str, policies: Mapping[str, str] | None = None) -> RowPlan | None:
        """The row's plan on ``config`` (task base preset ``preset``), or None (noted) if it cannot run.
        ``policies``: {learned controller: policy file} trained for this task (else the preset's).
        The row keeps its label; its predictor is :meth:`run_name`'s."""
        import baselines

        key = f"controller:{p.label}:{preset}:{hash(config)}"
        if key in self._failed:
            return None
        options = dict(BENCHMARK_OPTIONS.get(p.controller, {}))
        learned = baselines.ALIASES.get(p.controller, p.controller) in LEARNED_CONTROLLERS
        run = self.run_name(p.predictor, config)
        try:
            if p.variant == "calibrated":
                options.update(calibrated=run, radii=self.radii(run, config))
            elif p.variant:
                options.update(_variant_options(p.variant, config, run))
            if p.scale != 1.0:
                options["margin_scale"] = p.scale
            if learned and p.controller in (policies or {}):  # a policy trained for this task
                options["path"] = str(policies[p.controller])
            elif learned:  # the shipped policy of this preset, trained with this predictor (gkae by default)
                options["preset"] = preset
            if learned:
                if p.predictor is not None:
                    options["predictor"] = p.predictor
            controller = baselines.get(p.controller, config, **options)
        except (FileNotFoundError, ImportError, RuntimeError) + ((ValueError,) if learned else ()) as err:
            self._failed[key] = str(err)
            self.note(f"note: row {p.label if p.predictor else p.controller} is not available on this task (preset {preset!r}): {err}; "
                      "skipping it")
            return None
        name = p.predictor or rl_predictor(controller, self)
        run = self.run_name(name, config)
        if self.predictor(run) is None:
            return None
        if learned:
            self.note_predictor_file(controller, name, config)
            options["predictor"] = name
        return RowPlan(Pairing(p.controller, name, p.variant, scale=p.scale).label, p, p.controller, options, run,
                       self.model_path(run))

    def radii(self, name: str, config: Any) -> np.ndarray:
        """The calibrated radii of predictor ``name`` on ``config`` (shipped table, cache or a new calibration)."""
        from predictors.evaluation.radius_cache import radius_for

        return radius_for(name, config, CALIBRATED_COVERAGE, model_path=self.model_path(name),
                          progress=True if self.progress else None)


def rl_predictor(controller: Any, resources: Resources) -> str:
    """The predictor the RL policy is paired with: the one it was trained with if it
    names one (attribute ``predictor_name`` or ``predictor``, or ``meta["predictor"]``),
    else gkae (oracle when gkae cannot be loaded)."""
    meta = getattr(controller, "meta", None)
    candidates = [getattr(controller, "predictor_name", None), getattr(controller, "predictor", None)]
    if isinstance(meta, dict):
        candidates.append(meta.get("predictor"))
    for value in candidates:
        if isinstance(value, str) and value:
            return value
    return "gkae" if resources.predictor("gkae") is not None else "oracle"


def run_benchmark(
    pairings: list[Pairing],
    presets: list[str],
    episodes: int,
    steps: int,
    seed: int,
    note: Callable[[str], None] = print,
    progress: bool = True,
    overrides: Mapping[str, Any] | None = None,
    model_paths: Mapping[str, str] | None = None,
    workers: int | None = 1,
) -> tuple[list[dict[str, Any]], dict[tuple[str, str], np.ndarray]]:
    """Run every pairing on every preset (with configuration ``overrides``, e.g.
    ``{"detector": "per_node"}``), each preset a task; return the result rows (keys
    :data:`RESULT_KEYS`, with ``ci``: each metric's interval) and, per (label, preset),
    the rx_ratio of every step (for the plots)."""
    from .results import run_tasks
    from .suite import Task

    tasks, rows_of = [], {}
    for preset in presets:
        task = Task(preset, f"preset {preset!r}", "a shipped scenario", preset, dict(overrides or {}),
                    episodes=episodes, steps=steps, seed=seed, frontiers=())
        tasks.append(task)
        rows_of[task.name] = [p for p in pairings if p.runs_on(preset)]
    results = run_tasks(tasks, rows=rows_of, note=note, progress=progress, model_paths=model_paths,
                        workers=workers, reference=None)
    rows = [row for r in results for row in r.json_rows()]
    ratios = {(label, r.task.name): row.evaluation.records.rx_ratio for r in results for label, row in r.rows.items()}
    return rows, ratios
