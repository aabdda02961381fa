"""The controller benchmark: every controller/predictor pairing on the same seeds.

A *pairing* (a row) is a controller from :mod:`baselines` and the predictor
the environment uses to forecast the UAVs for it (``"oracle"``: the true
future). Episode e of every pairing runs with env seed ``seed + e``, so all
pairings see the same node layouts, fading and UAV flights (the simulator
draws them independently of the powers and of the predictor). Each row is
one :func:`covert_uav.evaluation.run_episodes` call; its metrics are those of
:mod:`covert_uav.evaluation`, pooled over every step of every episode.
``detected_when_feasible`` is the detection rate on the steps where the
controller said its problem was feasible at the forecast.

Python API::

    from covert_uav import benchmark
    rows, ratios = benchmark.run_benchmark(benchmark.parse_pairings("per_node,silence"), ["paper"],
                                           episodes=1, steps=100, seed=0)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from .evaluation import METRIC_NAMES, run_episodes

#: controllers that load a trained policy per preset (a row is skipped with a note where none fits)
LEARNED_CONTROLLERS = ("rl", "rl_shared")
HARD_PRESETS = ("hard", "hard_flocking", "hard_flocking_noisy")

#: (controller, predictor, variant, presets) run by default; predictor None: the RL
#: policy's own choice; variant "": the controller's default options, else a key of
#: :data:`VARIANTS`; presets None: every preset, else only those (two_way's MILP
#: takes tens of ms a step, so the default run solves it on the paper preset only).
DEFAULT_PAIRINGS: tuple[tuple[str, str | None, str, tuple[str, ...] | None], ...] = (
    ("uniform", "oracle", "", None),
    ("per_node", "oracle", "", None),
    ("two_way", "oracle", "", ("paper",)),
    ("covert_first", "oracle", "", None),
    ("covert_first", "oracle", "nomargin", None),
    ("uniform", "gkae", "", None),
    ("per_node", "gkae", "", None),
    ("covert_first", "gkae", "", None),
    ("covert_first", "gkae", "nomargin", None),
    ("covert_first", "kae", "", None),
    ("covert_first", "kae", "nomargin", None),
    ("covert_first", "constant_turn", "", None),
    ("covert_first", "constant_turn", "nomargin", None),
    ("per_node", "constant_velocity", "", None),
    ("covert_first", "constant_velocity", "", None),
    ("per_node", "last_seen", "", None),
    ("covert_first", "last_seen", "", None),
    ("covert_first", "last_seen", "speedmargin", None),
    ("covert_first", "gkae+tracker", "", None),
    ("covert_first", "gkae+tracker", "calibrated", None),
    ("covert_first", "constant_turn", "calibrated", None),
    ("covert_first", "last_seen", "calibrated", None),
    ("full_power", "oracle", "", None),
    ("silence", "oracle", "", None),
    ("rl", None, "", None),
    ("rl", "last_seen", "", HARD_PRESETS),
    ("rl", "gkae+tracker", "", ("hard_flocking_noisy",)),
    ("rl_shared", None, "", HARD_PRESETS),
)

VARIANTS = ("nomargin", "speedmargin", "calibrated", "network")
#: controllers whose result does not depend on the forecast: their rows drop "+predictor"
FORECAST_FREE = ("full_power", "silence")
DEFAULT_PRESETS = ("paper", "hard", "hard_flocking", "hard_flocking_noisy")
#: constructor options the benchmark passes: a node budget, never a wall-clock limit, so
#: that the same seed gives the same numbers on an idle and on a loaded machine
BENCHMARK_OPTIONS: dict[str, dict[str, Any]] = {"two_way": {"node_limit": 2000}}

#: the keys of a result row, in order (the CSV columns)
RESULT_KEYS = ("controller", "preset", "predictor", "detector", "episodes", "steps_per_episode", "seed", *METRIC_NAMES)


def _variant_options(variant: str, config: Any, predictor: str | None = None) -> dict[str, Any]:
    """Constructor options of a named covert_first variant (row label ``...:variant``).

    * ``nomargin``: trust the forecast exactly (right for the oracle).
    * ``speedmargin``: the radius a UAV can cover since it was last seen,
      (v + v_wind) * dt * (age_steps + 1): a guaranteed bound for ``last_seen``
      forecasts (the observation describes the step after the age).
    * ``calibrated``: the row's predictor's calibrated 95% error radius at the
      forecast's age (:mod:`predictors.evaluation.calibration`), of the form the scenario
      runs (:func:`predictors.scenario_name`).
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
        import predictors

        return {"calibrated": predictors.scenario_name(predictor, config)}  # the radii of what the env runs
    if variant == "network":
        return {"covertness": "network"}
    raise ValueError(f"unknown variant {variant!r}; expected one of {list(VARIANTS)}")


@dataclass(frozen=True)
class Pairing:
    controller: str
    predictor: str | None
    variant: str = ""
    presets: tuple[str, ...] | None = None  # None: run on every preset

    def runs_on(self, preset: str) -> bool:
        return self.presets is None or preset in self.presets

    @property
    def label(self) -> str:
        if self.controller in FORECAST_FREE:
            return self.controller
        return f"{self.controller}+{self.predictor}" + (f":{self.variant}" if self.variant else "")


