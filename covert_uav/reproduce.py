"""The paper's Figs. 5a, 5b, 5c and 6, each with a one-line comparison to its claim.

* Fig. 5a: received power at each UAV over time against P_det under P2'
  (uniform power), with oracle forecasts and, when its model loads, gkae.
  Paper: the received power stays at least 18% below P_det.
* Fig. 5b: mean optimal uniform power ``max_n tau_n(C)`` against N for SNR
  targets 5, 10, 15 dB (C = 5). Paper: it falls with N (denser network).
* Fig. 5c: the same against C (N = 25). Paper: it rises with C and SNR target.
* Fig. 6: the network after the optimal uniform power at N = 10 and 25,
  C = 5. Paper: fully connected in both.

Figs. 5b, 5c and 6 depend only on the ground network: they are computed
straight from :mod:`covert_env.channel` on random layouts (the "paper"
preset's 250 m cluster), 80 fading draws per layout (one sensing window,
the paper's averaging over p steps). The mean is of the uncapped optimum
(it may exceed Pmax; the fraction that does is reported).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

SNR_TARGETS_DB = (5.0, 10.0, 15.0)
NODE_COUNTS = (10, 15, 20, 25, 30, 40, 50)
LINK_COUNTS = (1, 2, 3, 4, 5, 6, 7, 8)
FADING_DRAWS = 80
PAPER_MARGIN = 0.82  # "at least 18% below the threshold"


def uniform_power(config, layouts: int, rng: np.random.Generator) -> np.ndarray:
    """Optimal P2' power max_n tau_n(C) (W) for ``layouts`` x FADING_DRAWS draws."""
    from covert_env import channel

    C = config.ground.required_links
    out = []
    for _ in range(layouts):
        nodes = channel.place_nodes(config, rng)
        mean_thr = channel.mean_link_threshold(config, channel.pairwise_distance(nodes))
        thr = mean_thr / channel.draw_fading(config, len(nodes), FADING_DRAWS, rng)
        out.append(np.partition(thr, C - 1, axis=2)[:, :, C - 1].max(axis=1))
    return np.concatenate(out)


def fig5a(out: Path, seed: int, episodes: int, steps: int, plt) -> dict[str, Any]:
    import predictors

    import baselines
    from covert_env.config import make_config

    from .evaluation import run_episodes

    config = make_config("paper")
    sources: dict[str, Any] = {"oracle": "oracle"}
    try:
        sources["gkae"] = predictors.get("gkae")
    except (ValueError, FileNotFoundError, ImportError, RuntimeError) as err:
        print(f"note: Fig. 5a without gkae ({err})")
    p_det = config.detection.detection_threshold_w
    results: dict[str, Any] = {}
    fig, axes = plt.subplots(1, len(sources), figsize=(6 * len(sources), 4), squeeze=False)
    for ax, (name, predictor) in zip(axes[0], sources.items()):
        result = run_episodes(baselines.get("uniform", config), config, [seed + e for e in range(episodes)], steps,
                              predictor=predictor, keep_info=("received_power",))
        records = result.records
        ratios, feasible = records.rx_ratio, records.status_ok
        first = records.extra["received_power"][records.episode == 0]
        time_s = np.arange(1, len(first) + 1) * config.dt_s
        for l in range(first.shape[1]):
            ax.plot(time_s, first[:, l] * 1e6, lw=1, label=f"UAV {l + 1}")
        ax.axhline(p_det * 1e6, color="k", ls="--", label="P_det")
        ax.axhline(PAPER_MARGIN * p_det * 1e6, color="gray", ls=":", label="0.82 P_det")
        ax.set_yscale("log")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("received power (uW)")
        ax.set_title(f"P2' uniform power, {name} forecasts (episode 1)")
        ax.legend(fontsize=8)
        metrics = result.metrics
        results[name] = {
            **metrics.as_dict(),
            "fraction_at_most_0.82": float(np.mean(ratios <= PAPER_MARGIN)),
            "feasible_rx_ratio_max": float(ratios[feasible].max()) if feasible.any() else None,
            "feasible_fraction_at_most_0.82": float(np.mean(ratios[feasible] <= PAPER_MARGIN)) if feasible.any() else None,
        }
    fig.tight_layout()
    fig.savefig(out / "fig5a_received_power.png", dpi=110)
    plt.close(fig)
    return results


