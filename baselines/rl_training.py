"""Training the per-node PPO policies (Stable-Baselines3): environments, reward, resume.

Every node of every environment is one sub-environment of an SB3 ``VecEnv``
(:class:`NodeVecEnv`), so one small network with shared weights is trained
on K*N rows per step (:mod:`baselines.rl_features`). Two sources of rows:

* ``kind="central"`` (controller ``rl_gate``): the native Gymnasium vector env
  (``gymnasium.make_vec("covert_env:CovertComm-v0", num_envs=K)``), rows from
  the central unit's Dict observation;
* ``kind="shared"`` (controller ``rl_gate_shared``): K PettingZoo parallel envs,
  rows from each node's own observation (decentralised execution).

Reward (per node, shaped for credit; the env's shared reward is logged):
``r_n = 1[n has C out-links] - lambda * sum_l share_ln - mu * P_n / Pmax``,
the sum over the UAVs l that detect at this step (true positions) and
``share_ln`` node n's part of what UAV l receives; ``lambda = detection_weight
* N * detection_penalty`` (default weight 2; weight 1: summed over nodes it is N times the env's
shared reward when one UAV detects), ``mu`` the env's power penalty. The
action of a step decides only that step's reward, so the discount is 0.

Reproducible and resumable: episode e of a run uses seeds derived from
(seed, e) only, checkpoints are taken at episode boundaries and hold the
weights, the Adam state, the torch and numpy generators and the log rows, so a
resumed run gives the same weights as an uninterrupted one.
"""

from __future__ import annotations

import csv
import dataclasses
import re
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from covert_env.config import make_config

from .predictor_record import PREDICTOR_DIGEST_KEY, predictor_digest
from .rl_policy import atomic_write, save_policy
from .rl_features import FEATURE_VERSION, central_row_size, central_rows, gate_action, node_row_size, node_rows
from .rl_spec import KINDS, TrainSpec  # noqa: F401  (both part of this module's API)

LOG_COLUMNS = ("env_steps", "wall_s", "reward", "detection_rate", "link_satisfaction", "mean_power_mw", "node_reward")
_CKPT_RE = re.compile(r"^step_(\d+)\.zip$")


# ------------------------------------------------------------------------ reward

def node_rewards(config: Any, info: dict[str, np.ndarray], detection_weight: float) -> np.ndarray:
    """(K, N) shaped per-node rewards from a batch of info dicts (leading K axis)."""
    det, g, r = config.detection, config.ground, config.reward
    P = np.asarray(info["tx_power"], dtype=float)  # (K, N)
    uav = np.asarray(info["uav_positions"], dtype=float)[:, :, None, :]  # (K, L, 1, 3)
    node = np.asarray(info["node_positions"], dtype=float)[:, None, :, :]  # (K, 1, N, 3)
    d2 = np.maximum(((uav - node) ** 2).sum(axis=-1), 1e-6)
    part = P[:, None, :] * d2 ** (-det.air_path_loss_exponent / 2.0)  # (K, L, N) W
    total = part.sum(axis=-1, keepdims=True)
    if det.detector == "per_node":
        detecting = part.max(axis=-1, keepdims=True) > det.detection_threshold_w
    else:
        detecting = total > det.detection_threshold_w
    share = np.where(detecting, part / np.maximum(total, 1e-300), 0.0).sum(axis=1)  # (K, N)
    satisfied = np.asarray(info["out_links"]) >= g.required_links
    lam = detection_weight * g.num_nodes * r.detection_penalty
    return r.satisfaction_reward * satisfied - lam * share - r.power_penalty * P / g.max_power_w


# ------------------------------------------------------------------ environments

