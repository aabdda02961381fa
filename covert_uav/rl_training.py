"""PPO (Stable-Baselines3) for the central unit: the training behind ``covert-uav train-rl``.

:func:`train` trains PPO on ``CovertComm-v0`` (built with ``make_vec_env``,
seen through :class:`baselines.rl_policy.RLEnvWrapper`), with TensorBoard
logs, atomic periodic checkpoints and resume. ``multi_agent=True`` trains one
parameter-shared policy for all nodes over the PettingZoo env through
SuperSuit instead (not usable by ``RLPolicy``; evaluate it with
:class:`covert_uav.evaluation.SharedPolicy`).

The PPO settings are fixed here (:data:`PPO_DEFAULTS`); the reward of one step
depends only on that step's action, so the discount is 0 (a contextual bandit).
"""

from __future__ import annotations

import os
import re
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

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


def make_training_env(opts: "PPOTraining", overrides: dict[str, Any], seed: int):
    """The vectorised training env: make_vec_env (single agent) or SuperSuit (multi-agent)."""
    if opts.multi_agent:
        try:
            import supersuit as ss
        except ImportError as err:
            raise ImportError("--multi-agent needs SuperSuit: pip install 'covert-uav[multiagent]' (or pip install supersuit)") from err
        from stable_baselines3.common.vec_env import VecMonitor

        from covert_env import parallel_env

        penv = parallel_env(preset=opts.preset, predictor=opts.predictor, **overrides)
        venv = ss.pettingzoo_env_to_vec_env_v1(penv)
        venv = ss.concat_vec_envs_v1(venv, opts.n_envs, num_cpus=0, base_class="stable_baselines3")
        # SuperSuit's SB3 wrapper has no seed(): seed the inner envs once; later resets keep their generators
        venv.venv.reset(seed=seed)
        return VecMonitor(venv)
    from stable_baselines3.common.env_util import make_vec_env

    import covert_env  # noqa: F401  registers CovertComm-v0
    from baselines.rl_policy import RLEnvWrapper

    return make_vec_env(
        "CovertComm-v0",
        n_envs=opts.n_envs,
        seed=seed,
        env_kwargs={"preset": opts.preset, "predictor": opts.predictor, **overrides},
        wrapper_class=RLEnvWrapper,
        wrapper_kwargs={"residual_scale": opts.residual_scale},
    )


@dataclass(frozen=True)
class PPOTraining:
    """One PPO run: the ``train-rl`` options (see its ``--help`` for each)."""

    out: str = DEFAULT_OUT
    timesteps: int = 200_000
    seed: int = 0
    preset: str = "paper"
    predictor: Any = "constant_velocity"
    num_nodes: int | None = None
    n_envs: int = 8
    n_steps: int = PPO_DEFAULTS["n_steps"]
    batch_size: int = PPO_DEFAULTS["batch_size"]
    learning_rate: float = PPO_DEFAULTS["learning_rate"]
    log_std_init: float = LOG_STD_INIT
    residual_scale: float = 0.5
    log_dir: str | None = None  # None: <out>_tb/; "none": no TensorBoard logs
    checkpoint_every: int = 50_000
    resume: bool = False
    multi_agent: bool = False
    threads: int = 1
    progress: bool = True


def train(opts: PPOTraining, note: Callable[[str], Any] = print) -> tuple[Any, Path, float]:
    """Train (or resume) a PPO policy; write ``opts.out`` atomically. Returns the model,
    the path written and the training wall time in seconds."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed

    from baselines.rl_policy import model_metadata
    from covert_env.config import make_config
    from covert_env.validation import check_integer

    for name in ("timesteps", "n_envs", "n_steps", "batch_size", "checkpoint_every", "threads"):
        check_integer(f"--{name.replace('_', '-')}", getattr(opts, name), minimum=1)
    if not 0.0 <= opts.residual_scale <= 2.0:
        raise ValueError(f"--residual-scale must lie in [0, 2], got {opts.residual_scale!r}")
    out = Path(opts.out)
    if out.suffix != ".zip":
        raise ValueError(f"--out must name a .zip file, got {opts.out!r}")
    torch.set_num_threads(opts.threads)
    set_random_seed(opts.seed)

    overrides = {} if opts.num_nodes is None else {"num_nodes": opts.num_nodes}
    config = make_config(opts.preset, **overrides)
    log_dir = None if (opts.log_dir or "").lower() == "none" else (opts.log_dir or str(out.with_name(out.stem + "_tb")))
    ckpts = checkpoint_dir(out)
    meta = model_metadata(
        config,
        0.0 if opts.multi_agent else opts.residual_scale,
        preset=opts.preset,
        predictor=opts.predictor,
        multi_agent=bool(opts.multi_agent),
        seed=opts.seed,
    )

    start = latest_checkpoint(ckpts) if opts.resume else None
    if opts.resume and start is None:
        note(f"train-rl: no checkpoint in {ckpts}; starting from scratch")
    if start is not None:
        model = PPO.load(str(start), device="cpu", tensorboard_log=log_dir)
        saved = getattr(model, "covert_rl", {})
        for key in ("num_nodes", "num_uavs", "residual_scale", "multi_agent"):
            if saved.get(key) != meta[key]:
                raise ValueError(
                    f"checkpoint {str(start)!r} has {key}={saved.get(key)!r}, but this run asks for {key}={meta[key]!r}"
                )
        env = make_training_env(opts, overrides, opts.seed + model.num_timesteps)
        model.set_env(env)
        note(f"train-rl: resuming from {start} at {model.num_timesteps} steps")
    else:
        env = make_training_env(opts, overrides, opts.seed)
        model = PPO(
            "MlpPolicy",
            env,
            **{**PPO_DEFAULTS, "n_steps": opts.n_steps, "batch_size": opts.batch_size, "learning_rate": opts.learning_rate},
            policy_kwargs={"net_arch": NET_ARCH, "log_std_init": opts.log_std_init},
            tensorboard_log=log_dir,
            seed=None if opts.multi_agent else opts.seed,  # multi-agent: seeded above (SuperSuit has no seed())
            device="cpu",
            verbose=0,
        )
    model.covert_rl = meta

    remaining = opts.timesteps - model.num_timesteps
    t0 = time.time()
    if remaining > 0:
        model.learn(
            total_timesteps=remaining,
            callback=make_checkpoint_callback(ckpts, opts.checkpoint_every),
            progress_bar=opts.progress,
            reset_num_timesteps=start is None,
            tb_log_name="ppo",
        )
    env.close()
    atomic_save(model, out)
    return model, out, time.time() - t0
