"""The benchmark's printed output: per task a headline, then tables within 100 columns.

Each task opens with three lines (:func:`headline`): the best covert row and the rows
tied with it; each forecaster's value of prediction; the GKAE-driven row against constant
turn's calibrated row, the learned (RL) rows and the bound; all with 95% intervals. Then one compact
table (:data:`COMPACT`), or with ``wide=True`` one table per metric group
(:data:`GROUPS`), every cell ``value [low, high]``. Row labels are the row's own words
(controller, then the forecaster and its margin), the bound and the baseline named.
"""

from __future__ import annotations

from typing import Any, Sequence

from .stats import Estimate, tied
from .suite import BASELINE, BOUND

#: detection level of "covert" in the headline (the frontier's)
COVERT_LEVEL = 0.01
#: the classical forecaster's row the GKAE-driven row is compared with in a task's headline
CONSTANT_TURN_ROW = "covert_first+constant_turn:calibrated"
#: the widest cell and the line width the tables are laid out for
CELL_WIDTH = 19
WIDTH = 100
#: (header, metric, scale, decimals): percentages x 100
_PCT, _NUM = 100.0, 1.0
COMPACT = (
    ("node-steps at\nC links %", "link_satisfaction", _PCT, 1),
    ("links minus\nreference, pts", "Δlink_satisfaction", _PCT, 1),
    ("steps\ndetected %", "detection_rate", _PCT, 2),
)
#: the wide tables: every metric with its interval, three a table (100 columns)
GROUPS = {
    "detection": (("steps\ndetected %", "detection_rate", _PCT, 2),
                  ("episodes with a\ndetection %", "episode_detection_rate", _PCT, 0),
                  ("steps with\nP > epsilon %", "covertness_violation_rate", _PCT, 2)),
    "detection probability and received power": (
        ("mean detection\nprobability %", "detection_probability_mean", _PCT, 2),
        ("mean excess over\nepsilon %", "excess_detection_probability", _PCT, 2),
        ("detected when\nplanned feasible %", "detected_when_feasible", _PCT, 2)),
    "received power at the UAVs (x P_det)": (("median", "rx_ratio_median", _NUM, 3), ("95th percentile", "rx_ratio_p95", _NUM, 3),
                                             ("max", "rx_ratio_max", _NUM, 3)),
    "connectivity against detection": (("steps\ndetected %", "detection_rate", _PCT, 2),
                                       ("node pairs\nconnected %", "connected_pairs", _PCT, 1),
                                       ("largest\ncomponent %", "largest_component", _PCT, 1),
                                       ("nodes reaching\na sink %", "sink_reach", _PCT, 1)),
    "links and connectivity": (("node-steps at\nC links %", "link_satisfaction", _PCT, 1),
                               ("steps\nconnected %", "connected_fraction", _PCT, 1),
                               ("node pairs\nconnected %", "connected_pairs", _PCT, 1)),
    "component, power and plans": (("largest\ncomponent %", "largest_component", _PCT, 1),
                                   ("mean power\nmW", "mean_power_mw", _NUM, 3),
                                   ("planned\nfeasible %", "feasible_fraction", _PCT, 1)),
    "reward and time": (("mean reward", "mean_reward", _NUM, 3), ("decision ms\n(median)", "decision_ms_median", _NUM, 2),
                        ("steps", "steps", _NUM, 0)),
    "paired differences": (("links minus\nreference, pts", "Δlink_satisfaction", _PCT, 1),
                           ("detected minus\nreference, pts", "Δdetection_rate", _PCT, 2),
                           ("pairs minus\nreference, pts", "Δconnected_pairs", _PCT, 1)),
}
_WORDS = {"nomargin": "no margin", "speedmargin": "speed margin", "calibrated": "calibrated",
          "network": "network epsilon", "": "default margin"}
_ROLE_WORDS = {"bound": "bound", "baseline": "baseline"}