class _CentralSource:
    """K central units in the native vector env; rows from the Dict observation."""

    def __init__(self, spec: TrainSpec):
        import gymnasium as gym

        self.venv = gym.make_vec("covert_env:CovertComm-v0", num_envs=spec.n_envs, preset=spec.preset,
                                 predictor=spec.predictor)
        self.config = self.venv.unwrapped.config if hasattr(self.venv, "unwrapped") else self.venv.config
        self.row_size = central_row_size(self.config)

    def reset(self, seeds: list[int]) -> np.ndarray:
        obs, _ = self.venv.reset(seed=seeds)
        return self._rows(obs)

    def _rows(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        self.required = np.asarray(obs["required_action"], dtype=float)
        return central_rows(obs, self.config)

    def step(self, u: np.ndarray):
        obs, reward, _, _, info = self.venv.step(gate_action(u, self.required))
        return self._rows(obs), np.asarray(reward, dtype=float), info

    def close(self) -> None:
        self.venv.close()


class _ParallelSource:
    """K PettingZoo parallel envs; rows from each node's own observation."""

    def __init__(self, spec: TrainSpec):
        from covert_env import parallel_env

        self.envs = [parallel_env(preset=spec.preset, predictor=spec.predictor, max_cycles=spec.episode_steps)
                     for _ in range(spec.n_envs)]
        self.config = self.envs[0].config
        self.agents = self.envs[0].possible_agents
        self.row_size = node_row_size(self.config)

    def _rows(self, obs_dicts: list[dict[str, np.ndarray]]) -> np.ndarray:
        raw = np.stack([np.stack([o[a] for a in self.agents]) for o in obs_dicts])  # (K, N, D)
        self.required = raw[..., 0].astype(float)
        return node_rows(raw, self.config)

    def reset(self, seeds: list[int]) -> np.ndarray:
        return self._rows([env.reset(seed=s)[0] for env, s in zip(self.envs, seeds)])

    def step(self, u: np.ndarray):
        actions = gate_action(u, self.required)
        out, rewards, infos = [], [], []
        for env, a in zip(self.envs, actions):
            obs, rew, _, _, inf = env.step({name: a[i : i + 1] for i, name in enumerate(self.agents)})
            out.append(obs)
            rewards.append(rew[self.agents[0]])
            infos.append(inf[self.agents[0]])
        info = {k: np.stack([np.asarray(i[k]) for i in infos]) for k in ("tx_power", "uav_positions", "node_positions",
                                                                         "out_links", "detected", "link_satisfaction")}
        return self._rows(out), np.asarray(rewards), info

    def close(self) -> None:
        for env in self.envs:
            env.close()


class NodeVecEnv(VecEnv):
    """SB3 VecEnv with one sub-environment per (environment, node): K*N rows of
    :mod:`baselines.rl_features`, one gate output each, shaped per-node rewards.

    Episodes end together after ``spec.episode_steps``; episode e's K seeds are
    ``base + e*K + k`` with ``base`` from the run's seed, so the stream of
    scenarios is fixed by (seed, e) and a resumed run meets the same ones.
    """

    def __init__(self, spec: TrainSpec):
        self.spec = spec
        self.source = _CentralSource(spec) if spec.kind == "central" else _ParallelSource(spec)
        self.config = self.source.config
        self.K, self.N = spec.n_envs, self.config.ground.num_nodes
        obs_space = spaces.Box(-10.0, 10.0, (self.source.row_size,), np.float32)
        self.render_mode = None
        super().__init__(self.K * self.N, obs_space, spaces.Box(-1.0, 1.0, (1,), np.float32))
        self.episode = 0
        self.t = 0
        self._actions: np.ndarray | None = None
        self.stats = np.zeros(6)  # steps, env reward, detected, satisfaction, power W, node reward

    def _episode_seeds(self) -> list[int]:
        base = 1_000_000_007 * (self.spec.seed + 1)
        return [base + self.episode * self.K + k for k in range(self.K)]

    def reset(self) -> np.ndarray:
        self.t = 0
        return self.source.reset(self._episode_seeds()).reshape(self.num_envs, -1)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=float).reshape(self.K, self.N)

    def step_wait(self):
        rows, env_reward, info = self.source.step(self._actions)
        shaped = node_rewards(self.config, info, self.spec.detection_weight)
        self.stats += [self.K, env_reward.sum(), np.sum(info["detected"]), np.sum(info["link_satisfaction"]),
                       np.asarray(info["tx_power"]).mean(axis=1).sum(), shaped.mean(axis=1).sum()]
        self.t += 1
        obs = rows.reshape(self.num_envs, -1)
        done = self.t >= self.spec.episode_steps
        dones = np.full(self.num_envs, done)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if done:
            for i, info_i in enumerate(infos):
                info_i["terminal_observation"] = obs[i]
                info_i["TimeLimit.truncated"] = True
            self.episode += 1
            obs = self.reset()
        return obs, shaped.reshape(-1).astype(np.float32), dones, infos

    def pop_stats(self) -> dict[str, float]:
        n, rew, det, sat, power, node = self.stats
        self.stats = np.zeros(6)
        n = max(n, 1.0)
        return {"reward": rew / n, "detection_rate": det / n, "link_satisfaction": sat / n,
                "mean_power_mw": 1e3 * power / n, "node_reward": node / n}

    def close(self) -> None:
        self.source.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self, attr_name)] * self.num_envs

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any) -> list[Any]:
        raise NotImplementedError("NodeVecEnv has no sub-environment objects")

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False] * self.num_envs


