"""Predictors driven as the env drives them: whole flights sensed every interval, with noise.

The library behind ``covert-uav eval-predictors``, the calibration of the error
radii (:mod:`predictors.evaluation.calibration`) and ``benchmarks/tracker_benchmark.py``.
A *sensed flight* is a swarm flight (:func:`covert_env.mobility.simulate_trajectory`,
one seed per flight, split as in :mod:`predictors.training.windows`) that the central unit
senses at steps 0, S, 2S, ... (S = ``sensing_interval``) as ``track_length``
positions each, with Gaussian noise of ``noise_m`` per coordinate (from a
generator of its own) and each UAV missed with probability ``dropout``. The
predictor sees every instant through ``reset``/``sense`` (B flights at once) and
forecasts ``prediction_horizon`` steps.

Errors are 3-D distances (m). :func:`next_step_errors` is the episode metric of
the issue: the forecast made for step t + 1 (from the last instant at or before
t) against the true position at t + 1, for every step of the episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covert_env.config import ScenarioConfig, make_config
from covert_env.mobility import simulate_trajectory
from covert_env.validation import check_integer, check_nonnegative, check_real

from predictors.base import Predictor, as_predictor
from predictors.training.windows import flight_seeds

#: seed offset of the sensing-noise generator (its own stream: the flights never change with the noise)
NOISE_SEED = 7_000_001


@dataclass(frozen=True)
class SensedRun:
    """Forecasts of every sensing instant of F flights.

    ``forecasts`` and ``futures`` (F, I, horizon, L, 3) m: instant i's forecast and the true
    positions it forecasts; ``interval`` S; ``visible`` (F, I, L) bool; ``tracks`` the sensed tracks."""

    forecasts: np.ndarray
    futures: np.ndarray
    visible: np.ndarray
    interval: int
    tracks: np.ndarray | None = None  # (F, I, H, L, 3) m as sensed

    @property
    def errors(self) -> np.ndarray:
        """Distance (m) of every forecast step: (F, I, horizon, L)."""
        return np.sqrt(((self.forecasts - self.futures) ** 2).sum(axis=-1))


def scenario(preset: str | ScenarioConfig, num_uavs: int | None = None) -> ScenarioConfig:
    """The config of a preset, optionally with another swarm size."""
    config = make_config(preset) if isinstance(preset, str) else preset
    if num_uavs is not None:
        config = make_config(config, num_uavs=check_integer("num_uavs", num_uavs, minimum=1, maximum=1000))
    return config


def sensed_flights(config: ScenarioConfig, split: str, num_flights: int, steps: int, progress=None) -> np.ndarray:
    """True positions (F, H - 1 + steps + horizon, L, 3) m: row H - 1 + t is step t of the episode.
    ``progress``: called with 1 after each flight (e.g. a tqdm bar's ``update``)."""
    s = config.sensing
    length = s.track_length - 1 + steps + s.prediction_horizon
    flights = []
    for seed in flight_seeds(split, num_flights):
        flights.append(simulate_trajectory(config, length, np.random.default_rng(seed)))
        if progress is not None:
            progress(1)
    return np.stack(flights)


def run_sensed(
    predictor,
    config: ScenarioConfig,
    truth: np.ndarray,
    steps: int,
    noise_m: float = 0.0,
    dropout: float = 0.0,
    seed: int = 0,
    scenario_aware: bool = True,
) -> SensedRun:
    """Drive ``predictor`` through every sensing instant of the flights ``truth`` (from
    :func:`sensed_flights`); return every instant's forecast and the truth it forecasts.
    ``scenario_aware``: first tell the predictor its scenario (:meth:`Predictor.for_scenario`),
    as the env does."""
    predictor: Predictor = as_predictor(predictor)
    if scenario_aware:
        predictor.for_scenario(config)
    noise_m = check_nonnegative("noise_m", noise_m, unit="m")
    dropout = check_real("dropout", dropout, minimum=0.0, maximum=1.0, max_inclusive=False)
    s = config.sensing
    H, S, p = s.track_length, s.sensing_interval, s.prediction_horizon
    F, _, L, _ = truth.shape
    rng = np.random.default_rng([NOISE_SEED, seed])
    predictor.reset(F)
    forecasts, futures, visible, sensed = [], [], [], []
    for i, t in enumerate(range(0, steps, S)):
        k = H - 1 + t  # row of step t
        track = truth[:, k - H + 1 : k + 1] + rng.normal(0.0, noise_m, (F, H, L, 3)) if noise_m > 0 else truth[:, k - H + 1 : k + 1].copy()
        vis = np.ones((F, L), dtype=bool) if i == 0 else rng.random((F, L)) >= dropout
        track[~vis[:, None, :].repeat(H, axis=1)] = np.nan
        forecasts.append(predictor.sense(track, p, visible=vis, elapsed_steps=0 if i == 0 else S))
        futures.append(truth[:, k + 1 : k + 1 + p])
        visible.append(vis)
        sensed.append(track)
    return SensedRun(np.stack(forecasts, 1), np.stack(futures, 1), np.stack(visible, 1), S, np.stack(sensed, 1))


def next_step_errors(run: SensedRun, steps: int) -> np.ndarray:
    """The forecast for t + 1 against the truth at t + 1, every step t < steps: (F, steps, L) m."""
    e = run.errors[:, :, : run.interval]  # (F, I, S, L): instant i covers steps i S .. i S + S - 1
    return e.reshape(e.shape[0], -1, e.shape[-1])[:, :steps]


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def evaluate_sensed(
    names,
    presets,
    noise_levels=(0.0, 0.2, 1.0, 5.0),
    num_uavs=(None,),
    flights: int = 8,
    steps: int = 800,
    split: str = "test",
    coverage: float = 0.95,
    dropout: float = 0.0,
    horizons=(1, 20, 40, 80),
    progress=None,
    model_paths: dict[str, str] | None = None,
) -> list[dict]:
    """One row per (preset, swarm size, noise, predictor): next-step episode error (RMS and
    mean, m, and as a ratio of ``last_seen``'s in the same flights), RMSE at ``horizons``,
    the share of errors within the calibrated radius at ``coverage`` (None where the table has
    no entry) and the UAV forecasts held to the physical bounds. Predictors are made fresh
    for each row by :func:`predictors.get` (``NAME+tracker`` included); ``model_paths[NAME]``
    loads NAME (and NAME+tracker) from that file instead, and then its coverage is None (the
    shipped radii are not its own). A preset with its own ``sensing_noise_m`` (e.g.
    ``hard_flocking_noisy``) is run at that level only."""
    import predictors

    from predictors.tracking.radii import coverage_of, error_radius

    rows = []
    for preset in presets:
        for size in num_uavs:
            config = scenario(preset, size)
            truth = sensed_flights(config, split, flights, steps)
            own = float(getattr(config.sensing, "sensing_noise_m", 0.0))
            for noise in (own,) if own > 0 else noise_levels:
                reference = next_step_errors(run_sensed(predictors.get("last_seen"), config, truth, steps, noise, dropout, seed=2), steps)
                for name in names:
                    path = (model_paths or {}).get(name.split("+")[0])
                    p = predictors.get(name) if path is None else predictors.get(name, path=path)
                    run = run_sensed(p, config, truth, steps, noise, dropout, seed=2)
                    e = next_step_errors(run, steps)
                    rmse = np.sqrt((run.errors**2).mean(axis=(0, 1, 3)))
                    try:
                        radius = error_radius(name, config, noise, coverage) if path is None else None
                        cov = None if radius is None else coverage_of(run.errors, radius[: run.errors.shape[2]])
                    except (ValueError, FileNotFoundError):
                        cov = None
                    rows.append({
                        "preset": preset,
                        "num_uavs": config.uav.num_uavs,
                        "noise_m": float(noise),
                        "dropout": float(dropout),
                        "predictor": name,
                        "next_step_rms_m": rms(e),
                        "next_step_mean_m": float(e.mean()),
                        "next_step_rms_ratio": rms(e) / rms(reference),
                        "next_step_mean_ratio": float(e.mean() / reference.mean()),
                        "rmse_m": {str(h): float(rmse[h - 1]) for h in horizons if h <= len(rmse)},
                        "coverage": cov,
                        "coverage_target": coverage,
                        "limited_forecasts": int(p.limited_forecasts),
                        "flights": flights,
                        "split": split,
                    })
                    if progress:
                        progress(rows[-1])
    return rows


#: the rows ``eval-predictors`` adds for noisy sensing (the README's predictor table)
SENSED_PRESETS = ("paper", "flocking", "patrol", "hard_flocking_noisy")
SENSED_PREDICTORS = ("last_seen", "constant_velocity", "constant_turn", "dmd", "gkae", "kae", "gkae+tracker", "kae+tracker")


def sensed_table(rows: list[dict]) -> list[list[str]]:
    """Rows of the noisy-sensing table (strings): preset, L, noise, predictor, next-step RMS
    ratio to last_seen, RMSE@80, coverage of the 95% radius."""
    out = []
    for r in rows:
        cov = "-" if r["coverage"] is None else f"{r['coverage']:.3f}"
        out.append([r["preset"], str(r["num_uavs"]), f"{r['noise_m']:g}", r["predictor"],
                    f"{r['next_step_rms_ratio']:.3f}", f"{r['rmse_m'].get('80', float('nan')):.2f}", cov])
    return out


SENSED_COLUMNS = ("preset", "L", "noise m", "predictor", "next/last", "RMSE@80 m", "cov 95%")
SUMMARY_COLUMNS = ("predictor", "no noise", "noisy", "worst", "where", "cov 95%")


def sensed_summary(rows: list[dict]) -> list[list[str]]:
    """One line per predictor of the sensed rows: the median next-step RMS ratio to last_seen
    over the noise-free and over the noisy rows, the worst ratio and where, the coverage range."""
    out = []
    for name in dict.fromkeys(r["predictor"] for r in rows):
        mine = [r for r in rows if r["predictor"] == name]
        clean = [r["next_step_rms_ratio"] for r in mine if r["noise_m"] == 0]
        noisy = [r["next_step_rms_ratio"] for r in mine if r["noise_m"] > 0]
        worst = max(mine, key=lambda r: r["next_step_rms_ratio"])
        cov = [r["coverage"] for r in mine if r["coverage"] is not None]
        out.append([name, f"{np.median(clean):.3f}" if clean else "-", f"{np.median(noisy):.3f}" if noisy else "-",
                    f"{worst['next_step_rms_ratio']:.3f}", f"{worst['preset']} L={worst['num_uavs']} {worst['noise_m']:g} m",
                    f"{min(cov):.2f}-{max(cov):.2f}" if cov else "-"])
    return out


def example_forecast(name: str, preset: str, noise_m: float, instant: int = 3, flight: int = 0) -> dict[str, np.ndarray]:
    """One forecast to draw (Fig. 4 with noise): the sensed ``track`` (H, L, 3), the ``truth``
    and the ``forecast`` (p, L, 3) m at sensing instant ``instant`` of test flight ``flight``,
    after the instants before it (so a tracker has fused them)."""
    import predictors

    config = scenario(preset)
    instant = check_integer("instant", instant, minimum=0, maximum=1000)
    steps = (instant + 1) * config.sensing.sensing_interval
    truth = sensed_flights(config, "test", flight + 1, steps)[flight : flight + 1]
    run = run_sensed(predictors.get(name), config, truth, steps, noise_m, seed=2)
    return {"track": run.tracks[0, instant], "truth": run.futures[0, instant], "forecast": run.forecasts[0, instant]}


def add_sensed_arguments(parser) -> None:
    """The options of ``eval-predictors`` for noisy sensing (the CLI adds them with one line)."""
    parser.add_argument("--noise-levels", default="0,0.2,1,5",
                        help="sensing noise std (m) per coordinate for the sensed-episode rows (default %(default)s)")
    parser.add_argument("--swarm-sizes", default="4,8", help="UAVs per swarm for the sensed-episode rows (default %(default)s)")
    parser.add_argument("--sensed-flights", type=int, default=16,
                        help="test flights (800 steps each) per preset, swarm size and noise level (default %(default)s)")
    parser.add_argument("--no-sensed", action="store_true", help="skip the sensed-episode rows (noise, coverage, 8 UAVs)")


def _number(text: str, kind, name: str):
    try:
        return kind(text)
    except ValueError:
        raise ValueError(f"{name} must be a comma list of {kind.__name__} values, got {text!r}") from None


def sensed_section(args, console=None, names=None, model_paths=None) -> list[dict]:
    """Run the sensed-episode rows ``eval-predictors`` asked for and print their table; the rows
    (for the results JSON), or [] with ``--no-sensed``."""
    if getattr(args, "no_sensed", False):
        return []
    levels = [check_nonnegative("--noise-levels", _number(x, float, "--noise-levels"), unit="m") for x in str(args.noise_levels).split(",") if x.strip()]
    sizes = [check_integer("--swarm-sizes", _number(x, int, "--swarm-sizes"), minimum=1, maximum=1000) for x in str(args.swarm_sizes).split(",") if x.strip()]
    flights = check_integer("--sensed-flights", args.sensed_flights, minimum=2, maximum=10_000)
    chosen = [n for n in SENSED_PREDICTORS if names is None or n in names or n.split("+")[0] in names]
    rows = evaluate_sensed(chosen, SENSED_PRESETS, levels, num_uavs=sizes, flights=flights, model_paths=model_paths)
    if console is not None:
        from rich.table import Table

        full = bool(getattr(args, "full", False))
        columns, lines = (SENSED_COLUMNS, sensed_table(rows)) if full else (SUMMARY_COLUMNS, sensed_summary(rows))
        conditions = len({(r["preset"], r["num_uavs"], r["noise_m"]) for r in rows})
        table = Table(title=f"Sensed episodes: every sensing instant through sense, noisy tracks ({flights} test flights x 800 steps)"
                            + ("" if full else f", summary over {conditions} preset x L x noise rows (--full: every row)"),
                      caption="L: UAVs. next/last: RMS over every step of the error of the forecast for t+1, divided by "
                              "last_seen's on the same flights (summary: its median over the noise-free and over the noisy "
                              "rows, the worst row and where). cov 95%: share of errors within the calibrated 95% radius "
                              "(predictors/models/calibration.json; summary: its range over the rows).")
        for c in columns:
            table.add_column(c, justify="left" if c in ("preset", "predictor", "where") else "right", no_wrap=True)
        for line in lines:
            table.add_row(*line)
        console.print(table)
    return rows


def plot_noisy_fig4(path, name: str, noise_m: float = 1.0, presets=("paper", "flocking", "patrol"), instant: int = 3) -> None:
    """Fig. 4 for noisy sensing: per preset, the noisy sensed track, the true and the forecast
    trajectories of each UAV at sensing instant ``instant`` (after the instants before it)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.0 * len(presets), 4.8), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(presets)))
    for ax, preset in zip(axes, presets):
        d = example_forecast(name, preset, noise_m, instant)
        error = np.linalg.norm(d["forecast"][-1] - d["truth"][-1], axis=-1).mean()
        for l in range(d["track"].shape[1]):
            c = f"C{l % 10}"
            ax.plot(d["track"][:, l, 0], d["track"][:, l, 1], ".", color=c, ms=5, alpha=0.6, label="sensed" if l == 0 else None)
            ax.plot(d["truth"][:, l, 0], d["truth"][:, l, 1], color=c, lw=1.5, label="true" if l == 0 else None)
            ax.plot(d["forecast"][:, l, 0], d["forecast"][:, l, 1], color=c, lw=1.5, ls="--", label="forecast" if l == 0 else None)
        ax.set_title(f"{preset}: {name}, {noise_m:g} m noise, mean error at step {len(d['truth'])} = {error:.1f} m", fontsize=10)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(f"Sensing instant {instant}: noisy track (dots), true (solid) and forecast (dashed) trajectories")
    fig.savefig(path, dpi=120)