def fig5bc(out: Path, seed: int, layouts: int, plt) -> dict[str, Any]:
    from covert_env.config import make_config

    rng = np.random.default_rng(seed)
    pmax = make_config("paper").ground.max_power_w
    by_n: dict[str, list[float]] = {}
    by_c: dict[str, list[float]] = {}
    over: dict[str, float] = {}
    for snr in SNR_TARGETS_DB:
        key = f"{snr:g} dB"
        values = [uniform_power(make_config("paper", num_nodes=n, target_snr_db=snr), layouts, rng) for n in NODE_COUNTS]
        by_n[key] = [float(v.mean()) for v in values]
        over[key] = float(np.mean([np.mean(v > pmax) for v in values]))
        by_c[key] = [
            float(uniform_power(make_config("paper", required_links=c, target_snr_db=snr), layouts, rng).mean())
            for c in LINK_COUNTS
        ]
    for name, xs, data, xlabel, path in (
        ("5b", NODE_COUNTS, by_n, "number of ground nodes N (C = 5)", "fig5b_power_vs_N.png"),
        ("5c", LINK_COUNTS, by_c, "required links C (N = 25)", "fig5c_power_vs_C.png"),
    ):
        fig, ax = plt.subplots(figsize=(5.5, 4))
        for key, ys in data.items():
            ax.plot(xs, np.asarray(ys) * 1e3, marker="o", label=f"target SNR {key}")
        ax.axhline(pmax * 1e3, color="k", ls="--", lw=1, label="Pmax")
        ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("mean optimal uniform power (mW)")
        ax.set_title(f"Fig. {name}: {layouts} layouts x {FADING_DRAWS} fading draws per point")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / path, dpi=110)
        plt.close(fig)

    return {"N": list(NODE_COUNTS), "power_vs_N_w": by_n, "fraction_over_pmax_vs_N": over,
            "C": list(LINK_COUNTS), "power_vs_C_w": by_c}


def fig6(out: Path, seed: int, layouts: int, plt) -> dict[str, Any]:
    from covert_env import channel
    from covert_env.config import make_config

    rng = np.random.default_rng(seed + 6)
    results: dict[str, Any] = {}
    fig, axes = plt.subplots(1, 2, figsize=(10, 5))
    for ax, n in zip(axes, (10, 25)):
        config = make_config("paper", num_nodes=n)
        C = config.ground.required_links
        connected = []
        example = None
        for k in range(max(layouts * 5, 20)):
            nodes = channel.place_nodes(config, rng)
            thr = channel.mean_link_threshold(config, channel.pairwise_distance(nodes))
            thr = thr / channel.draw_fading(config, n, 1, rng)[0]
            power = np.full(n, channel.required_power(thr, C).max())
            count, _ = channel.components(channel.two_way_links(power, thr))
            connected.append(count == 1)
            if example is None:
                example = (nodes, thr, power, count)
        nodes, thr, power, count = example
        reach = channel.out_link_matrix(power, thr)
        xy = nodes[:, :2] - config.area_m / 2.0
        for i, j in zip(*np.nonzero(np.triu(reach & reach.T, 1))):
            ax.plot(xy[[i, j], 0], xy[[i, j], 1], color="tab:blue", lw=0.8, alpha=0.6)
        ax.scatter(xy[:, 0], xy[:, 1], s=40, color="tab:red", zorder=3)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(f"N = {n}, C = {C}: P = {1e3 * power[0]:.3g} mW, {count} component(s)")
        results[f"N={n}"] = {
            "example_components": int(count),
            "example_power_w": float(power[0]),
            "draws": len(connected),
            "fraction_connected": float(np.mean(connected)),
        }
    fig.suptitle("Fig. 6: two-way links after the optimal uniform power (10 dB)")
    fig.tight_layout()
    fig.savefig(out / "fig6_topology.png", dpi=110)
    plt.close(fig)
    return results