# ----------------------------------------------------------------- checkpoints

def save_model(model: Any, path: Path, meta: dict[str, Any]) -> None:
    """The signed policy file with ``meta`` and a JSON copy beside it (:func:`baselines.rl_policy.save_policy`)."""
    save_policy(model, path, meta)


def checkpoint_dir(out: Path) -> Path:
    return out.with_name(out.stem + "_checkpoints")


def latest_checkpoint(folder: Path) -> Path | None:
    """The checkpoint (with its generator state) with the most steps in ``folder``, or None."""
    if not folder.is_dir():
        return None
    found = [(int(m.group(1)), p) for p in folder.iterdir()
             if (m := _CKPT_RE.match(p.name)) and p.with_suffix(".state.pt").is_file()]
    return max(found)[1] if found else None


def _save_checkpoint(model: Any, folder: Path, env: NodeVecEnv, meta: dict, rows: list, wall_s: float,
                     keep: int = 2) -> None:
    import torch

    path = folder / f"step_{env.episode * env.spec.episode_env_steps:09d}.zip"
    state = {"torch_rng": torch.get_rng_state(), "numpy_rng": np.random.get_state(), "episode": env.episode,
             "rows": list(rows), "wall_s": wall_s}
    atomic_write(path.with_suffix(".state.pt"), lambda f: torch.save(state, f))
    save_model(model, path, meta)
    for old in sorted(p for p in folder.iterdir() if _CKPT_RE.match(p.name))[:-keep]:  # keep the newest
        for f in (old, old.with_suffix(".json"), old.with_suffix(".state.pt")):
            f.unlink(missing_ok=True)


class _Logger(BaseCallback):
    """One CSV row per rollout (env's reward, detection rate, satisfaction); checkpoints
    at the start of a rollout on an episode boundary."""

    def __init__(self, env: NodeVecEnv, log_path: Path | None, ckpts: Path, meta: dict, rows: list,
                 wall_before: float, progress: Callable[[int], None] | None):
        super().__init__()
        self.env, self.log_path, self.ckpts, self.meta, self.rows = env, log_path, ckpts, meta, rows
        self.wall_before, self.t0, self.progress = wall_before, time.time(), progress

    def wall(self) -> float:
        return self.wall_before + time.time() - self.t0

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        env = self.env
        if env.t == 0 and env.episode > 0 and env.episode % env.spec.checkpoint_every == 0:
            _save_checkpoint(self.model, self.ckpts, env, self.meta, self.rows, self.wall())

    def _on_rollout_end(self) -> None:
        env_steps = self.model.num_timesteps // self.env.N
        self.rows.append({"env_steps": env_steps, "wall_s": round(self.wall(), 2), **self.env.pop_stats()})
        if self.log_path is not None:
            write_log(self.log_path, self.rows)
        if self.progress is not None:
            self.progress(env_steps)


def write_log(path: Path, rows: list[dict[str, float]]) -> None:
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=LOG_COLUMNS)
    w.writeheader()
    w.writerows(rows)
    data = buf.getvalue().encode()
    atomic_write(Path(path), lambda f: f.write(data))


# ------------------------------------------------------------------------ train

