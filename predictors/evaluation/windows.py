"""Forecast error of predictors on held-out flights: the library behind ``eval-predictors``.

For each preset ("paper" and "flocking", the mobility models predictors are
trained on, and "patrol" as a robustness row) :func:`evaluate_predictors`
cuts test-split windows (a 10-position track, then 80 true positions;
:mod:`predictors.training.windows`) and scores every predictor with
:mod:`predictors.evaluation.metrics`, the one definition of the errors:

* RMSE in metres of the 3-D position error at each step 1..80;
* the paper's ``eps_pred`` at p = 80 (:func:`predictors.evaluation.metrics.eps_pred`), with
  x and y min-max scaled to [0, 1] over that preset's test windows.

A predictor whose model cannot be loaded is reported as missing, and the
others still run.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from covert_env.validation import did_you_mean

PRESETS = ("paper", "flocking", "patrol")
ROBUSTNESS_PRESETS = ("patrol",)  # not a training distribution of the learned predictors
HORIZONS = (1, 10, 20, 40, 80)  # steps at which RMSE is reported
P = 80  # forecast horizon, and the p of eps_pred
SCALING = (
    "eps_pred: sum over steps 2..80 of squared error, x and y min-max scaled to [0, 1] over each "
    "preset's test windows (tracks + futures), mean over windows, UAVs and x, y; z is constant "
    "(range 0) and left out. RMSE: metres, 3-D."
)
CSV_FIELDS = ("preset", "role", "predictor", "status", *[f"rmse_{h}_m" for h in HORIZONS], "eps_pred", "windows", "reason")


def parse_names(text: str | None, available: list[str]) -> list[str]:
    """``--predictors``: None for all, else a comma list; an unknown name is a ValueError."""
    if text is None:
        return list(available)
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ValueError(f"--predictors must name at least one predictor, got {text!r}")
    unknown = [n for n in names if n not in available]
    if unknown:
        raise ValueError(f"--predictors: unknown name(s) {unknown}; expected a comma list from {available}"
                         + did_you_mean(unknown[0], available))
    return list(dict.fromkeys(names))


def load(names: list[str], model_paths: dict[str, str] | None = None) -> tuple[dict[str, Any], dict[str, str]]:
    """Ready predictors by name (``model_paths[name]``: from that file; a problem with it is
    an error), and the reason for each shipped one that cannot be loaded."""
    import predictors

    loaded, missing = {}, {}
    for name in names:
        if name in (model_paths or {}):
            loaded[name] = predictors.get(name, path=model_paths[name])
            continue
        try:
            loaded[name] = predictors.get(name)
        except Exception as err:  # a missing shipped model, or its optional dependency
            missing[name] = f"{type(err).__name__}: {err}"
    return loaded, missing


def evaluate_predictors(names: list[str], flights: int, progress: Callable[[int], Any] | None = None,
                        model_paths: dict[str, str] | None = None
                        ) -> tuple[list[dict[str, Any]], dict[str, Any], dict[str, Any], dict[str, Any]]:
    """Score every predictor on every preset's ``flights`` test flights (``model_paths``:
    {name: model file} for predictors to load from a file of one's own).

    Returns the rows (one per preset and predictor), the meta data (scaling and
    bounds), the windows per preset and the loaded predictors."""
    from covert_env.validation import check_integer
    from predictors.training.windows import make_windows
    from predictors.evaluation.metrics import eps_pred, minmax_bounds, rmse_by_horizon

    flights = check_integer("--flights", flights, minimum=1)
    windows = {preset: make_windows(preset, "test", flights, horizon=P) for preset in PRESETS}
    bounds = {p: minmax_bounds(w.tracks, w.futures) for p, w in windows.items()}
    loaded, missing = load(names, model_paths)
    rows = []
    for preset in PRESETS:
        w = windows[preset]
        for name in names:
            row = {"preset": preset, "role": "robustness" if preset in ROBUSTNESS_PRESETS else "main",
                   "predictor": name, "windows": len(w)}
            if progress is not None:
                progress(1)
            if name in missing:
                rows.append({**row, "status": "missing", "reason": missing[name]})
                continue
            forecast = np.concatenate([loaded[name].predict_batch(w.tracks[i : i + 2048], P)
                                       for i in range(0, len(w), 2048)])
            truth = w.futures[:, :P]
            rmse = rmse_by_horizon(forecast, truth)
            scores = {"eps_pred": eps_pred(forecast, truth, *minmax_bounds(w.tracks, truth))}
            rows.append({**row, "status": "ok",
                         "rmse_m": {str(h): float(rmse[h - 1]) for h in HORIZONS},
                         "rmse_all_m": [float(v) for v in rmse],
                         "eps_pred": float(scores["eps_pred"])})
    meta = {"flights_per_preset": flights, "split": "test", "track_length": int(windows["paper"].tracks.shape[1]),
            "horizon": P, "horizons_reported": list(HORIZONS), "scaling": SCALING,
            "minmax_bounds_m": {p: {"lo": b[0].tolist(), "hi": b[1].tolist()} for p, b in bounds.items()}}
    return rows, meta, windows, loaded


def csv_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows flattened to :data:`CSV_FIELDS`."""
    out = []
    for row in rows:
        flat = {k: row.get(k, "") for k in ("preset", "role", "predictor", "status", "windows", "reason")}
        if row["status"] == "ok":
            flat.update({f"rmse_{h}_m": row["rmse_m"][str(h)] for h in HORIZONS}, eps_pred=row["eps_pred"])
        out.append(flat)
    return out


def tables(rows: list[dict[str, Any]], flights: int) -> list[Any]:
    """One rich Table per preset, then the scaling note."""
    from rich.table import Table
    from rich.text import Text

    out: list[Any] = []
    for preset in dict.fromkeys(r["preset"] for r in rows):
        part = [r for r in rows if r["preset"] == preset]
        role = " (robustness)" if part[0]["role"] == "robustness" else ""
        t = Table(title=f"{preset}{role}: forecast error on {part[0]['windows']} test windows ({flights} flights)")
        t.add_column("predictor", no_wrap=True)
        for h in HORIZONS:
            t.add_column(f"RMSE@{h} m", justify="right")
        t.add_column(f"eps_pred p={P}", justify="right")
        for r in part:
            if r["status"] != "ok":
                t.add_row(r["predictor"], *["missing"] * (len(HORIZONS) + 1))
            else:
                t.add_row(r["predictor"], *[f"{r['rmse_m'][str(h)]:.3g}" for h in HORIZONS], f"{r['eps_pred']:.3g}")
        out.append(t)
    out.append(Text(SCALING))
    for r in rows:
        if r["status"] != "ok" and r["preset"] == PRESETS[0]:
            out.append(Text(f"{r['predictor']} missing: {r['reason']}"))
    return out


def figure_predictor(requested: str, loaded: dict[str, Any]) -> tuple[str, Any]:
    """The predictor for Fig. 4: ``requested`` if it loads, else constant_turn (with a note)."""
    import predictors

    if requested in loaded:
        return requested, loaded[requested]
    try:
        return requested, predictors.get(requested)
    except Exception as err:
        print(f"figure predictor {requested!r} unavailable ({type(err).__name__}: {err}); drawing constant_turn instead")
        return "constant_turn", predictors.get("constant_turn")