def run(out_dir: str | Path, seed: int = 0, episodes: int = 5, steps: int = 400, layouts: int = 40) -> dict[str, Any]:
    """Draw every figure into ``out_dir``; return the measurements (JSON-ready)."""
    from covert_env.validation import check_integer

    from .plots import _pyplot

    for key, value in (("episodes", episodes), ("steps", steps), ("layouts", layouts)):
        check_integer(key, value, minimum=1)
    plt = _pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return {
        "fig5a": fig5a(out, seed, episodes, steps, plt),
        "fig5bc": fig5bc(out, seed, layouts, plt),
        "fig6": fig6(out, seed, layouts, plt),
    }


def _holds(ok: bool, otherwise: str = "does not hold everywhere") -> str:
    return "holds" if ok else otherwise


def claims(results: dict[str, Any]) -> list[str]:
    """One line per figure: the paper's claim and whether it holds in ``results`` (from :func:`run`)."""
    lines = []
    for name, r in results["fig5a"].items():
        line = (
            f"Fig. 5a ({name}): paper claims received power >= 18% below P_det at all times; "
            f"{_holds(r['rx_ratio_max'] <= PAPER_MARGIN, 'does not hold')} here: "
            f"max R/P_det = {r['rx_ratio_max']:.2f}, median {r['rx_ratio_median']:.2f}, "
            f"{100 * r['fraction_at_most_0.82']:.0f}% of {r['steps']} steps at or below 0.82, "
            f"detected on {100 * r['detection_rate']:.0f}%; P2' feasible at the forecast on "
            f"{100 * r['feasible_fraction']:.0f}% of steps"
        )
        if r["feasible_rx_ratio_max"] is not None:
            line += (f", where max R/P_det = {r['feasible_rx_ratio_max']:.2f} and "
                     f"{100 * r['feasible_fraction_at_most_0.82']:.0f}% are at or below 0.82")
        lines.append(line)
    bc = results["fig5bc"]
    by_n, by_c, ns, cs_ = bc["power_vs_N_w"], bc["power_vs_C_w"], bc["N"], bc["C"]
    falls = all(np.all(np.diff(ys) < 0) for ys in by_n.values())
    lines.append(
        f"Fig. 5b: paper claims mean optimal power falls with N; {_holds(falls)}: "
        + "; ".join(f"{k}: {1e3 * v[0]:.3g} mW at N={ns[0]} -> {1e3 * v[-1]:.3g} mW at N={ns[-1]}" for k, v in by_n.items())
    )
    rises_c = all(np.all(np.diff(ys) > 0) for ys in by_c.values())
    curves = list(by_c.values())
    rises_snr = all(np.all(np.asarray(b) > np.asarray(a)) for a, b in zip(curves, curves[1:]))
    c5 = cs_.index(5)
    lines.append(
        f"Fig. 5c: paper claims it rises with C and with the SNR target; with C: {_holds(rises_c)}, "
        f"with SNR: {_holds(rises_snr)}: "
        + "; ".join(f"{k}: {1e3 * v[0]:.3g} mW at C=1 -> {1e3 * v[c5]:.3g} at C=5 -> {1e3 * v[-1]:.3g} at C={cs_[-1]}"
                    for k, v in by_c.items())
    )
    r10, r25 = results["fig6"]["N=10"], results["fig6"]["N=25"]
    both = r10["fraction_connected"] == 1.0 and r25["fraction_connected"] == 1.0
    lines.append(
        f"Fig. 6: paper claims the network is fully connected at N = 10 and N = 25 with C = 5; "
        f"{_holds(both, 'not always')}: drawn examples have {r10['example_components']} and "
        f"{r25['example_components']} component(s); connected in {100 * r10['fraction_connected']:.0f}% (N=10) and "
        f"{100 * r25['fraction_connected']:.0f}% (N=25) of {r10['draws']} random layouts"
    )
    return lines