def train(spec: TrainSpec, out: str | Path, *, resume: bool = False, log_path: str | Path | None = None,
          command: str = "", threads: int = 1, progress: Callable[[int], None] | None = None,
          note: Callable[[str], None] = print) -> Any:
    """Train ``spec`` and write ``out`` (SB3 zip + JSON metadata); returns the model.

    Checkpoints go to ``<out>_checkpoints/``; ``resume`` continues from the
    latest one (refused when it was written for another spec)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed

    spec.validate()
    out = Path(out)
    if out.suffix != ".zip":
        raise ValueError(f"out must name a .zip file, got {str(out)!r}")
    torch.set_num_threads(threads)
    ckpts = checkpoint_dir(out)
    meta = policy_metadata(spec, command)
    start = latest_checkpoint(ckpts) if resume else None
    if resume and start is None:
        note(f"train-rl: no checkpoint in {ckpts}; starting from scratch")
    env = NodeVecEnv(spec)
    rows: list[dict[str, float]] = []
    wall_before = 0.0
    if start is not None:
        model = PPO.load(str(start), device="cpu")
        saved = getattr(model, "covert_rl", {})
        if saved.get("spec") != meta["spec"]:
            diff = {k: (saved.get("spec", {}).get(k), v) for k, v in meta["spec"].items()
                    if saved.get("spec", {}).get(k) != v and k != "env_steps"}
            if diff:
                raise ValueError(f"checkpoint {str(start)!r} was written for another run: (checkpoint, asked) {diff}")
        state = torch.load(start.with_suffix(".state.pt"), weights_only=False)
        env.episode, rows, wall_before = state["episode"], state["rows"], state["wall_s"]
        model.set_env(env)
        model.policy.log_std.requires_grad_(not spec.fixed_log_std)
        torch.set_rng_state(state["torch_rng"])
        np.random.set_state(state["numpy_rng"])
        note(f"train-rl: resuming from {start} at {model.num_timesteps // env.N} env steps")
    else:
        set_random_seed(spec.seed)
        model = PPO(
            "MlpPolicy", env, learning_rate=spec.learning_rate, n_steps=spec.n_steps, batch_size=spec.batch_size,
            n_epochs=spec.n_epochs, gamma=0.0, gae_lambda=1.0, clip_range=0.2, ent_coef=0.0,
            policy_kwargs={"net_arch": list(spec.net_arch), "log_std_init": spec.log_std_init},
            seed=spec.seed, device="cpu", verbose=0,
        )
        with torch.no_grad():
            model.policy.action_net.bias.fill_(spec.initial_bias)
        # The reward depends on u only through its sign, so a node learns "silence" only from
        # samples that cross 0; a learned std shrinks for the many nodes that should keep and
        # then no sample of a node that should be silent crosses 0 any more. Keep it fixed.
        model.policy.log_std.requires_grad_(not spec.fixed_log_std)
    total = spec.env_steps * env.N
    logger = _Logger(env, Path(log_path) if log_path else None, ckpts, meta, rows, wall_before, progress)
    if total > model.num_timesteps:
        model.learn(total_timesteps=total - model.num_timesteps, callback=logger, reset_num_timesteps=start is None)
    if env.t == 0 and env.episode > 0:
        _save_checkpoint(model, ckpts, env, meta, rows, logger.wall())
    env.close()
    meta.update(env_steps_done=model.num_timesteps // env.N, wall_s=round(logger.wall(), 1))
    save_model(model, out, meta)
    return model


def policy_metadata(spec: TrainSpec, command: str) -> dict[str, Any]:
    """What a policy file carries so that a wrong algorithm, layout or scenario is refused."""
    import stable_baselines3

    config = make_config(spec.preset)
    return {
        "algorithm": "PPO",
        "controller": "rl_gate" if spec.kind == "central" else "rl_gate_shared",
        "kind": spec.kind,
        "feature_version": FEATURE_VERSION,
        "preset": spec.preset,
        "predictor": spec.predictor,
        PREDICTOR_DIGEST_KEY: predictor_digest(spec.predictor, config),
        "scenario": config.to_dict(),
        "num_nodes": config.ground.num_nodes, "num_uavs": config.uav.num_uavs,
        "seed": spec.seed,
        "spec": {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(spec).items()},
        "command": command,
        "stable_baselines3": stable_baselines3.__version__,
    }
