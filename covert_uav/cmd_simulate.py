"""``covert-uav simulate``: one episode under one controller, a metrics table and a plot."""

from __future__ import annotations

import argparse

from .settings import add_set_argument

#: (metric, label) rows of the printed table; definitions in covert_uav.evaluation
LABELS = (
    ("detection_rate", "steps detected (fraction)"),
    ("detection_probability_mean", "mean detection probability"),
    ("covertness_violation_rate", "steps with detection probability > epsilon"),
    ("excess_detection_probability", "mean of max(0, P - epsilon)"),
    ("rx_ratio_max", "max rx_ratio (max_l R_l / P_det)"),
    ("rx_ratio_p95", "95th percentile rx_ratio"),
    ("rx_ratio_median", "median rx_ratio"),
    ("link_satisfaction", "node-steps with >= C links (fraction)"),
    ("connected_fraction", "steps with a connected network (fraction)"),
    ("mean_power_mw", "mean transmit power (mW)"),
    ("decision_ms_median", "decision time per step (ms, median)"),
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate",
        help="run one episode of a scenario under one controller; print metrics, save a plot",
        description="Run one episode of CovertComm-v0 under one power controller, print the metrics "
        "of covert_uav.evaluation and save a plot of the received power at the UAVs, the links and the scene "
        "to a new folder outputs/simulate/<UTC time> (or --out).",
    )
    p.add_argument("--preset", default="paper", help="scenario preset")
    p.add_argument("--controller", default="per_node", help="controller name in baselines.available()")
    p.add_argument("--predictor", default="constant_turn",
                   help="the CU's forecaster: 'oracle', a name in predictors.available(), or gkae:PATH / kae:PATH "
                        "for a model file")
    p.add_argument("--detector", default=None, help="the wardens' detector (config field detector=); None: the preset's")
    p.add_argument("--steps", type=int, default=800, help="episode length in steps of 0.1 s")
    p.add_argument("--seed", type=int, default=0, help="env seed of the episode")
    p.add_argument("--out", default=None, help="folder for the plot and metrics.json; None: a new outputs/simulate/<UTC time>")
    p.add_argument("--json", default=None, help="write the metrics as JSON to this path; without --out, nothing else is written")
    p.add_argument("--no-plot", action="store_true", help="skip the plot")
    add_set_argument(p)
    p.set_defaults(func=run)


def predictor_from_cli(text: str):
    """``oracle``, a registry name, or ``NAME:PATH`` (a model file: ``predictors.get(NAME, path=PATH)``)."""
    import predictors
    from covert_env.validation import did_you_mean

    if text == "oracle":
        return "oracle"
    name, sep, path = text.partition(":")
    if not predictors.known(name):
        raise ValueError(f"--predictor: unknown predictor {name!r}; expected 'oracle', one of {predictors.available()} "
                         f"(each also as NAME{predictors.TRACKED_SUFFIX}), or NAME:PATH for a model file"
                         + did_you_mean(name, ["oracle", *predictors.available()]))
    return predictors.get(name, path=path) if sep else predictors.get(name)


def run(args: argparse.Namespace) -> int:
    from rich.table import Table

    import baselines
    import covert_env

    from .evaluation import run_episodes
    from .outputs import console, run_folder, write_json
    from covert_env.config import make_config

    from .plots import episode_plot
    from .settings import parse_sets

    overrides = parse_sets(args.set)
    if args.detector is not None:
        overrides["detector"] = args.detector
    config = make_config(args.preset, **overrides)  # a bad setting fails here, naming the field
    env = covert_env.CovertCommEnv(config=config, predictor=predictor_from_cli(args.predictor))
    controller = baselines.get(args.controller, env.config)
    result = run_episodes(controller, env, [args.seed], args.steps, keep_info=("received_power", "uav_positions"))
    metrics = result.metrics.as_dict()

    table = Table(title=f"{args.controller} with {args.predictor} forecasts, preset {args.preset}, seed {args.seed}, "
                        f"{metrics['steps']} steps")
    table.add_column("metric")
    table.add_column("value", justify="right")
    for key, label in LABELS:
        table.add_row(label, f"{metrics[key]:.3g}")
    console().print(table)

    payload = {"args": {k: v for k, v in vars(args).items() if k != "func"}, "set": parse_sets(args.set),
               "covertness_epsilon": result.covertness_epsilon, **metrics}
    written = []
    if args.json:
        written.append(write_json(payload, args.json))
    if args.out is not None or not args.json:
        out = run_folder("simulate", args.out)
        written.append(write_json(payload, out / "metrics.json"))
        if not args.no_plot:
            written.append(episode_plot(env, result.records, out / "episode.png", title=table.title))
    env.close()
    print("wrote " + ", ".join(str(p) for p in written))
    return 0