def predictor_names() -> list[str]:
    """Predictor names a row may name: ``oracle`` and the registry's (each also as NAME+tracker)."""
    import predictors

    return ["oracle", *predictors.available(), *(f"{n}{predictors.TRACKED_SUFFIX}" for n in predictors.available())]


def parse_pairings(text: str | None) -> list[Pairing]:
    """``--controllers``: None for the defaults, else a comma list of controller names
    (every default pairing of that controller) or ``controller+predictor[:variant]`` tokens.
    An unknown controller, predictor or variant is a ValueError naming it and the valid names."""
    import baselines

    defaults = [Pairing(*entry) for entry in DEFAULT_PAIRINGS]
    if text is None:
        return defaults
    out: list[Pairing] = []
    for token in (t.strip() for t in text.split(",")):
        if not token:
            continue
        name, _, rest = token.partition("+")
        predictor, _, variant = rest.partition(":")
        if name not in baselines.available():
            raise ValueError(f"--controllers: unknown controller {name!r} in {token!r}; expected one of {baselines.available()}")
        if predictor and predictor not in predictor_names():
            raise ValueError(f"--controllers: unknown predictor {predictor!r} in {token!r}; expected one of {predictor_names()}")
        if variant and (variant not in VARIANTS or name != "covert_first"):
            raise ValueError(f"--controllers: unknown variant {variant!r} in {token!r}; covert_first has {list(VARIANTS)}")
        if predictor:
            out.append(Pairing(name, predictor, variant))
        else:
            matching = [Pairing(p.controller, p.predictor, p.variant) for p in defaults if p.controller == name]
            out.extend(matching or [Pairing(name, "oracle")])  # a controller with no default row: with the oracle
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
            raise ValueError(f"--preset: unknown preset {name!r}; expected one of {sorted(PRESETS)}")
    return list(dict.fromkeys(names))


class Resources:
    """Loads each predictor once (from ``model_paths[name]`` when given); remembers
    what could not be loaded, so a missing optional model skips its rows with a note."""

    def __init__(self, note: Callable[[str], None] = print, model_paths: Mapping[str, str] | None = None):
        self.note = note
        self.model_paths = dict(model_paths or {})
        self._predictors: dict[str, Any] = {}
        self._failed: dict[str, str] = {}

    def predictor(self, name: str, config: Any = None) -> Any | None:
        """``"oracle"``, a loaded predictor, or None (with a printed note) if unavailable. With a
        ``config``, a learned name resolves as the env resolves it (:func:`predictors.scenario_name`:
        through the tracker where sensing is imperfect)."""
        if name == "oracle":
            return "oracle"
        if config is not None and name not in self.model_paths:
            import predictors

            name = predictors.scenario_name(name, config)
        if name in self._failed:
            return None
        if name not in self._predictors:
            import predictors

            if name in self.model_paths:  # a file the user named: any problem is an error
                self._predictors[name] = predictors.get(name, path=self.model_paths[name])
                return self._predictors[name]
            try:
                self._predictors[name] = predictors.get(name)
            except (FileNotFoundError, ImportError, RuntimeError) as err:
                self._failed[name] = str(err)
                self.note(f"note: predictor {name!r} is not available ({err}); skipping its rows")
                return None
        return self._predictors[name]

    def controller(self, name: str, config: Any, preset: str, variant: str = "", predictor: str | None = None) -> Any | None:
        import baselines

        key = f"controller:{name}:{preset}:{variant}:{predictor}"
        if key in self._failed:
            return None
        options = dict(BENCHMARK_OPTIONS.get(name, {}))
        if variant:
            options.update(_variant_options(variant, config, predictor))
        learned = name in LEARNED_CONTROLLERS
        if learned:  # the shipped policy of this preset, trained with this predictor (gkae by default)
            options["preset"] = preset
            if predictor is not None:
                options["predictor"] = predictor
        try:
            return baselines.get(name, config, **options)
        except (FileNotFoundError, ImportError, RuntimeError) + ((ValueError,) if learned else ()) as err:
            self._failed[key] = str(err)
            self.note(f"note: controller {name!r} is not available on preset {preset!r} ({err}); skipping its row")
            return None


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
) -> tuple[list[dict[str, Any]], dict[tuple[str, str], np.ndarray]]:
    """Run every pairing on every preset (with configuration ``overrides``, e.g.
    ``{"detector": "per_node"}``); return the result rows (keys :data:`RESULT_KEYS`)
    and, per (label, preset), the rx_ratio of every step (for the plots).

    ``progress``: one tqdm bar per row over its steps (its estimate is that row's own)."""
    from tqdm import tqdm

    from covert_env.config import make_config
    from covert_env.validation import check_integer

    episodes = check_integer("episodes", episodes, minimum=1)
    steps = check_integer("steps", steps, minimum=1)
    overrides = dict(overrides or {})
    configs = {preset: make_config(preset, **overrides) for preset in presets}  # bad overrides fail before any run
    resources = Resources(note, model_paths)
    rows: list[dict[str, Any]] = []
    ratios: dict[tuple[str, str], np.ndarray] = {}
    todo = [(preset, p) for preset in presets for p in pairings if p.runs_on(preset)]
    for i, (preset, pairing) in enumerate(todo, 1):
        config = configs[preset]
        controller = resources.controller(pairing.controller, config, preset, pairing.variant, pairing.predictor)
        if controller is None:
            continue
        predictor_name = pairing.predictor or rl_predictor(controller, resources)
        pairing = Pairing(pairing.controller, predictor_name, pairing.variant)
        predictor = resources.predictor(predictor_name, config)
        if predictor is None:
            continue
        if predictor != "oracle":
            predictor.for_scenario(config)  # this preset's physical bounds and tracker settings
        with tqdm(total=episodes * steps, unit="step", smoothing=0, leave=False, disable=not progress,
                  desc=f"[{i}/{len(todo)}] {preset}: {pairing.label}") as bar:
            result = run_episodes(controller, config, [seed + e for e in range(episodes)], steps,
                                  predictor=predictor, progress=bar.update)
        rows.append({
            "controller": pairing.label,
            "preset": preset,
            "predictor": predictor_name,
            "detector": config.detection.detector,
            "episodes": episodes,
            "steps_per_episode": steps,
            "seed": seed,
            **result.metrics.as_dict(),
        })
        ratios[(pairing.label, preset)] = result.records.rx_ratio
    return rows, ratios