def readable(label: str, role: str = "") -> str:
    """A row label in words, without its controller: ``covert_first+gkae:calibrated*0.5`` ->
    ``gkae, calibrated x0.5`` (calibrated: the 95% error radius); the bound and the baseline say so."""
    body, _, scale = label.partition("*")
    controller, _, rest = body.partition("+")
    if not rest:
        return controller
    predictor, _, variant = rest.partition(":")
    margin = _WORDS.get(variant, variant) if controller in ("covert_first", "covert_connected") else variant
    text = predictor + (f", {margin}" if margin else "") + (f" x{scale}" if scale else "")
    if role in _ROLE_WORDS:
        text += f" ({_ROLE_WORDS[role]})"
    return text


def cell(est: Estimate | None, scale: float, decimals: int, signed: bool = False) -> str:
    """``value [low,high]`` in the column's units, at most :data:`CELL_WIDTH` characters (fewer
    decimals where needed); ``-`` where undefined."""
    if est is None or est.value is None:
        return "-"
    sign = "+" if signed else ""
    for d in range(decimals, -1, -1):
        value = f"{est.value * scale:{sign}.{d}f}"
        if est.low is None or (est.low == est.high == est.value and est.method == "exact"):
            text = value
        else:
            text = f"{value} [{est.low * scale:.{d}f},{est.high * scale:.{d}f}]"
        if len(text) <= CELL_WIDTH:
            break
    return text


def _value(result: Any, label: str, metric: str) -> Estimate | None:
    if metric.startswith("Δ"):
        if result.reference is None or label == result.reference:
            return None
        return result.difference(label, metric[1:])
    return result.estimate(label, metric)


def table(result: Any, columns: Sequence[tuple[str, str, float, int]], title: str, labels: Sequence[str]) -> Any:
    """One rich Table of ``labels``' rows, grouped under their controller's name."""
    from rich import box
    from rich.table import Table

    t = Table(title=title, box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False, padding=(0, 0, 0, 1),
              title_justify="left")
    t.add_column("controller\n forecaster, margin", no_wrap=True)
    word = "bound" if result.reference == BOUND else "reference"
    for header, *_ in columns:
        t.add_column(header.replace("reference", word), justify="right", no_wrap=True)
    last = None
    for label in labels:
        r = result.rows[label]
        cells = [cell(_value(result, label, metric), scale, d, metric.startswith("Δ")) for _, metric, scale, d in columns]
        if _single(r, label):
            t.add_row(_label_cell(result, label, markup=True), *cells)
            last = None
            continue
        if r.plan.controller != last:
            last = r.plan.controller
            t.add_row(f"[bold]{last}[/bold] driven by", *[""] * len(columns))
        t.add_row(_label_cell(result, label), *cells)
    return t


def _single(row: Any, label: str) -> bool:
    """A row on one line under its controller's name: no forecaster, or a learned one's own."""
    return "+" not in label or row.plan.pairing.predictor is None


def _label_cell(result: Any, label: str, markup: bool = False) -> str:
    r = result.rows[label]
    if _single(r, label):
        name = f"[bold]{r.plan.controller}[/bold]" if markup else r.plan.controller
        return name + (f" ({r.plan.predictor}, its own)" if r.plan.pairing.predictor is None and "+" in label else "")
    return " " + readable(label, r.role)


def core_labels(result: Any) -> list[str]:
    """The task's own rows (not the frontier-only ones), grouped by controller in first-seen order."""
    labels = [label for label, r in result.rows.items() if r.role != "frontier"]
    order = list(dict.fromkeys(result.rows[l].plan.controller for l in labels))
    return sorted(labels, key=lambda l: order.index(result.rows[l].plan.controller))


def _pts(est: Estimate | None, decimals: int = 1, signed: bool = True) -> str:
    return cell(est, 100.0, decimals, signed)


