"""Ray RLlib as the training engine beyond one machine (``covert-uav train-rl --engine rllib``).

RLlib's PPO trains one policy shared by every node on the PettingZoo env
(:class:`NodeEnv`), so what it learns is a decentralised policy and runs as a
controller through :class:`baselines.rllib_policy.RLlibPolicy`:

* ``action="ppo"`` (``rl_power_shared``): each node's own PettingZoo
  observation in, its power (the env's native action) out, the env's reward
  split over the nodes (:func:`baselines.ppo_power.node_rewards`);
* ``action="gate"`` (``rl_gate_shared``): each node's row of
  :func:`baselines.rl_features.node_rows`, the keep-or-silence gate, the
  per-node reward of :mod:`baselines.rl_training`.

Ray runs locally by default; ``address`` joins a running cluster (``ray start
--head`` on one machine, ``ray start --address=HEAD:6379`` on the others) and
``num_env_runners`` spreads sampling over that many processes. Checkpoints:
the output folder is an RLlib checkpoint (written to a temporary folder and
renamed, so it is whole or absent) with ``covert_rl.json`` in it; ``resume``
restores the algorithm from it and trains on to the requested steps.

Needs ``pip install "covert-uav[rllib]"`` (Ray pins gymnasium 1.2.2).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
from gymnasium import spaces

from .rl_features import FEATURE_VERSION, gate_action, node_row_size, node_rows
from .rl_spec import TrainSpec

META_FILE = "covert_rl.json"
POLICY_ID = "shared"
ENV_NAME = "covert_uav_gated_nodes"


def _parallel_base():
    from pettingzoo import ParallelEnv

    return ParallelEnv


ACTIONS = ("ppo", "gate")


class NodeEnv(_parallel_base()):
    """The PettingZoo env as the shared policy sees it, with a per-node reward: the node's own
    observation and power (``action="ppo"``) or its gate row and the gate (``"gate"``)."""

    metadata = {"name": "covert_nodes_v0", "render_modes": []}

    def __init__(self, preset: str = "hard_flocking", predictor: str = "gkae", episode_steps: int = 800,
                 detection_weight: float = 1.0, seed: int = 0, action: str = "gate"):
        from covert_env import parallel_env

        self.env = parallel_env(preset=preset, predictor=predictor, max_cycles=episode_steps)
        self.config = self.env.config
        self.possible_agents = list(self.env.possible_agents)
        self.agents: list[str] = []
        self.detection_weight = detection_weight
        self.action = action
        self._obs_space = (self.env.observation_space(self.possible_agents[0]) if action == "ppo"
                           else spaces.Box(-10.0, 10.0, (node_row_size(self.config),), np.float32))
        self._act_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self._rng = np.random.default_rng(seed)

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_space

    def _rows(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if self.action == "ppo":
            return {a: np.array(obs[a]) for a in self.possible_agents}
        raw = np.stack([obs[a] for a in self.possible_agents])
        self._required = raw[:, 0].astype(float)
        rows = node_rows(raw, self.config)
        return {a: rows[i] for i, a in enumerate(self.possible_agents)}

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is None:  # RLlib resets without a seed: scenarios from this env's own generator
            seed = int(self._rng.integers(2**31))
        obs, _ = self.env.reset(seed=seed)
        self.agents = list(self.possible_agents)
        return self._rows(obs), {a: {} for a in self.agents}

    def step(self, actions: dict[str, np.ndarray]):
        u = np.array([float(np.asarray(actions[a]).reshape(-1)[0]) for a in self.possible_agents])
        act = np.clip(u, -1.0, 1.0) if self.action == "ppo" else gate_action(u, self._required)
        obs, _, term, trunc, infos = self.env.step({a: act[i : i + 1] for i, a in enumerate(self.possible_agents)})
        info = infos[self.possible_agents[0]]
        batch = {k: np.asarray(info[k])[None] for k in ("tx_power", "uav_positions", "node_positions", "out_links",
                                                        "uav_detection_probability", "detection_probability")}
        if self.action == "ppo":
            from .ppo_power import node_rewards
        else:
            from .rl_training import node_rewards
        shaped = node_rewards(self.config, batch, self.detection_weight)[0]
        rewards = {a: float(shaped[i]) for i, a in enumerate(self.possible_agents)}
        stats = {"detected": float(info["detected"]), "link_satisfaction": float(info["link_satisfaction"])}
        if any(trunc.values()):
            self.agents = []
        return self._rows(obs), rewards, term, trunc, {a: dict(stats) for a in self.possible_agents}


def _make_env(env_config: dict[str, Any]):
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    seed = int(env_config.get("seed", 0)) * 1000 + int(getattr(env_config, "worker_index", 0)) * 100 \
        + int(getattr(env_config, "vector_index", 0))
    return ParallelPettingZooEnv(NodeEnv(
        preset=env_config["preset"], predictor=env_config["predictor"], episode_steps=env_config["episode_steps"],
        detection_weight=env_config["detection_weight"], seed=seed, action=env_config.get("action", "gate")))


def algorithm_config(spec: TrainSpec, num_env_runners: int, threads: int = 1, action: str = "gate") -> Any:
    """RLlib PPOConfig for ``spec``: one shared policy, gamma 0, the SB3 recipe's sizes."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.tune.registry import register_env

    register_env(ENV_NAME, _make_env)
    fragment = spec.n_steps
    batch = fragment * num_env_runners  # env steps per iteration (N agent steps each)
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config={"preset": spec.preset, "predictor": spec.predictor,
                                            "episode_steps": spec.episode_steps,
                                            "detection_weight": spec.detection_weight, "seed": spec.seed,
                                            "action": action})
        .framework("torch", torch_compile_learner=False)
        .env_runners(num_env_runners=num_env_runners, num_envs_per_env_runner=1, rollout_fragment_length=fragment,
                     num_cpus_per_env_runner=1)
        .learners(num_learners=0)
        .multi_agent(policies={POLICY_ID}, policy_mapping_fn=lambda agent_id, *args, **kwargs: POLICY_ID)
        .training(gamma=0.0, lambda_=1.0, lr=spec.learning_rate, train_batch_size_per_learner=batch,
                  minibatch_size=min(spec.batch_size, batch), num_epochs=spec.n_epochs, entropy_coeff=0.0, clip_param=0.2)
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=list(spec.net_arch), fcnet_activation="tanh"))
        .debugging(seed=spec.seed)
    )