# ------------------------------------------------------------------ the printed table

#: short names in the printed table (the JSON and CSV keep the full names)
ABBREVIATIONS = {
    "covert_first": "cf", "per_node": "pn", "uniform": "uni", "two_way": "2way", "full_power": "full",
    "silence": "silent", "constant_turn": "ct", "constant_velocity": "cv", "last_seen": "ls",
    "oracle": "orc", "nomargin": "nm", "speedmargin": "sm", "calibrated": "cal", "network": "net",
    "tracker": "trk", "transformer": "tfm",
}
#: (header, row key, format, meaning) of the printed table's columns
COLUMNS = (
    ("det", "detection_rate", "pct", "steps detected"),
    ("det|ok", "detected_when_feasible", "pct", "steps detected among those planned feasible"),
    ("P", "detection_probability_mean", "g2", "mean detection probability"),
    ("P>eps", "covertness_violation_rate", "pct", "steps with detection probability > epsilon"),
    ("excess", "excess_detection_probability", "g2", "mean of max(0, P - epsilon)"),
    ("rx max", "rx_ratio_max", "g3", "max of max_l R_l / P_det"),
    ("rx p95", "rx_ratio_p95", "g3", "95th percentile of it"),
    ("links", "link_satisfaction", "pct", "node-steps with >= C out-links"),
    ("conn", "connected_fraction", "pct", "steps with a connected two-way graph"),
    ("mW", "mean_power_mw", "g3", "mean transmit power per node"),
    ("ms", "decision_ms_median", "f2", "median decision time per step"),
)


def short_label(label: str) -> str:
    """``covert_first+last_seen:speedmargin`` -> ``cf+ls:sm`` (see :data:`ABBREVIATIONS`)."""
    import re

    return "".join(ABBREVIATIONS.get(part, part) for part in re.split(r"([+:])", label))


def _format(value: Any, kind: str) -> str:
    if value is None:
        return "-"
    if kind == "pct":
        return f"{100 * value:.1f}%"
    if kind == "f2":
        return f"{value:.2f}"
    return f"{value:.{kind[1]}g}"


def tables(rows: list[dict[str, Any]]) -> list[Any]:
    """One rich Table per preset and detector (under 100 columns), then the legend."""
    from rich import box
    from rich.table import Table
    from rich.text import Text

    out: list[Any] = []
    groups = list(dict.fromkeys((r["preset"], r.get("detector", "")) for r in rows))
    used: set[str] = set()
    for preset, detector in groups:
        part = [r for r in rows if (r["preset"], r.get("detector", "")) == (preset, detector)]
        first = part[0]
        title = (f"preset {preset}, detector {detector}: {first['episodes']} x {first['steps_per_episode']} steps, "
                 f"seeds {first['seed']}..{first['seed'] + first['episodes'] - 1}")
        t = Table(title=title, box=box.SIMPLE_HEAD, pad_edge=False, padding=(0, 0, 0, 1))
        t.add_column("row", no_wrap=True)
        for header, *_ in COLUMNS:
            t.add_column(header, justify="right", no_wrap=True)
        for r in part:
            used.update(x for x in r["controller"].replace(":", "+").split("+"))
            t.add_row(short_label(r["controller"]), *[_format(r[key], kind) for _, key, kind, _ in COLUMNS])
        out.append(t)
    names = ", ".join(f"{short} = {name}" for name, short in ABBREVIATIONS.items() if name in used)
    columns = "; ".join(f"{header}: {meaning}" for header, _, _, meaning in COLUMNS)
    out.append(Text(f"rows: controller+predictor[:variant]; {names}.\ncolumns: {columns}; "
                    "R_l: power received at UAV l; epsilon: config.detection.covertness_epsilon."))
    return out