def headline(result: Any) -> list[str]:
    """The task's three headline lines (see the module docstring)."""
    labels = core_labels(result)
    links = {l: result.estimate(l, "link_satisfaction") for l in labels}
    covert = [l for l in labels if l != BOUND and result.rows[l].role != "bound"
              and (result.estimate(l, "detection_rate").high or 0.0) <= COVERT_LEVEL]
    if covert:
        best = max(covert, key=lambda l: links[l].value)
        ties = [l for l in covert if l != best and tied(links[l], links[best])]
        line1 = (f"best covert row (<= {100 * COVERT_LEVEL:g}% detected, bound aside): {best} "
                 f"{_pts(links[best], signed=False)}% links; tied: {', '.join(ties) if ties else 'none'}")
    else:
        line1 = f"best covert row: none of the rows stays at <= {100 * COVERT_LEVEL:g}% detected"
    gap = result.difference(BOUND, "link_satisfaction", BASELINE) if BOUND in result.rows and BASELINE in result.rows else None
    if gap is not None and not gap.excludes_zero:
        line2 = (f"value of prediction: the bound and last_seen:speedmargin tie on links ({_pts(gap)} pts): "
                 "forecasting cannot matter on this task")
    elif gap is not None:
        swept = [f for f in result.forecasters() if f != "last_seen" or len(result.curve(f).points) > 2]
        parts = [f"{f}{' (its margin swept)' if f == 'last_seen' else ''} {cell(result.value_of_prediction(f), 1.0, 2)}"
                 for f in swept]
        line2 = (f"value of prediction (share closed of the links gap from last_seen:speedmargin "
                 f"{_pts(links[BASELINE], signed=False)}% to the bound {_pts(links[BOUND], signed=False)}%, "
                 f"at <= 1% detected): " + ("; ".join(parts) if parts else "no forecaster row"))
    else:
        line2 = "value of prediction: needs the bound and the baseline rows"
    driven = [l for l in labels if result.rows[l].plan.controller == "covert_first"
              and result.rows[l].plan.predictor.startswith("gkae")]
    gkae = next((l for l in driven if l.endswith(":calibrated")), driven[0] if driven else None)
    rl = [l for l in labels if result.rows[l].plan.controller.startswith("rl")]
    if gkae is None:
        line3 = "GKAE-driven control: no covert_first+gkae row on this task"
    else:
        versus = [f"vs {l}: {_pts(result.difference(gkae, 'link_satisfaction', l))} pts links, "
                  f"{_pts(result.difference(gkae, 'detection_rate', l), 2)} pts detected"
                  for l in [*(l for l in labels if l == CONSTANT_TURN_ROW), *rl]]
        if BOUND in result.rows:
            versus.append(f"vs bound: {_pts(result.difference(gkae, 'link_satisfaction', BOUND))} pts links")
        line3 = f"{gkae} " + ("; ".join(versus) if versus else "(no bound row)")
        if not rl:
            line3 += "; no RL policy fits this task"
    return [line1, line2, line3]


def task_header(result: Any) -> str:
    task = result.task
    settings = ", ".join(f"{k}={v}" for k, v in task.overrides.items() if k not in result.settings)
    settings += (", " if settings and result.settings else "") + ", ".join(
        f"--set {k}={v}" for k, v in result.settings.items() if k != "detector")
    return (f"task {task.name}: {task.preset}{' + ' + settings if settings else ''}, detector "
            f"{result.config.detection.detector}; {task.episodes} episodes x "
            f"{task.steps} steps, seeds {task.seed}..{task.seed + task.episodes - 1}\n"
            f"  hard because {task.hard_because}\n  why care: {task.why_care}")


def render(results: Sequence[Any], wide: bool = False) -> list[Any]:
    """Everything printed for a run: per task its header, headline and tables; then the notes."""
    from rich.text import Text

    out: list[Any] = []
    for result in results:
        out.append(Text(task_header(result), style="bold"))
        out.append(Text("\n".join(result_line for result_line in headline(result))))
        labels = core_labels(result)
        label_width = max(len(_label_cell(result, l)) for l in labels) if labels else 10
        per_table = max(1, (WIDTH - label_width) // (CELL_WIDTH + 2))  # columns that fit beside the labels
        groups = GROUPS.items() if wide else [("compact", COMPACT)]
        for name, columns in groups:
            if result.reference is None:  # no paired differences without the reference row
                columns = tuple(c for c in columns if not c[1].startswith("Δ"))
            for k in range(0, len(columns), per_table):
                part = columns[k:k + per_table]
                paired = result.reference and any(m.startswith("Δ") for _, m, *_ in part)
                title = f"{result.task.name}: {name}" + (f" (differences: row minus {result.reference})" if paired else "")
                out.append(table(result, part, title, labels))
    out.append(Text("cells: value [95% interval] over episodes (episode bootstrap; 'episodes with a detection': "
                    "Wilson); rows whose intervals overlap are ties. Differences are paired (same seeds)."))
    return out
