"""``covert-uav train-rl``: PPO for the central unit (the training is :mod:`covert_uav.rl_training`).

A multi-agent run (``--multi-agent``) with ``--timesteps 1200000 --n-envs 2
--n-steps 128 --batch-size 800`` learns but less well than the central policy
(see the README); it is not shipped.
"""

from __future__ import annotations

import argparse
from typing import Any

from .rl_training import DEFAULT_OUT, LOG_STD_INIT, PPO_DEFAULTS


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
    p.add_argument("--timesteps", type=int, default=200_000, help="total environment steps")
    p.add_argument("--seed", type=int, default=0, help="seed of numpy, torch and the environments")
    p.add_argument("--preset", default="paper", help="scenario preset")
    p.add_argument("--predictor", default="constant_velocity",
                   help="the env's UAV forecaster: 'oracle' or a predictor name")
    p.add_argument("--num-nodes", type=int, default=None, help="number of ground nodes N; None: the preset's")
    p.add_argument("--n-envs", type=int, default=8, help="parallel environments in one process")
    p.add_argument("--n-steps", type=int, default=PPO_DEFAULTS["n_steps"], help="steps per env per rollout")
    p.add_argument("--batch-size", type=int, default=PPO_DEFAULTS["batch_size"], help="minibatch size")
    p.add_argument("--learning-rate", type=float, default=PPO_DEFAULTS["learning_rate"], help="Adam step size")
    p.add_argument("--log-std-init", type=float, default=LOG_STD_INIT, help="initial log std of the Gaussian policy")
    p.add_argument("--residual-scale", type=float, default=0.5,
                   help="action units of correction to the closed form at |u| = 1; 0 for absolute actions")
    p.add_argument("--out", default=DEFAULT_OUT, help="final model .zip")
    p.add_argument("--log-dir", default=None, help="TensorBoard log folder; None: <out>_tb/; 'none': no logs")
    p.add_argument("--checkpoint-every", type=int, default=50_000, help="steps between checkpoints")
    p.add_argument("--resume", action="store_true", help="continue from the latest checkpoint in <out>_checkpoints/")
    p.add_argument("--multi-agent", action="store_true",
                   help="parameter-shared PPO over the PettingZoo env (one policy for every node)")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import sys

    from .rl_training import PPOTraining, train

    opts = PPOTraining(**{k: v for k, v in vars(args).items() if k not in ("func", "command", "no_progress")},
                       progress=not args.no_progress)
    model, out, seconds = train(opts, note=lambda line: print(line, file=sys.stderr))
    print(f"train-rl: {model.num_timesteps} steps in {seconds:.0f} s; wrote {out}")
    return 0