def _atomic_save(algo: Any, out: Path, meta: dict[str, Any]) -> None:
    tmp = out.with_name(out.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    algo.save_to_path(str(tmp.resolve()))
    (tmp / META_FILE).write_text(json.dumps(meta, indent=2, sort_keys=True))
    old = out.with_name(out.name + ".old")
    if out.exists():
        out.rename(old)
    tmp.rename(out)
    if old.exists():
        shutil.rmtree(old)


def _env_steps(result: dict[str, Any]) -> int:
    runners = result.get("env_runners", {})
    for key in ("num_env_steps_sampled_lifetime", "num_env_steps_sampled"):
        if key in runners:
            return int(runners[key])
    return int(result.get("num_env_steps_sampled_lifetime", 0))


def train_rllib(spec: TrainSpec, out: str | Path, *, resume: bool = False, address: str | None = None,
                num_env_runners: int = 1, threads: int = 1, max_iterations: int | None = None,
                action: str = "gate", note: Callable[[str], None] = print) -> dict[str, Any]:
    """Train with RLlib until ``spec.env_steps`` (or ``max_iterations``); returns steps, wall time, rate
    and (env steps, seconds) of each iteration (checkpoint writing excluded)."""
    try:
        import ray
    except ImportError as err:
        raise ImportError('--engine rllib needs Ray RLlib: pip install "covert-uav[rllib]"') from err
    if spec.kind != "shared":
        raise ValueError(f"--engine rllib trains the shared per-node policy (--kind shared), got kind={spec.kind!r}")
    if action not in ACTIONS:
        raise ValueError(f"action must be one of {list(ACTIONS)}, got {action!r}")
    if not (isinstance(num_env_runners, int) and num_env_runners >= 1):
        raise ValueError(f"num_env_runners must be an integer >= 1, got {num_env_runners!r}")
    import torch

    torch.set_num_threads(threads)
    out = Path(out)
    # Ray's raylet gives itself 10 s to register by default; on a loaded 2-core machine that fails
    # ("The current node timed out during startup"). A longer wait unless the user set one.
    os.environ.setdefault("RAY_raylet_start_wait_time_s", "180")
    ray.init(address=address, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False,
             **({} if address else {"num_cpus": max(num_env_runners + 1, 2)}))
    try:
        config = algorithm_config(spec, num_env_runners, threads, action)
        algo = config.build_algo()
        from covert_env.config import make_config

        from .power_net import POWER_FEATURE_VERSION
        from .predictor_record import PREDICTOR_DIGEST_KEY, predictor_digest

        meta = {"algorithm": "PPO", "engine": "rllib", "kind": "shared", "action": action,
                "controller": "rl_power_shared" if action == "ppo" else "rl_gate_shared",
                "feature_version": POWER_FEATURE_VERSION if action == "ppo" else FEATURE_VERSION,
                "preset": spec.preset, "predictor": spec.predictor,
                PREDICTOR_DIGEST_KEY: predictor_digest(spec.predictor, make_config(spec.preset)),
                "num_nodes": _num_nodes(spec), "num_uavs": _num_uavs(spec),
                "seed": spec.seed, "policy_id": POLICY_ID, "ray": ray.__version__}
        done = 0
        if resume and (out / META_FILE).is_file():
            algo.restore_from_path(str(out.resolve()))
            done = json.loads((out / META_FILE).read_text()).get("env_steps", 0)
            note(f"train-rl: resuming from {out} at {done} env steps")
        elif resume:
            note(f"train-rl: no checkpoint at {out}; starting from scratch")
        # RLlib's lifetime step counter is restored with the checkpoint, so it counts from ``done``
        t0, start, it, sampled, per_iteration = time.time(), done, 0, done, []
        while done < spec.env_steps and (max_iterations is None or it < max_iterations):
            t_it = time.time()
            result = algo.train()
            it += 1
            per_iteration.append((_env_steps(result) - sampled, time.time() - t_it))
            sampled = done = _env_steps(result)
            _atomic_save(algo, out, {**meta, "env_steps": done})
        wall = time.time() - t0
        algo.stop()
    finally:
        ray.shutdown()
    return {"env_steps": done, "wall_s": wall, "iterations": it, "per_iteration": per_iteration,
            "env_steps_per_s": (done - start) / wall if wall > 0 else 0.0}


def _num_nodes(spec: TrainSpec) -> int:
    from covert_env.config import make_config

    return make_config(spec.preset).ground.num_nodes


def _num_uavs(spec: TrainSpec) -> int:
    from covert_env.config import make_config

    return make_config(spec.preset).uav.num_uavs
