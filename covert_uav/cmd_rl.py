"""``covert-uav train-rl`` and ``covert-uav eval-rl``: PPO for the central unit.

``train-rl`` trains Stable-Baselines3 PPO on ``CovertComm-v0`` (built with
``make_vec_env``, seen through :class:`baselines.rl_policy.RLEnvWrapper`), with
a progress bar, TensorBoard logs, atomic periodic checkpoints and ``--resume``.
``--multi-agent`` trains one parameter-shared policy for all nodes over the
PettingZoo env through SuperSuit instead (not usable by ``RLPolicy``). It
learns, but less well than the central policy: with ``--multi-agent --timesteps
1200000 --n-envs 2 --n-steps 128 --batch-size 800`` (1.2M node-steps, 3 min),
``eval-rl --seeds 10`` on the paper preset gives reward 0.9969, satisfaction
0.9994, detection rate 0.001 and 1.46 mW mean power; it is not shipped.

``eval-rl`` runs a policy against simple references on the same seeds: the
per-node closed form P_n = tau_n(C) (with the controllers' 1e-3 headroom),
silence and full power, each through :func:`covert_uav.evaluation.run_episodes`.

The PPO settings are fixed here (:data:`PPO_DEFAULTS`); the reward of one step
depends only on that step's action, so the discount is 0 (a contextual bandit).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

DEFAULT_OUT = "outputs/train-rl/ppo_covert.zip"

#: PPO hyperparameters; n_steps, batch_size and learning_rate can be changed on the command line
PPO_DEFAULTS: dict[str, Any] = {
    "learning_rate": 1e-3,
    "n_steps": 256,  # per env, per rollout
    "batch_size": 256,
    "n_epochs": 5,
    "gamma": 0.0,  # the action affects only the reward of its own step
    "gae_lambda": 1.0,
    "clip_range": 0.2,
    "ent_coef": 0.0,
}
NET_ARCH = [64, 64]
LOG_STD_INIT = -1.5

_CKPT_RE = re.compile(r"^step_(\d+)\.zip$")


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "train-rl",
        help="train a PPO power controller (Stable-Baselines3) on CovertComm-v0",
        description=(
            "Train PPO on CovertComm-v0. The policy outputs a correction u in [-1, 1] to the per-node "
            "closed form: action = required_action + residual_scale * u (residual_scale 0: absolute "
            "actions). Writes --out atomically, checkpoints every --checkpoint-every steps into "
            "<out>_checkpoints/ (--resume continues from the latest) and TensorBoard logs into --log-dir."
        ),
    )
    p.add_argument("--timesteps", type=int, default=200_000, help="total environment steps (default 200000)")
    p.add_argument("--seed", type=int, default=0, help="seed of numpy, torch and the environments (default 0)")
    p.add_argument("--preset", default="paper", help="scenario preset (default paper)")
    p.add_argument("--predictor", default="constant_velocity",
                   help="the env's UAV forecaster: 'oracle' or a predictor name (default constant_velocity)")
    p.add_argument("--num-nodes", type=int, default=None, help="override the preset's number of ground nodes N")
    p.add_argument("--n-envs", type=int, default=8, help="parallel environments in one process (default 8)")
    p.add_argument("--n-steps", type=int, default=PPO_DEFAULTS["n_steps"], help="steps per env per rollout (default 256)")
    p.add_argument("--batch-size", type=int, default=PPO_DEFAULTS["batch_size"], help="minibatch size (default 256)")
    p.add_argument("--learning-rate", type=float, default=PPO_DEFAULTS["learning_rate"], help="Adam step size (default 1e-3)")
    p.add_argument("--log-std-init", type=float, default=LOG_STD_INIT, help="initial log std of the Gaussian policy (default -1.5)")
    p.add_argument("--residual-scale", type=float, default=0.5,
                   help="action units of correction to the closed form at |u| = 1; 0 for absolute actions (default 0.5)")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"final model .zip (default {DEFAULT_OUT})")
    p.add_argument("--log-dir", default=None, help="TensorBoard log folder (default <out>_tb/); 'none' to disable")
    p.add_argument("--checkpoint-every", type=int, default=50_000, help="steps between checkpoints (default 50000)")
    p.add_argument("--resume", action="store_true", help="continue from the latest checkpoint in <out>_checkpoints/")
    p.add_argument("--multi-agent", action="store_true",
                   help="parameter-shared PPO over the PettingZoo env (one policy for every node)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train)

    e = subparsers.add_parser(
        "eval-rl",
        help="evaluate a PPO policy against closed form, silence and full power",
        description=(
            "Run the RL policy and simple references (per-node closed form tau_n(C), silence, full power) "
            "on the same seeds; report detection rate, link satisfaction, mean reward."
        ),
    )
    e.add_argument("--policy", default=None, help="model .zip (default: the shipped baselines/models/ppo_covert.zip)")
    e.add_argument("--preset", default="paper", help="scenario preset (default paper)")
    e.add_argument("--predictor", default="constant_velocity", help="the env's UAV forecaster (default constant_velocity)")
    e.add_argument("--seeds", type=int, default=10, help="episodes, seeds 1000 .. 1000+seeds-1 (default 10)")
    e.add_argument("--steps", type=int, default=800, help="steps per episode (default 800)")
    e.add_argument("--json", default=None, help="also write the results to this JSON file")
    e.set_defaults(func=cmd_eval)


# ------------------------------------------------------------------- helpers

def _check_positive_int(name: str, value: int) -> None:
    if value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")


def atomic_save(model: Any, path: Path) -> None:
    """Write an SB3 model to ``path`` through a temporary file and a rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            model.save(f, include=["covert_rl"])
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def checkpoint_dir(out: Path) -> Path:
    return out.with_name(out.stem + "_checkpoints")


