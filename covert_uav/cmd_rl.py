"""``covert-uav train-rl`` and ``covert-uav eval-rl``: the learned power controllers.

``train-rl --algo ppo`` (default) trains plain PPO on the env's native action
(:mod:`baselines.ppo_power`: a torch trainer on the native vector env, one
network shared over node rows): ``--kind central`` (controller ``rl_power``)
or ``--kind shared`` (``rl_power_shared``, each node on its own observation).
``--algo gate`` trains the keep-or-silence gate on the closed form with
Stable-Baselines3 (:mod:`baselines.rl_training`; controllers ``rl_gate``,
``rl_gate_shared``). ``--engine rllib`` trains a shared per-node policy with
Ray RLlib (:mod:`baselines.rllib_training`; ``--algo ppo``: the plain power,
``--algo gate``: the gate; a local Ray instance or ``--address``,
``--num-env-runners K``). All write atomically and resume (``--resume``).

``eval-rl`` runs a policy file (``.pt`` power policy, SB3 zip gate) or an
RLlib checkpoint folder and simple references (per-node closed form,
covertness-first MILP, silence, full power) on the same seeds.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from baselines.ppo_power import PowerSpec
from baselines.rl_spec import TrainSpec

from .settings import add_set_argument

_D = TrainSpec()
_P = PowerSpec()
ALGOS = ("ppo", "gate")
#: --kind when none is given: each engine's default (RLlib trains only the shared per-node policy)
DEFAULT_KIND = {"sb3": _D.kind, "rllib": "shared"}


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "train-rl",
        help="train a learned power controller (plain PPO on the power, or the gate on the closed form)",
        description=(
            "--algo ppo: PPO on the env's own action (one power per node), a torch trainer on the native vector "
            "env with one network shared over node rows (controllers rl_power, rl_power_shared). --algo gate: "
            "SB3 PPO deciding per node between its closed-form power tau_n(C) and silence (rl_gate, "
            "rl_gate_shared). Writes --out (policy + JSON metadata) atomically, a CSV learning curve beside it, "
            "and checkpoints at episode boundaries into <out>_checkpoints/ (--resume continues from the latest "
            "with the same generators, so the result equals an uninterrupted run)."
        ),
    )
    p.add_argument("--algo", choices=ALGOS, default="ppo", help="ppo: plain PPO on the power; gate: the closed-form gate")
    p.add_argument("--engine", choices=("torch", "sb3", "rllib"), default=None,
                   help="training library; None: torch for --algo ppo, sb3 for --algo gate (rllib trains shared only)")
    p.add_argument("--kind", choices=("central", "shared"), default=None,
                   help="central: the central unit's observation; shared: each node on its own PettingZoo "
                        "observation, one network for all; None: central, shared with --engine rllib (its only kind)")
    p.add_argument("--preset", default=_P.preset, help="scenario preset")
    p.add_argument("--predictor", default=_P.predictor, help="the env's UAV forecaster")
    p.add_argument("--timesteps", type=int, default=None,
                   help=f"env steps; None: {_P.env_steps} for --algo ppo, {_D.env_steps} for --algo gate")
    p.add_argument("--seed", type=int, default=0, help="seed of torch, numpy and the scenarios")
    p.add_argument("--n-envs", type=int, default=None,
                   help=f"environments stepped together; None: {_P.num_envs} for --algo ppo, {_D.n_envs} for --algo gate")
    p.add_argument("--n-steps", type=int, default=None,
                   help=f"steps per env per rollout; None: {_P.rollout_steps} for --algo ppo, {_D.n_steps} for --algo gate")
    p.add_argument("--episode-steps", type=int, default=None, help=f"steps per episode; None: {_P.episode_steps}")
    p.add_argument("--epochs", type=int, default=None,
                   help=f"update epochs per rollout; None: {_P.epochs} for --algo ppo, {_D.n_epochs} for --algo gate")
    p.add_argument("--minibatches", type=int, default=_P.minibatches, help="--algo ppo: minibatches per epoch")
    p.add_argument("--batch-size", type=int, default=_D.batch_size, help="--algo gate: node rows per minibatch")
    p.add_argument("--learning-rate", type=float, default=None,
                   help=f"Adam step size; None: {_P.learning_rate} for --algo ppo, {_D.learning_rate} for --algo gate")
    p.add_argument("--learning-rate-final", type=float, default=_P.learning_rate_final,
                   help="--algo ppo: the learning rate falls linearly to this over --std-decay-steps; None: constant")
    p.add_argument("--select", choices=("last", "best_eval"), default=_P.select,
                   help="--algo ppo: weights written: the last, or those of the held-out evaluation with the "
                        "highest reward (held-out seeds, never the benchmark's)")
    p.add_argument("--gamma", type=float, default=_P.gamma, help="--algo ppo: discount (0: each step a bandit)")
    p.add_argument("--hidden", type=int, default=_P.hidden, help="--algo ppo: hidden units per layer")
    p.add_argument("--log-std-init", type=float, default=_P.log_std_init, help="--algo ppo: initial log std of the action")
    p.add_argument("--ent-coef", type=float, default=_P.ent_coef, help="--algo ppo: entropy bonus")
    p.add_argument("--log-std-final", type=float, default=_P.log_std_final,
                   help="--algo ppo: a fixed log std going linearly from --log-std-init to this; None: learned")
    p.add_argument("--std-decay-steps", type=int, default=_P.std_decay_steps,
                   help="--algo ppo: env steps over which the fixed log std (and --learning-rate-final) decays")
    p.add_argument("--power-weight", type=float, default=_P.power_weight,
                   help="--algo ppo: weight of the env's power penalty in the training reward")
    p.add_argument("--blame-share", type=float, default=_P.blame_share,
                   help="--algo ppo: share of the detection charge split by each node's part of what the warden hears")
    p.add_argument("--detection-weight", type=float, default=None,
                   help=f"weight of each node's detection charge; None: {_P.detection_weight} for --algo ppo (the "
                        f"env's reward), {_D.detection_weight} (x N x detection_penalty) for --algo gate")
    p.add_argument("--eval-every", type=int, default=_P.eval_every, help="--algo ppo: episodes between evaluations")
    p.add_argument("--eval-envs", type=int, default=_P.eval_envs, help="--algo ppo: held-out scenarios per evaluation")
    p.add_argument("--eval-steps", type=int, default=_P.eval_steps, help="--algo ppo: steps per evaluation")
    p.add_argument("--checkpoint-every", type=int, default=None,
                   help=f"episodes between checkpoints; None: {_P.checkpoint_every} for --algo ppo, "
                        f"{_D.checkpoint_every} for --algo gate")
    p.add_argument("--init-from", default="", help="--algo ppo: a power policy file whose weights start the run")
    p.add_argument("--out", default=None, help="policy file, with --engine rllib a checkpoint folder; None: "
                                               "outputs/train-rl/<controller>_<preset>.pt (--algo gate: "
                                               "ppo_<preset>.zip; rllib: rllib_<controller>_<preset>)")
    p.add_argument("--log", default=None, help="learning-curve CSV; None: <out>.csv")
    p.add_argument("--resume", action="store_true", help="continue from the latest checkpoint")
    p.add_argument("--threads", type=int, default=1, help="torch threads (per worker process)")
    p.add_argument("--workers", type=int, default=_P.workers,
                   help="--algo ppo: processes, each stepping --n-envs / WORKERS sub-envs with its own copy of the "
                        "policy, gradients averaged (the same seed and WORKERS give the same weights)")
    p.add_argument("--address", default=None, help="--engine rllib: Ray cluster to join; None: a local Ray instance")
    p.add_argument("--num-env-runners", type=int, default=1, help="--engine rllib: env runner processes")
    p.add_argument("--no-progress", action="store_true", help="no progress line")
    p.set_defaults(func=cmd_train)

    e = subparsers.add_parser(
        "eval-rl",
        help="evaluate a learned policy against closed form, covertness-first, silence and full power",
        description="Run a policy (.pt power policy, SB3 zip gate or RLlib checkpoint folder) and references on "
                    "the same seeds.",
    )
    e.add_argument("--policy", default=None, help="policy file or RLlib checkpoint; None: the shipped rl_gate for --preset")
    e.add_argument("--preset", default="hard_flocking", help="scenario preset")
    e.add_argument("--predictor", default=None, help="the env's forecaster, a name or NAME:PATH for a model file; None: the one the policy was trained with")
    e.add_argument("--seeds", type=int, default=4, help="episodes, seeds 1000 .. 1000+seeds-1")
    e.add_argument("--steps", type=int, default=400, help="steps per episode")
    e.add_argument("--no-references", action="store_true", help="evaluate the policy only")
    e.add_argument("--json", default=None, help="also write the results to this JSON file")
    add_set_argument(e)
    e.set_defaults(func=cmd_eval)


def _pick(value: Any, default: Any) -> Any:
    return default if value is None else value


#: spec fields whose option is named otherwise (the rest are --FIELD-WITH-DASHES)
_FLAG_OF_FIELD = {"env_steps": "--timesteps", "num_envs": "--n-envs", "rollout_steps": "--n-steps",
                  "n_epochs": "--epochs", "epochs": "--epochs"}


def _validated(spec: Any, args: argparse.Namespace) -> Any:
    """``spec.validate()``, its error prefixed with the option that set the field it names."""
    try:
        return spec.validate()
    except ValueError as err:
        field = str(err).split(" ", 1)[0]
        flag = _FLAG_OF_FIELD.get(field, "--" + field.replace("_", "-"))
        if hasattr(args, flag[2:].replace("-", "_")):
            raise ValueError(f"{flag}: {err}") from None
        raise


def _specs(args: argparse.Namespace) -> tuple[str, Any]:
    """(engine, spec) from the arguments."""
    from covert_env.config import PRESETS
    from covert_env.validation import unknown_name

    if args.preset not in PRESETS:
        raise unknown_name("preset", args.preset, sorted(PRESETS), prefix="--preset: ")
    engine = args.engine or ("torch" if args.algo == "ppo" else "sb3")
    kind = args.kind or DEFAULT_KIND.get(engine, "central")
    if engine == "rllib" and kind != "shared":
        raise ValueError(f"--engine rllib trains the shared per-node policy only (--kind shared), got --kind {kind}")
    if engine == "torch" and args.algo != "ppo":
        raise ValueError("--engine torch trains --algo ppo; the gate trains with --engine sb3 or rllib")
    if engine == "sb3" and args.algo != "gate":
        raise ValueError("--engine sb3 trains --algo gate; plain PPO trains with --engine torch (default) or rllib")
    if args.algo == "gate" or engine == "rllib":
        if args.workers != 1:
            raise ValueError(f"--workers {args.workers}: worker processes are for --algo ppo on the torch engine "
                             "(--engine rllib: --num-env-runners)")
        spec = TrainSpec(
            preset=args.preset, predictor=args.predictor, kind=kind, env_steps=_pick(args.timesteps, _D.env_steps),
            seed=args.seed, n_envs=_pick(args.n_envs, _D.n_envs), n_steps=_pick(args.n_steps, _D.n_steps),
            episode_steps=_pick(args.episode_steps, _D.episode_steps), batch_size=args.batch_size,
            n_epochs=_pick(args.epochs, _D.n_epochs), learning_rate=_pick(args.learning_rate, _D.learning_rate),
            detection_weight=_pick(args.detection_weight, _D.detection_weight if args.algo == "gate" else 1.0),
            checkpoint_every=_pick(args.checkpoint_every, _D.checkpoint_every),
        )
        return engine, _validated(spec, args)
    spec = PowerSpec(
        preset=args.preset, predictor=args.predictor, kind=kind, env_steps=_pick(args.timesteps, _P.env_steps),
        seed=args.seed, num_envs=_pick(args.n_envs, _P.num_envs), rollout_steps=_pick(args.n_steps, _P.rollout_steps),
        episode_steps=_pick(args.episode_steps, _P.episode_steps), epochs=_pick(args.epochs, _P.epochs),
        minibatches=args.minibatches, learning_rate=_pick(args.learning_rate, _P.learning_rate), gamma=args.gamma,
        hidden=args.hidden, log_std_init=args.log_std_init, log_std_final=args.log_std_final,
        std_decay_steps=args.std_decay_steps, blame_share=args.blame_share, power_weight=args.power_weight,
        ent_coef=args.ent_coef,
        detection_weight=_pick(args.detection_weight, _P.detection_weight), eval_every=args.eval_every,
        eval_envs=args.eval_envs, eval_steps=args.eval_steps,
        checkpoint_every=_pick(args.checkpoint_every, _P.checkpoint_every), init_from=args.init_from,
        learning_rate_final=args.learning_rate_final, select=args.select, workers=args.workers,
    )
    return engine, _validated(spec, args)


def cmd_train(args: argparse.Namespace) -> int:
    engine, spec = _specs(args)
    name = {("ppo", "central"): "rl_power", ("ppo", "shared"): "rl_power_shared",
            ("gate", "central"): "ppo", ("gate", "shared"): "ppo_shared"}[(args.algo, spec.kind)]
    suffix = "" if engine == "rllib" else (".pt" if engine == "torch" else ".zip")
    out = Path(args.out or f"outputs/train-rl/{'rllib_' if engine == 'rllib' else ''}{name}_{args.preset}{suffix}")
    command = "covert-uav " + shlex.join(getattr(args, "argv", sys.argv[1:]))
    note = lambda msg: print(msg, file=sys.stderr)
    t0 = time.time()
    last = [0.0]

    def progress(steps: int) -> None:
        if not args.no_progress and time.time() - last[0] > 5.0:
            last[0] = time.time()
            print(f"\rtrain-rl: {steps}/{spec.env_steps} env steps, {time.time() - t0:.0f} s", end="", file=sys.stderr)

    if engine == "rllib":
        from baselines.rllib_training import train_rllib

        result = train_rllib(spec, out, resume=args.resume, address=args.address, num_env_runners=args.num_env_runners,
                             threads=args.threads, action=args.algo, note=note)
        print(f"\ntrain-rl: {result['env_steps']} env steps in {result['wall_s']:.0f} s "
              f"({result['env_steps_per_s']:.0f} env-steps/s, {args.num_env_runners} runner(s)); wrote {out}")
        return 0
    log = Path(args.log) if args.log else out.with_suffix(".csv")
    if engine == "torch":
        from baselines.ppo_power import train as train_power

        try:
            result = train_power(spec, out, resume=args.resume, log_path=log, command=command, threads=args.threads,
                                 progress=progress, note=note)
        except KeyboardInterrupt:
            print(f"\ntrain-rl: interrupted; the same command with --resume continues from the last checkpoint "
                  f"in {out.with_name(out.stem + '_checkpoints')}", file=sys.stderr)
            return 130
        print(f"\ntrain-rl: {result['env_steps']} env steps in {result['wall_s']:.0f} s wall, {result['cpu_s']:.0f} s CPU "
              f"({result['env_steps'] / max(result['cpu_s'], 1e-9):.0f} env-steps per CPU-second); wrote {out} and {log}")
        return 0
    from baselines.rl_training import train

    model = train(spec, out, resume=args.resume, log_path=log, command=command, threads=args.threads,
                  progress=progress, note=note)
    print(f"\ntrain-rl: {model.num_timesteps // model.env.num_envs * spec.n_envs} env steps in "
          f"{time.time() - t0:.0f} s; wrote {out} and {log}")
    return 0


def load_controller(policy: str | None, preset: str, predictor: str | None, overrides: dict | None = None) -> Any:
    """A policy controller from a power policy file (.pt: rl_power or rl_power_shared, by its
    metadata), a zip (rl_gate or rl_gate_shared) or an RLlib checkpoint folder, on ``preset``
    with configuration ``overrides`` (``--set``)."""
    from covert_env.config import make_config

    config = make_config(preset, **(overrides or {}))
    if policy is not None and Path(policy).is_dir():
        from baselines.rllib_policy import RLlibPolicy

        return RLlibPolicy(config, path=policy)
    if policy is not None and Path(policy).suffix == ".pt":
        from baselines.rl_power import PowerPolicy, SharedPowerPolicy, read_kind

        cls = SharedPowerPolicy if read_kind(policy) == "shared" else PowerPolicy
        return cls(config, path=policy)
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
    from baselines.predictor_record import mismatch_note

    name, _, model_path = predictor.partition(":")
    text = mismatch_note(getattr(policy, "meta", {}), name, policy.config, model_path or None,
                         f"{policy.name} policy {str(policy.path)!r}", hint=f"--predictor {name}:FILE")
    if text is not None:
        print("note: " + text, file=sys.stderr)
    seeds = list(range(1000, 1000 + args.seeds))
    controllers: dict[str, Any] = {policy.name: policy}
    if not args.no_references:
        for name in ("per_node", "covert_first", "silence", "full_power"):
            controllers[name] = baselines.get(name, policy.config)
    results = {name: run_episodes(c, policy.config, seeds, args.steps, predictor=forecaster).metrics.as_dict()
               for name, c in controllers.items()}
    print(f"preset={args.preset} predictor={predictor} seeds={seeds[0]}..{seeds[-1]} steps={args.steps} "
          f"policy={policy.path}")
    print(f"{'controller':<16} " + " ".join(f"{h:>9}" for h, _ in EVAL_COLUMNS))
    for name, row in results.items():
        print(f"{name:<16} " + " ".join(f"{row[k]:>9.4f}" for _, k in EVAL_COLUMNS))
    print("columns: " + ", ".join(f"{h} = {k}" for h, k in EVAL_COLUMNS))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        payload = {"preset": args.preset, "set": overrides, "predictor": predictor, "seeds": seeds, "steps": args.steps,
                   "policy": str(policy.path), "results": results}
        Path(args.json).write_text(json.dumps(payload, indent=2))
    return 0
