"""``covert-uav eval-rl``: a PPO policy against simple references on the same seeds.

The references are the per-node closed form P_n = tau_n(C) (with the
controllers' 1e-3 headroom), silence and full power. A multi-agent
(parameter-shared) policy runs on the PettingZoo env through
:class:`covert_uav.evaluation.SharedPolicy`. Metrics: :mod:`covert_uav.evaluation`.
"""

from __future__ import annotations

import argparse

#: printed columns: (header, metric name of covert_uav.evaluation)
COLUMNS = (("reward", "mean_reward"), ("det", "detection_rate"), ("P mean", "detection_probability_mean"),
           ("links", "link_satisfaction"), ("conn", "connected_fraction"), ("rx max", "rx_ratio_max"),
           ("rx med", "rx_ratio_median"), ("mW", "mean_power_mw"))
SEED_BASE = 1000
REFERENCES = (("closed_form", "per_node"), ("silence", "silence"), ("full_power", "full_power"))


def register(subparsers: argparse._SubParsersAction) -> None:
    e = subparsers.add_parser(
        "eval-rl",
        help="evaluate a PPO policy against closed form, silence and full power",
        description=(
            "Run the RL policy and simple references (per-node closed form tau_n(C), silence, full power) "
            f"on the same seeds ({SEED_BASE} .. {SEED_BASE} + seeds - 1); print mean reward, detection, link "
            "satisfaction, connectivity, received power and mean power (definitions: covert_uav.evaluation)."
        ),
    )
    e.add_argument("--policy", default=None, help="model .zip; None: the shipped baselines/models/ppo_covert.zip")
    e.add_argument("--preset", default="paper", help="scenario preset")
    e.add_argument("--predictor", default="constant_velocity",
                   help="the env's UAV forecaster: 'oracle', a predictor name, or gkae:PATH for a model file")
    e.add_argument("--seeds", type=int, default=10, help=f"episodes, seeds {SEED_BASE} .. {SEED_BASE}+seeds-1")
    e.add_argument("--steps", type=int, default=800, help="steps per episode")
    e.add_argument("--json", default=None, help="also write the results to this JSON file")
    e.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    import torch

    import baselines
    from baselines.rl_policy import DEFAULT_MODEL_PATH, RLPolicy, load_model
    from covert_env.config import make_config
    from covert_env.validation import check_integer

    from .cmd_simulate import predictor_from_cli
    from .evaluation import SharedPolicy, run_episodes
    from .outputs import write_json

    check_integer("--seeds", args.seeds, minimum=1)
    check_integer("--steps", args.steps, minimum=1)
    torch.set_num_threads(1)
    config = make_config(args.preset)
    predictor = predictor_from_cli(args.predictor)
    path = Path(args.policy or DEFAULT_MODEL_PATH)
    model = load_model(path)
    seeds = list(range(SEED_BASE, SEED_BASE + args.seeds))
    if getattr(model, "covert_rl", {}).get("multi_agent"):
        controllers = {"rl_shared": SharedPolicy(model)}
    else:
        controllers = {"rl": RLPolicy(config, path=path)}
    controllers.update({label: baselines.get(name, config) for label, name in REFERENCES})
    results = {name: run_episodes(c, config, seeds, args.steps, predictor=predictor).metrics.as_dict()
               for name, c in controllers.items()}

    print(f"preset={args.preset} predictor={args.predictor} seeds={seeds[0]}..{seeds[-1]} steps={args.steps} "
          f"policy={path}")
    print(f"{'controller':<12} " + " ".join(f"{h:>9}" for h, _ in COLUMNS))
    for name, row in results.items():
        print(f"{name:<12} " + " ".join(f"{row[k]:>9.4f}" for _, k in COLUMNS))
    print("columns: " + ", ".join(f"{h} = {k}" for h, k in COLUMNS))
    if args.json:
        write_json({"preset": args.preset, "predictor": args.predictor, "seeds": seeds, "steps": args.steps,
                    "policy": str(path), "results": results}, args.json)
    return 0