def latest_checkpoint(folder: Path) -> Path | None:
    """The checkpoint with the most steps in ``folder``, or None."""
    if not folder.is_dir():
        return None
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _CKPT_RE.match(p.name))]
    return max(found)[1] if found else None


def make_checkpoint_callback(folder: Path, every: int, keep: int = 2):
    from stable_baselines3.common.callbacks import BaseCallback

    class AtomicCheckpoint(BaseCallback):
        """Every ``every`` steps, save ``step_<n>.zip`` atomically; keep the last ``keep``."""

        def _on_training_start(self) -> None:
            self._next = (self.num_timesteps // every + 1) * every

        def _on_step(self) -> bool:
            if self.num_timesteps >= self._next:
                self._next += every
                atomic_save(self.model, folder / f"step_{self.num_timesteps:09d}.zip")
                old = sorted(p for p in folder.iterdir() if _CKPT_RE.match(p.name))[:-keep]
                for p in old:
                    p.unlink()
            return True

    return AtomicCheckpoint()


def _make_env(args: argparse.Namespace, overrides: dict[str, Any], seed: int):
    """The vectorised training env: make_vec_env (single agent) or SuperSuit (multi-agent)."""
    if args.multi_agent:
        try:
            import supersuit as ss
        except ImportError as err:
            raise ImportError("--multi-agent needs SuperSuit: pip install 'covert-uav[multiagent]' (or pip install supersuit)") from err
        from stable_baselines3.common.vec_env import VecMonitor

        from covert_env import parallel_env

        penv = parallel_env(preset=args.preset, predictor=args.predictor, **overrides)
        venv = ss.pettingzoo_env_to_vec_env_v1(penv)
        venv = ss.concat_vec_envs_v1(venv, args.n_envs, num_cpus=0, base_class="stable_baselines3")
        # SuperSuit's SB3 wrapper has no seed(): seed the inner envs once; later resets keep their generators
        venv.venv.reset(seed=seed)
        return VecMonitor(venv)
    from stable_baselines3.common.env_util import make_vec_env

    import covert_env  # noqa: F401  registers CovertComm-v0
    from baselines.rl_policy import RLEnvWrapper

    return make_vec_env(
        "CovertComm-v0",
        n_envs=args.n_envs,
        seed=seed,
        env_kwargs={"preset": args.preset, "predictor": args.predictor, **overrides},
        wrapper_class=RLEnvWrapper,
        wrapper_kwargs={"residual_scale": args.residual_scale},
    )


# -------------------------------------------------------------------- train

def cmd_train(args: argparse.Namespace) -> int:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed

    from baselines.rl_policy import model_metadata
    from covert_env.config import make_config

    for name in ("timesteps", "n_envs", "n_steps", "batch_size", "checkpoint_every", "threads"):
        _check_positive_int(f"--{name.replace('_', '-')}", getattr(args, name))
    if not 0.0 <= args.residual_scale <= 2.0:
        raise ValueError(f"--residual-scale must lie in [0, 2], got {args.residual_scale!r}")
    out = Path(args.out)
    if out.suffix != ".zip":
        raise ValueError(f"--out must name a .zip file, got {args.out!r}")
    torch.set_num_threads(args.threads)
    set_random_seed(args.seed)

    overrides = {} if args.num_nodes is None else {"num_nodes": args.num_nodes}
    config = make_config(args.preset, **overrides)
    log_dir = None if (args.log_dir or "").lower() == "none" else (args.log_dir or str(out.with_name(out.stem + "_tb")))
    ckpts = checkpoint_dir(out)
    meta = model_metadata(
        config,
        0.0 if args.multi_agent else args.residual_scale,
        preset=args.preset,
        predictor=args.predictor,
        multi_agent=bool(args.multi_agent),
        seed=args.seed,
    )

    start = latest_checkpoint(ckpts) if args.resume else None
    if args.resume and start is None:
        print(f"train-rl: no checkpoint in {ckpts}; starting from scratch", file=sys.stderr)
    if start is not None:
        model = PPO.load(str(start), device="cpu", tensorboard_log=log_dir)
        saved = getattr(model, "covert_rl", {})
        for key in ("num_nodes", "num_uavs", "residual_scale", "multi_agent"):
            if saved.get(key) != meta[key]:
                raise ValueError(
                    f"checkpoint {str(start)!r} has {key}={saved.get(key)!r}, but this run asks for {key}={meta[key]!r}"
                )
        env = _make_env(args, overrides, args.seed + model.num_timesteps)
        model.set_env(env)
        print(f"train-rl: resuming from {start} at {model.num_timesteps} steps", file=sys.stderr)
    else:
        env = _make_env(args, overrides, args.seed)
        model = PPO(
            "MlpPolicy",
            env,
            **{**PPO_DEFAULTS, "n_steps": args.n_steps, "batch_size": args.batch_size, "learning_rate": args.learning_rate},
            policy_kwargs={"net_arch": NET_ARCH, "log_std_init": args.log_std_init},
            tensorboard_log=log_dir,
            seed=None if args.multi_agent else args.seed,  # multi-agent: seeded above (SuperSuit has no seed())
            device="cpu",
            verbose=0,
        )
    model.covert_rl = meta

    remaining = args.timesteps - model.num_timesteps
    t0 = time.time()
    if remaining > 0:
        model.learn(
            total_timesteps=remaining,
            callback=make_checkpoint_callback(ckpts, args.checkpoint_every),
            progress_bar=not args.no_progress,
            reset_num_timesteps=start is None,
            tb_log_name="ppo",
        )
    env.close()
    atomic_save(model, out)
    print(f"train-rl: {model.num_timesteps} steps in {time.time() - t0:.0f} s; wrote {out}")
    return 0


# --------------------------------------------------------------------- eval

#: printed columns: (header, metric name of covert_uav.evaluation)
EVAL_COLUMNS = (("reward", "mean_reward"), ("det", "detection_rate"), ("P mean", "detection_probability_mean"),
                ("links", "link_satisfaction"), ("conn", "connected_fraction"), ("rx max", "rx_ratio_max"),
                ("rx med", "rx_ratio_median"), ("mW", "mean_power_mw"))


def cmd_eval(args: argparse.Namespace) -> int:
    """The policy and the references on the same seeds, through :func:`covert_uav.evaluation.run_episodes`
    (a multi-agent policy acts on the PettingZoo env through :class:`~covert_uav.evaluation.SharedPolicy`)."""
    import torch

    import baselines
    from baselines.rl_policy import DEFAULT_MODEL_PATH, RLPolicy, load_model
    from covert_env.config import make_config

    from .evaluation import SharedPolicy, run_episodes

    _check_positive_int("--seeds", args.seeds)
    _check_positive_int("--steps", args.steps)
    torch.set_num_threads(1)
    config = make_config(args.preset)
    path = Path(args.policy or DEFAULT_MODEL_PATH)
    model = load_model(path)
    seeds = list(range(1000, 1000 + args.seeds))
    if getattr(model, "covert_rl", {}).get("multi_agent"):
        controllers: dict[str, Any] = {"rl_shared": SharedPolicy(model)}
    else:
        controllers = {"rl": RLPolicy(config, path=path)}
    for name, controller in (("closed_form", "per_node"), ("silence", "silence"), ("full_power", "full_power")):
        controllers[name] = baselines.get(controller, config)
    results = {name: run_episodes(c, config, seeds, args.steps, predictor=args.predictor).metrics.as_dict()
               for name, c in controllers.items()}
    print(f"preset={args.preset} predictor={args.predictor} seeds={seeds[0]}..{seeds[-1]} steps={args.steps} "
          f"policy={path}")
    print(f"{'controller':<12} " + " ".join(f"{h:>9}" for h, _ in EVAL_COLUMNS))
    for name, row in results.items():
        print(f"{name:<12} " + " ".join(f"{row[k]:>9.4f}" for _, k in EVAL_COLUMNS))
    print("columns: " + ", ".join(f"{h} = {k}" for h, k in EVAL_COLUMNS))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        payload = {"preset": args.preset, "predictor": args.predictor, "seeds": seeds, "steps": args.steps,
                   "policy": str(path), "results": results}
        Path(args.json).write_text(json.dumps(payload, indent=2))
    return 0
