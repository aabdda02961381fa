"""The controller benchmark: every controller/predictor pairing on the same seeds.

A *pairing* is a controller from :mod:`baselines` and the predictor the
environment uses to forecast the UAVs for it (``"oracle"``: the true future).
Episode e of every pairing runs with env seed ``seed + e``, so all pairings
see the same node layouts, fading and UAV flights (the simulator draws them
independently of the powers and of the predictor). Metrics (DESIGN.md
section 7) pool every step of every episode:

* ``detection_rate``: fraction of steps on which some UAV detected the network;
* ``rx_ratio_max``, ``rx_ratio_p95``: max and 95th percentile of ``max_l R_l / P_det``;
* ``link_satisfaction``: fraction of node-steps with >= C out-links;
* ``connected_fraction``: fraction of steps whose two-way link graph is connected;
* ``mean_power_w``: mean transmit power per node-step, W;
* ``decision_ms``: mean wall time of one ``controller.predict`` call, ms;
* ``feasible_fraction``: fraction of steps on which the controller said its
  problem was feasible at the forecast (``last_status == "ok"``), and
  ``detected_when_feasible``: the detection rate on those steps (None when
  the controller reports no status or never said "ok").
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

#: (controller, predictor, variant, presets) run by default; predictor None: the RL
#: policy's own choice; variant "": the controller's default options, else a key of
#: :data:`VARIANTS`; presets None: every preset, else only those (two_way's MILP
#: takes ~60 ms a step, so the default run solves it on the paper preset only).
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
    ("full_power", "oracle", "", None),
    ("silence", "oracle", "", None),
    ("rl", None, "", None),
)


def _variant_options(variant: str, config: Any) -> dict[str, Any]:
    """Constructor options of a named covert_first variant (row label ``...:variant``).

    * ``nomargin``: trust the forecast exactly (right for the oracle).
    * ``speedmargin``: the radius a UAV can cover since it was last seen,
      (v + v_wind) * dt * (age_steps + 1): a guaranteed bound for ``last_seen``
      forecasts (the observation describes the step after the age).
    """
    if variant == "nomargin":
        return {"margin_m": 0.0, "margin_rate_mps": 0.0}
    if variant == "speedmargin":
        speed = config.uav.uav_speed_mps + config.uav.wind_speed_mps
        return {"margin_m": speed * config.dt_s, "margin_rate_mps": speed}
    raise ValueError(f"unknown variant {variant!r}; expected one of {list(VARIANTS)}")


VARIANTS = ("nomargin", "speedmargin")
#: controllers whose result does not depend on the forecast: their rows drop "+predictor"
FORECAST_FREE = ("full_power", "silence")
DEFAULT_PRESETS = ("paper", "hard", "hard_flocking")
#: constructor options the benchmark passes: a node budget, never a wall-clock limit, so
#: that the same seed gives the same numbers on an idle and on a loaded machine
BENCHMARK_OPTIONS: dict[str, dict[str, Any]] = {"two_way": {"node_limit": 2000}}

RESULT_KEYS = (
    "controller", "preset", "predictor", "episodes", "steps", "seed",
    "detection_rate", "rx_ratio_max", "rx_ratio_p95", "link_satisfaction",
    "connected_fraction", "mean_power_w", "decision_ms",
    "feasible_fraction", "detected_when_feasible",
)


@dataclass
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


@dataclass
class Trace:
    """Per-step records of one pairing on one preset, pooled over episodes."""

    detected: list[bool] = field(default_factory=list)
    rx_ratio: list[float] = field(default_factory=list)
    link_satisfaction: list[float] = field(default_factory=list)
    connected: list[bool] = field(default_factory=list)
    mean_power_w: list[float] = field(default_factory=list)
    decision_s: list[float] = field(default_factory=list)
    status_ok: list[bool | None] = field(default_factory=list)


def parse_pairings(text: str | None) -> list[Pairing]:
    """``--controllers``: None for the defaults, else a comma list of controller names
    (every default pairing of that controller) or ``controller+predictor[:variant]`` tokens."""
    defaults = [Pairing(*entry) for entry in DEFAULT_PAIRINGS]
    if text is None:
        return defaults
    import baselines

    out: list[Pairing] = []
    for token in (t.strip() for t in text.split(",")):
        if not token:
            continue
        name, _, rest = token.partition("+")
        predictor, _, variant = rest.partition(":")
        if name not in baselines.available():
            raise ValueError(f"--controllers: unknown controller {name!r} in {token!r}; expected one of {baselines.available()}")
        if variant and (variant not in VARIANTS or name != "covert_first"):
            raise ValueError(f"--controllers: unknown variant {variant!r} in {token!r}; covert_first has {list(VARIANTS)}")
        if predictor:
            out.append(Pairing(name, predictor, variant))
        else:  # every default pairing of that controller, on every preset asked for
            out.extend(Pairing(p.controller, p.predictor, p.variant) for p in defaults if p.controller == name)
    if not out:
        raise ValueError(f"--controllers selected nothing from {text!r}")
    return out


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
    """Loads each predictor and controller once; remembers what could not be loaded."""

    def __init__(self, note: Callable[[str], None] = print):
        self.note = note
        self._predictors: dict[str, Any] = {}
        self._failed: dict[str, str] = {}

    def predictor(self, name: str) -> Any | None:
        """``"oracle"``, a loaded predictor, or None (with a printed note) if unavailable."""
        if name == "oracle":
            return "oracle"
        if name in self._failed:
            return None
        if name not in self._predictors:
            import predictors

            try:
                self._predictors[name] = predictors.get(name)
            except (ValueError, FileNotFoundError, ImportError, RuntimeError) as err:
                self._failed[name] = str(err)
                self.note(f"note: predictor {name!r} is not available ({err}); skipping its rows")
                return None
        return self._predictors[name]

    def controller(self, name: str, config: Any, preset: str, variant: str = "") -> Any | None:
        import baselines

        key = f"controller:{name}:{preset}"
        if key in self._failed:
            return None
        options = dict(BENCHMARK_OPTIONS.get(name, {}))
        if variant:
            options.update(_variant_options(variant, config))
        try:
            return baselines.get(name, config, **options)
        except (ValueError, FileNotFoundError, ImportError, RuntimeError) as err:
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


def run_episode(controller: Any, env: Any, seed: int, steps: int, trace: Trace, tick: Callable[[int], None] | None = None) -> None:
    """One episode of ``steps`` steps from ``env.reset(seed=seed)``, appended to ``trace``."""
    obs, _ = env.reset(seed=seed)
    pending = 0
    for _ in range(steps):
        start = time.perf_counter()
        action, _ = controller.predict(obs, deterministic=True)
        trace.decision_s.append(time.perf_counter() - start)
        status = getattr(controller, "last_status", None)
        trace.status_ok.append(None if status is None else status == "ok")
        obs, _, _, _, info = env.step(action)
        trace.detected.append(bool(info["detected"]))
        trace.rx_ratio.append(float(info["rx_ratio"]))
        trace.link_satisfaction.append(float(info["link_satisfaction"]))
        trace.connected.append(bool(info["connected"]))
        trace.mean_power_w.append(float(np.mean(info["tx_power"])))
        pending += 1
        if tick is not None and pending == 50:
            tick(pending)
            pending = 0
    if tick is not None and pending:
        tick(pending)


def summarise(trace: Trace) -> dict[str, Any]:
    """The metric keys of :data:`RESULT_KEYS` from one trace."""
    rx = np.asarray(trace.rx_ratio)
    detected = np.asarray(trace.detected)
    out = {
        "detection_rate": float(detected.mean()),
        "rx_ratio_max": float(rx.max()),
        "rx_ratio_p95": float(np.percentile(rx, 95)),
        "link_satisfaction": float(np.mean(trace.link_satisfaction)),
        "connected_fraction": float(np.mean(trace.connected)),
        "mean_power_w": float(np.mean(trace.mean_power_w)),
        "decision_ms": float(np.mean(trace.decision_s) * 1e3),
        "feasible_fraction": None,
        "detected_when_feasible": None,
    }
    if trace.status_ok and trace.status_ok[0] is not None:
        ok = np.asarray(trace.status_ok, dtype=bool)
        out["feasible_fraction"] = float(ok.mean())
        if ok.any():
            out["detected_when_feasible"] = float(detected[ok].mean())
    return out


def run_benchmark(
    pairings: list[Pairing],
    presets: list[str],
    episodes: int,
    steps: int,
    seed: int,
    note: Callable[[str], None] = print,
    progress: bool = True,
) -> tuple[list[dict[str, Any]], dict[tuple[str, str], np.ndarray]]:
    """Run every pairing on every preset; return the result rows and, per
    (label, preset), the rx_ratio of every step (for the plots)."""
    from tqdm import tqdm

    from covert_env.config import make_config
    from covert_env.gym_env import CovertCommEnv

    for key, value in (("episodes", episodes), ("steps", steps)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"--{key} must be a positive integer, got {value!r}")
    resources = Resources(note)
    rows: list[dict[str, Any]] = []
    ratios: dict[tuple[str, str], np.ndarray] = {}
    runs = sum(p.runs_on(preset) for p in pairings for preset in presets)
    bar = tqdm(total=runs * episodes * steps, unit="step", disable=not progress)
    try:
        for preset in presets:
            config = make_config(preset)
            for pairing in pairings:
                if not pairing.runs_on(preset):
                    continue
                controller = resources.controller(pairing.controller, config, preset, pairing.variant)
                if controller is None:
                    bar.update(episodes * steps)
                    continue
                predictor_name = pairing.predictor
                if predictor_name is None:
                    predictor_name = rl_predictor(controller, resources)
                pairing = Pairing(pairing.controller, predictor_name, pairing.variant)
                predictor = resources.predictor(predictor_name)
                if predictor is None:
                    bar.update(episodes * steps)
                    continue
                bar.set_description(f"{preset}: {pairing.label}")
                env = CovertCommEnv(config=config, predictor=predictor)
                trace = Trace()
                for e in range(episodes):
                    run_episode(controller, env, seed + e, steps, trace, bar.update)
                env.close()
                row = {
                    "controller": pairing.label,
                    "preset": preset,
                    "predictor": predictor_name,
                    "episodes": episodes,
                    "steps": steps,
                    "seed": seed,
                    **summarise(trace),
                }
                rows.append(row)
                ratios[(pairing.label, preset)] = np.asarray(trace.rx_ratio)
    finally:
        bar.close()
    return rows, ratios


# ------------------------------------------------------------------ output

def write_json(rows: list[dict[str, Any]], path: str) -> None:
    import json
    from pathlib import Path

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:
        json.dump(rows, f, indent=2)


def write_csv(rows: list[dict[str, Any]], path: str) -> None:
    import csv
    from pathlib import Path

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(RESULT_KEYS))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if row[k] is None else row[k]) for k in RESULT_KEYS})


def table(rows: list[dict[str, Any]]):
    """A rich Table of the result rows."""
    from rich.table import Table

    def pct(x):
        return "-" if x is None else f"{100 * x:.1f}%"

    t = Table(title="Controller benchmark (same seeds for every row; rx = max_l R_l / P_det)")
    for name, justify in (
        ("controller", "left"), ("preset", "left"), ("detected", "right"), ("det | ok", "right"),
        ("ok", "right"), ("rx max", "right"), ("rx p95", "right"), ("links >= C", "right"),
        ("connected", "right"), ("power mW", "right"), ("ms/step", "right"),
    ):
        t.add_column(name, justify=justify)
    for r in rows:
        t.add_row(
            r["controller"], r["preset"], pct(r["detection_rate"]), pct(r["detected_when_feasible"]),
            pct(r["feasible_fraction"]), f"{r['rx_ratio_max']:.3g}", f"{r['rx_ratio_p95']:.3g}",
            pct(r["link_satisfaction"]), pct(r["connected_fraction"]), f"{1e3 * r['mean_power_w']:.3g}",
            f"{r['decision_ms']:.2f}",
        )
    return t


def plot(rows: list[dict[str, Any]], ratios: dict[tuple[str, str], np.ndarray], out_dir: str) -> list[str]:
    """Bar charts (detection, link satisfaction, connectivity per row and preset) and
    rx_ratio box plots; returns the paths written."""
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    presets = list(dict.fromkeys(r["preset"] for r in rows))
    labels = list(dict.fromkeys(r["controller"] for r in rows))
    lookup = {(r["controller"], r["preset"]): r for r in rows}
    paths = []

    metrics = (("detection_rate", "detection rate"), ("link_satisfaction", "link satisfaction"),
               ("connected_fraction", "steps connected"))
    fig, axes = plt.subplots(len(metrics), 1, figsize=(max(8, 0.7 * len(labels) * len(presets)), 9), sharex=True)
    x = np.arange(len(labels))
    width = 0.8 / max(1, len(presets))
    for ax, (key, title) in zip(np.atleast_1d(axes), metrics):
        for k, preset in enumerate(presets):
            values = [lookup[(l, preset)][key] if (l, preset) in lookup else np.nan for l in labels]
            ax.bar(x + (k - (len(presets) - 1) / 2) * width, values, width, label=preset)
        ax.set_ylabel(title)
        ax.set_ylim(0, 1.05)
        ax.grid(axis="y", alpha=0.3)
    np.atleast_1d(axes)[0].legend(title="preset")
    np.atleast_1d(axes)[-1].set_xticks(x, labels, rotation=40, ha="right")
    fig.tight_layout()
    path = out / "benchmark_bars.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(str(path))

    fig, axes = plt.subplots(len(presets), 1, figsize=(max(8, 0.6 * len(labels)), 3.8 * len(presets)), squeeze=False)
    for ax, preset in zip(axes[:, 0], presets):
        names = [l for l in labels if (l, preset) in ratios and ratios[(l, preset)].max() > 0]
        data = [np.maximum(ratios[(l, preset)], 1e-6) for l in names]
        if data:
            ax.boxplot(data, whis=(5, 95), showfliers=False)
            ax.set_xticks(np.arange(1, len(names) + 1), names, rotation=40, ha="right")
        ax.axhline(1.0, color="k", ls="--", lw=1, label="P_det")
        ax.axhline(0.82, color="gray", ls=":", lw=1, label="0.82 (paper: 18% below)")
        ax.set_yscale("log")
        ax.set_ylabel("max_l R_l / P_det")
        ax.set_title(f"preset {preset}: rx_ratio per step (box 25-75%, whiskers 5-95%)")
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    fig.tight_layout()
    path = out / "rx_ratio.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(str(path))
    return paths
