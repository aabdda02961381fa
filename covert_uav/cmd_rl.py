"""``covert-uav train-rl`` and ``covert-uav eval-rl``: the learned power controllers.

``train-rl`` trains a per-node PPO gate (:mod:`baselines.rl_training`):
``--kind central`` (controller ``rl``, rows from the central unit's
observation) or ``--kind shared`` (controller ``rl_shared``, each node on its
own PettingZoo observation), with Stable-Baselines3 (default) or, with
``--engine rllib``, Ray RLlib (:mod:`baselines.rllib_training`: the
PettingZoo env with one shared policy, a local Ray instance or ``--address``,
``--num-env-runners K``). Both write atomically and resume (``--resume``).

``eval-rl`` runs a policy file (SB3 zip) or an RLlib checkpoint folder and
simple references (per-node closed form, covertness-first MILP, silence, full
power) on the same seeds.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from baselines.rl_spec import TrainSpec

from .settings import add_set_argument

_D = TrainSpec()
#: --kind when none is given: each engine's default (RLlib trains only the shared per-node policy)
DEFAULT_KIND = {"sb3": _D.kind, "rllib": "shared"}


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "train-rl",
        help="train a learned power controller (PPO, per-node gate on the closed form)",
        description=(
            "Train PPO: one network with shared weights decides for every node whether it sends its "
            "closed-form power tau_n(C) or stays silent. Writes --out (zip + JSON metadata) atomically, "
            "a CSV learning curve beside it, and checkpoints at episode boundaries into <out>_checkpoints/ "
            "(--resume continues from the latest with the same generators, so the result equals an "
            "uninterrupted run)."
        ),
    )
    p.add_argument("--engine", choices=("sb3", "rllib"), default="sb3", help="training library")
    p.add_argument("--kind", choices=("central", "shared"), default=None,
                   help="central: rows from the central unit's observation (controller rl); shared: each node on "
                        "its own PettingZoo observation (controller rl_shared); None: the engine's default, "
                        f"{', '.join(f'{k} with --engine {e}' for e, k in DEFAULT_KIND.items())} (its only kind)")
    p.add_argument("--preset", default=_D.preset, help="scenario preset")
    p.add_argument("--predictor", default=_D.predictor, help="the env's UAV forecaster")
    p.add_argument("--timesteps", type=int, default=_D.env_steps, help="scenario steps")
    p.add_argument("--seed", type=int, default=_D.seed, help="seed of torch, numpy and the scenarios")
    p.add_argument("--n-envs", type=int, default=_D.n_envs, help="environments stepped together")
    p.add_argument("--n-steps", type=int, default=_D.n_steps, help="steps per env per rollout")
    p.add_argument("--episode-steps", type=int, default=_D.episode_steps, help="steps per episode")
    p.add_argument("--batch-size", type=int, default=_D.batch_size, help="node rows per minibatch")
    p.add_argument("--learning-rate", type=float, default=_D.learning_rate, help="Adam step size")
    p.add_argument("--detection-weight", type=float, default=_D.detection_weight,
                   help="weight of the per-node detection blame, in units of N x detection_penalty")
    p.add_argument("--checkpoint-every", type=int, default=_D.checkpoint_every, help="episodes between checkpoints")
    p.add_argument("--out", default=None, help="model .zip, with --engine rllib a checkpoint folder; None: "
                                               "outputs/train-rl/ppo_<preset>.zip (rllib: outputs/train-rl/rllib_<preset>)")
    p.add_argument("--log", default=None, help="learning-curve CSV; None: <out without .zip>.csv")
    p.add_argument("--resume", action="store_true", help="continue from the latest checkpoint")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--address", default=None, help="--engine rllib: Ray cluster to join; None: a local Ray instance")
    p.add_argument("--num-env-runners", type=int, default=1, help="--engine rllib: env runner processes")
    p.add_argument("--no-progress", action="store_true", help="no progress line")
    p.set_defaults(func=cmd_train)

    e = subparsers.add_parser(
        "eval-rl",
        help="evaluate a learned policy against closed form, covertness-first, silence and full power",
        description="Run a policy (SB3 zip or RLlib checkpoint folder) and references on the same seeds.",
    )
    e.add_argument("--policy", default=None, help="policy file or RLlib checkpoint; None: the shipped one for --preset")
    e.add_argument("--preset", default="hard_flocking", help="scenario preset")
    e.add_argument("--predictor", default=None, help="the env's forecaster, a name or NAME:PATH for a model file; None: the one the policy was trained with")
    e.add_argument("--seeds", type=int, default=4, help="episodes, seeds 1000 .. 1000+seeds-1")
    e.add_argument("--steps", type=int, default=400, help="steps per episode")
    e.add_argument("--no-references", action="store_true", help="evaluate the policy only")
    e.add_argument("--json", default=None, help="also write the results to this JSON file")
    add_set_argument(e)
    e.set_defaults(func=cmd_eval)


def cmd_train(args: argparse.Namespace) -> int:
    out = Path(args.out or f"outputs/train-rl/{'rllib' if args.engine == 'rllib' else 'ppo'}_{args.preset}"
               + ("" if args.engine == "rllib" else ".zip"))
    kind = args.kind or DEFAULT_KIND[args.engine]
    if args.engine == "rllib" and kind != "shared":
        raise ValueError(f"--engine rllib trains the shared per-node policy only (--kind shared), got --kind {kind}")
    spec = TrainSpec(
        preset=args.preset, predictor=args.predictor, kind=kind, env_steps=args.timesteps, seed=args.seed,
        n_envs=args.n_envs, n_steps=args.n_steps, episode_steps=args.episode_steps, batch_size=args.batch_size,
        learning_rate=args.learning_rate, detection_weight=args.detection_weight,
        checkpoint_every=args.checkpoint_every,
    ).validate()
    command = "covert-uav train-rl " + " ".join(shlex.quote(a) for a in sys.argv[2:]) if len(sys.argv) > 2 else ""
    note = lambda msg: print(msg, file=sys.stderr)
    t0 = time.time()
    last = [0.0]

    def progress(steps: int) -> None:
        if not args.no_progress and time.time() - last[0] > 5.0:
            last[0] = time.time()
            print(f"\rtrain-rl: {steps}/{args.timesteps} env steps, {time.time() - t0:.0f} s", end="", file=sys.stderr)

    if args.engine == "rllib":
        from baselines.rllib_training import train_rllib

        result = train_rllib(spec, out, resume=args.resume, address=args.address,
                             num_env_runners=args.num_env_runners, threads=args.threads, note=note)
        print(f"\ntrain-rl: {result['env_steps']} env steps in {result['wall_s']:.0f} s "
              f"({result['env_steps_per_s']:.0f} env-steps/s, {args.num_env_runners} runner(s)); wrote {out}")
        return 0
    from baselines.rl_training import train

    log = Path(args.log) if args.log else out.with_suffix(".csv")
    model = train(spec, out, resume=args.resume, log_path=log, command=command, threads=args.threads,
                  progress=progress, note=note)
    print(f"\ntrain-rl: {model.num_timesteps // model.env.num_envs * spec.n_envs} env steps in "
          f"{time.time() - t0:.0f} s; wrote {out} and {log}")
    return 0


def load_controller(policy: str | None, preset: str, predictor: str | None, overrides: dict | None = None) -> Any:
    """A policy controller from a zip (rl or rl_shared, by its metadata) or an RLlib checkpoint folder,
    on ``preset`` with configuration ``overrides`` (``--set``)."""
    from covert_env.config import make_config

    config = make_config(preset, **(overrides or {}))
    if policy is not None and Path(policy).is_dir():
        from baselines.rllib_policy import RLlibPolicy

        return RLlibPolicy(config, path=policy)
    from baselines.rl_policy import RLPolicy, _zip_data

    if policy is not None and Path(policy).is_file() and _zip_data(Path(policy)).get("covert_rl", {}).get("kind") == "shared":
        from baselines.rl_shared import SharedRLPolicy

        return SharedRLPolicy(config, path=policy)
    return RLPolicy(config, path=policy, preset=preset if policy is None else None,
                    predictor=(predictor or "gkae").partition(":")[0])  # gkae:PATH runs the gkae policy


EVAL_COLUMNS = (("reward", "mean_reward"), ("detected", "detection_rate"), ("links>=C", "link_satisfaction"),
                ("connected", "connected_fraction"), ("rx max", "rx_ratio_max"), ("power mW", "mean_power_mw"),
                ("ms", "decision_ms_median"))


def cmd_eval(args: argparse.Namespace) -> int:
    """The policy and the references on the same seeds, through :func:`covert_uav.evaluation.run_episodes`."""
    import torch

    import baselines

    from .evaluation import run_episodes

    for key in ("seeds", "steps"):
        if getattr(args, key) < 1:
            raise ValueError(f"--{key} must be a positive integer, got {getattr(args, key)!r}")
    from .settings import parse_sets

    overrides = parse_sets(args.set)
    from covert_env.config import make_config

    make_config(args.preset, **overrides)  # a bad setting fails here, naming the field
    torch.set_num_threads(1)
    from .cmd_simulate import predictor_from_cli

    policy = load_controller(args.policy, args.preset, args.predictor, overrides)
    predictor = args.predictor or policy.predictor_name
    forecaster = predictor_from_cli(predictor) if ":" in predictor else predictor  # NAME:PATH, a model file
    seeds = list(range(1000, 1000 + args.seeds))
    controllers: dict[str, Any] = {policy.name: policy}
    if not args.no_references:
        for name in ("per_node", "covert_first", "silence", "full_power"):
            controllers[name] = baselines.get(name, policy.config)
    results = {name: run_episodes(c, policy.config, seeds, args.steps, predictor=forecaster).metrics.as_dict()
               for name, c in controllers.items()}
    print(f"preset={args.preset} predictor={predictor} seeds={seeds[0]}..{seeds[-1]} steps={args.steps} "
          f"policy={policy.path}")
    print(f"{'controller':<13} " + " ".join(f"{h:>9}" for h, _ in EVAL_COLUMNS))
    for name, row in results.items():
        print(f"{name:<13} " + " ".join(f"{row[k]:>9.4f}" for _, k in EVAL_COLUMNS))
    print("columns: " + ", ".join(f"{h} = {k}" for h, k in EVAL_COLUMNS))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        payload = {"preset": args.preset, "set": overrides, "predictor": predictor, "seeds": seeds, "steps": args.steps,
                   "policy": str(policy.path), "results": results}
        Path(args.json).write_text(json.dumps(payload, indent=2))
    return 0
