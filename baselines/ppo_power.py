"""PPO on the native action, on the batched core (``covert-uav train-rl --algo ppo``), one file.

CleanRL's ``ppo_continuous_action.py`` reorganised for this env: B central
units in the native vector env (``gymnasium.make_vec("covert_env:CovertComm-v0",
num_envs=B)``, B in the hundreds), one network shared over the N node rows of
each (:mod:`baselines.power_net`), so one rollout of T steps is T x B x N
samples of a per-node Gaussian policy on the env's own action (each node's
power on the log scale, clipped to [-1, 1] by the env).

* ``kind="central"`` (``rl_power``): rows from the central unit's observation;
  the actor pools over the nodes.
* ``kind="shared"`` (``rl_power_shared``): each node's own PettingZoo row
  (:class:`covert_env.observation.NodeObserver` on the vector env's core, the
  very rows the parallel env gives); the actor sees its row only, the critic
  pools (centralised training, decentralised execution).

Reward, per node, from the env's reward terms: ``r_n = satisfaction_reward *
1[n has C out-links] - c_n - w_P * power_penalty * P_n / Pmax``, with the network's
detection cost ``D = w * N * detection_penalty * p`` (p the network's
detection probability, w = ``detection_weight``) charged as
``c_n = D * ((1 - b) + b * N * blame_n)``, b = ``blame_share``:

* the part ``(1 - b) D`` is exact credit: a node's power changes its own
  links and power and the network's detection, nothing else, so with b = 0
  and w = 1 the gradient of r_n in node n's action is that of N x the env's
  reward. But under a threshold detector p is flat (1) far above the
  threshold, so that part gives no signal there;
* the part ``b N blame_n D`` splits the same amount in proportion to node n's
  part of the power received at the detecting UAVs (weighted by their
  detection probabilities; sum_n blame_n = 1): a node that adds more of what
  a warden hears pays more, and lowering its power lowers its charge even
  where p stays 1 (the loudest first, as the covertness-first MILP silences).

The totals are the same for every b (sum_n c_n = N D). The blame uses the
true UAV positions: a training signal only, never an input of the policy.

``w_P`` = ``power_weight`` weights the env's power term. Above tau_n(C) more
power buys nothing, and the env's own power penalty (0.1 x P / Pmax, 0.001
for a node at 1 mW) is the only force that pulls a policy's mean back
towards tau_n(C) where no warden is near; with w_P = 1 the mean drifts up
there (nothing resists it) until the extra power is detected near a UAV.

Discount: with the default observation (no warden feedback) the powers change
no later observation or reward, so every step is a contextual bandit and
``gamma = 0`` loses nothing; ``gamma`` and GAE are there for other uses.

Reproducible and resumable: the scenarios of episode e are seeded from
(seed, e) only; at every ``checkpoint_every``-th episode boundary the weights,
Adam's state, torch's generator and the log rows are written atomically, so a
resumed run gives bit-identical weights to an uninterrupted one (same torch
threads). Every ``eval_every`` episodes the deterministic policy (the mean)
runs on fixed held-out seeds: the learning curve.

``workers`` > 1 (``--workers``): data-parallel in that many processes, each
stepping ``num_envs / workers`` of the sub-envs, gradients averaged after
every backward pass (:mod:`baselines.ppo_power_parallel`); deterministic and
resumable for a given ``workers``, but not the one-process run's weights.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from covert_env.config import make_config
from covert_env.validation import check_choice, check_integer, check_positive, check_real

from .power_net import KINDS, POWER_FEATURE_VERSION, central_rows, make_net, row_size
from .power_reward import detection_blame, node_rewards
from .ppo_power_io import (LOG_COLUMNS, check_resumable, checkpoint_dir, latest_checkpoint, save_checkpoint,
                           spec_dict, write_log)
SELECT = ("last", "best_eval")
#: held-out evaluation seeds start here (the benchmark's seeds are small integers, training's are huge)
EVAL_SEED = 7_000_000


@dataclass(frozen=True)
class PowerSpec:
    """One training run; steps count env steps (all N nodes act in one)."""

    preset: str = "hard_flocking"
    predictor: str = "gkae"
    kind: str = "central"
    env_steps: int = 8_000_000
    seed: int = 0
    num_envs: int = 128  # B
    rollout_steps: int = 16  # T
    episode_steps: int = 160  # two sensing windows: more layouts per env step
    epochs: int = 1
    minibatches: int = 16
    learning_rate: float = 1e-3
    learning_rate_final: float | None = None  # None: constant; else linear to this over std_decay_steps
    gamma: float = 0.0
    gae_lambda: float = 0.95
    clip_coef: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    hidden: int = 64
    log_std_init: float = -2.5
    log_std_final: float | None = -4.0  # None: the log std is learned; else fixed, linear from init to this
    std_decay_steps: int = 6_000_000  # env steps over which a fixed log std (and the learning rate) decays
    detection_weight: float = 1.0
    blame_share: float = 0.2  # how much of the detection charge follows each node's blame (node_rewards)
    power_weight: float = 10.0  # weight of the env's power term: the only pull on power above tau_n(C)
    eval_every: int = 10  # episodes between evaluations
    eval_envs: int = 32
    eval_steps: int = 400
    checkpoint_every: int = 5  # episodes between checkpoints
    init_from: str = ""  # a power policy file (same kind and rows) whose weights start the run; "": fresh
    select: str = "last"  # the weights written: "last", or "best_eval" (highest held-out eval_reward)
    workers: int = 1  # processes, each stepping num_envs / workers sub-envs (baselines.ppo_power_parallel)

    def validate(self) -> "PowerSpec":
        check_choice("kind", self.kind, KINDS)
        check_choice("select", self.select, SELECT)
        check_real("blame_share", self.blame_share, minimum=0.0, maximum=1.0)
        check_real("power_weight", self.power_weight, minimum=0.0)
        for name in ("env_steps", "num_envs", "rollout_steps", "episode_steps", "epochs", "minibatches", "hidden",
                     "eval_every", "eval_envs", "eval_steps", "checkpoint_every", "workers"):
            check_integer(name, getattr(self, name), minimum=1)
        check_integer("seed", self.seed, minimum=0)
        for name in ("learning_rate", "clip_coef", "max_grad_norm", "detection_weight"):
            check_positive(name, getattr(self, name))
        if self.learning_rate_final is not None:
            check_positive("learning_rate_final", self.learning_rate_final)
        check_real("gamma", self.gamma, minimum=0.0, maximum=1.0)
        check_real("gae_lambda", self.gae_lambda, minimum=0.0, maximum=1.0)
        check_real("log_std_init", self.log_std_init, minimum=-10.0, maximum=2.0)
        if self.log_std_final is not None:
            check_real("log_std_final", self.log_std_final, minimum=-10.0, maximum=2.0)
        check_integer("std_decay_steps", self.std_decay_steps, minimum=1)
        for name in ("ent_coef", "vf_coef"):
            check_real(name, getattr(self, name), minimum=0.0)
        if self.episode_steps % self.rollout_steps:
            raise ValueError(f"episode_steps={self.episode_steps} must be a multiple of rollout_steps="
                             f"{self.rollout_steps}: rollouts and checkpoints align with episodes")
        for name in ("num_envs", "eval_envs"):
            if getattr(self, name) % self.workers:
                raise ValueError(f"{name}={getattr(self, name)} must be a multiple of workers={self.workers}: "
                                 f"each worker steps the same number of sub-envs")
        if self.num_envs // self.workers * self.rollout_steps < self.minibatches:
            raise ValueError(f"minibatches={self.minibatches} exceeds the rollout's num_envs / workers x rollout_steps="
                             f"{self.num_envs // self.workers * self.rollout_steps} env steps")
        make_config(self.preset)  # names the preset if unknown
        return self

    @property
    def episode_env_steps(self) -> int:
        return self.episode_steps * self.num_envs


# ------------------------------------------------------------------ environments

class Rows:
    """A native vector env of ``num_envs`` and the node rows (B, N, F) its policy sees."""

    def __init__(self, spec: PowerSpec, num_envs: int):
        import gymnasium as gym

        from covert_env.observation import NodeObserver

        self.venv = gym.make_vec("covert_env:CovertComm-v0", num_envs=num_envs, preset=spec.preset,
                                 predictor=spec.predictor, max_episode_steps=None, autoreset_mode="disabled")
        self.config = self.venv.unwrapped.config
        self.kind = spec.kind
        self._nodes = NodeObserver(self.config) if spec.kind == "shared" else None

    def _rows(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        if self._nodes is not None:
            return self._nodes.observe(self.venv.unwrapped.sim)
        return central_rows(obs, self.config)

    def reset(self, seeds: list[int]) -> np.ndarray:
        obs, _ = self.venv.reset(seed=seeds)
        return self._rows(obs)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        obs, reward, _, _, info = self.venv.step(actions)
        return self._rows(obs), np.asarray(reward, dtype=float), info


def episode_seeds(spec: PowerSpec, episode: int) -> list[int]:
    base = 1_000_000_007 * (spec.seed + 1)
    return [base + episode * spec.num_envs + k for k in range(spec.num_envs)]


def evaluate(net: Any, spec: PowerSpec, env: Rows | None = None, first: int = 0) -> dict[str, float]:
    """The deterministic policy (the mean) on ``eval_envs`` held-out seeds for ``eval_steps``
    (given ``env``, on its sub-envs: the held-out seeds from the ``first``-th on)."""
    import torch

    env = env or Rows(spec, spec.eval_envs)
    rows = env.reset([EVAL_SEED + first + k for k in range(env.venv.num_envs)])
    det = sat = rew = power = 0.0
    with torch.no_grad():
        for _ in range(spec.eval_steps):
            a = torch.clamp(net.act_mean(torch.from_numpy(rows)), -1.0, 1.0).numpy()
            rows, reward, info = env.step(a)
            det += float(np.mean(info["detected"]))
            sat += float(np.mean(info["link_satisfaction"]))
            rew += float(np.mean(reward))
            power += float(np.mean(info["tx_power"]))
    n = spec.eval_steps
    return {"eval_reward": rew / n, "eval_detection_rate": det / n, "eval_link_satisfaction": sat / n,
            "eval_mean_power_mw": 1e3 * power / n}


# ------------------------------------------------------------------------ train

def _update(net: Any, opt: Any, spec: PowerSpec, buf: dict[str, Any], comm: Any) -> dict[str, float]:
    """PPO epochs over the rollout; minibatches of env steps (all N nodes of each); with several
    workers each takes its minibatch from its own rollout and the gradients are averaged."""
    import torch

    rows = buf["rows"].reshape(-1, *buf["rows"].shape[2:])  # (T*B, N, F)
    actions, logp_old = buf["actions"].reshape(-1, rows.shape[1]), buf["logp"].reshape(-1, rows.shape[1])
    adv_all, ret_all = buf["advantages"].reshape(-1, rows.shape[1]), buf["returns"].reshape(-1, rows.shape[1])
    n = rows.shape[0]
    size = n // spec.minibatches
    params = [p for p in net.parameters() if p.requires_grad]
    kls = []
    for _ in range(spec.epochs):
        order = torch.randperm(n)
        for k in range(spec.minibatches):
            idx = order[k * size:(k + 1) * size]
            mean, value = net(rows[idx])
            std = torch.exp(net.log_std)
            logp = -0.5 * ((actions[idx] - mean) / std) ** 2 - net.log_std - 0.5 * np.log(2 * np.pi)
            ratio_log = logp - logp_old[idx]
            ratio = ratio_log.exp()
            adv = adv_all[idx]
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            pg = torch.max(-adv * ratio, -adv * torch.clamp(ratio, 1 - spec.clip_coef, 1 + spec.clip_coef)).mean()
            v_loss = 0.5 * ((value - ret_all[idx]) ** 2).mean()
            entropy = net.log_std + 0.5 * np.log(2 * np.pi * np.e)
            loss = pg + spec.vf_coef * v_loss - spec.ent_coef * entropy
            opt.zero_grad()
            loss.backward()
            comm.average_grads(params)
            torch.nn.utils.clip_grad_norm_(params, spec.max_grad_norm, foreach=True)
            opt.step()
            with torch.no_grad():
                kls.append(float(((ratio - 1) - ratio_log).mean()))
    return {"approx_kl": float(np.mean(kls)), "action_std": float(torch.exp(net.log_std.detach()))}


def _advantages(spec: PowerSpec, rewards: Any, values: Any, last_value: Any) -> tuple[Any, Any]:
    """GAE over the rollout (T, B, N); rollouts never cross an episode end except at their
    last step (a time limit: bootstrapped from the value of the final observation)."""
    import torch

    if spec.gamma == 0.0:
        return rewards - values, rewards
    adv = torch.zeros_like(rewards)
    gae = torch.zeros_like(rewards[0])
    for t in reversed(range(rewards.shape[0])):
        nxt = last_value if t == rewards.shape[0] - 1 else values[t + 1]
        delta = rewards[t] + spec.gamma * nxt - values[t]
        gae = delta + spec.gamma * spec.gae_lambda * gae
        adv[t] = gae
    return adv, adv + values


def train(spec: PowerSpec, out: str | Path, *, resume: bool = False, log_path: str | Path | None = None,
          command: str = "", threads: int = 1, progress: Callable[[int], None] | None = None,
          note: Callable[[str], None] = print) -> dict[str, Any]:
    """Train ``spec``; write the policy file ``out`` (:mod:`baselines.rl_power`), the log CSV and
    checkpoints in ``<out>_checkpoints/``. Returns the log rows and the totals. ``spec.workers`` > 1:
    in that many processes (:mod:`baselines.ppo_power_parallel`), ``threads`` torch threads each."""
    import torch

    from .ppo_power_parallel import Solo, train_parallel

    spec.validate()
    if spec.workers > 1:
        return train_parallel(spec, out, resume=resume, log_path=log_path, command=command, threads=threads,
                              progress=progress, note=note)
    torch.set_num_threads(threads)
    return train_rank(spec, out, Solo(), resume=resume, log_path=log_path, command=command, progress=progress,
                      note=note)


def train_rank(spec: PowerSpec, out: str | Path, comm: Any, *, resume: bool = False,
               log_path: str | Path | None = None, command: str = "",
               progress: Callable[[int], None] | None = None, note: Callable[[str], None] = print) -> dict[str, Any]:
    """Worker ``comm.rank`` of ``comm.world`` (:mod:`baselines.ppo_power_parallel`; one process: ``Solo``):
    its share of the sub-envs and of the held-out evaluation; worker 0 writes the files."""
    import torch

    from .ppo_power_parallel import rank_seed
    from .rl_power import policy_metadata, save_power_policy

    out, W, rank = Path(out), comm.world, comm.rank
    lead = rank == 0
    ckpts = checkpoint_dir(out)
    log_path = Path(log_path) if log_path else out.with_suffix(".csv")
    T, B = spec.rollout_steps, spec.num_envs // W
    env = Rows(spec, B)
    eval_env = Rows(spec, spec.eval_envs // W)
    config, N = env.config, env.config.ground.num_nodes
    F = row_size(config, spec.kind)
    torch.manual_seed(spec.seed)
    net = make_net(F, spec.kind, spec.hidden, spec.log_std_init)
    if spec.init_from:
        from .rl_power import load_power_policy, start_record

        start_net, start_meta = load_power_policy(spec.init_from, spec.kind)
        start_info = start_record(spec.init_from, start_meta)
        if dict(start_net.named_parameters()).keys() != dict(net.named_parameters()).keys() or any(
                a.shape != b.shape for a, b in zip(start_net.parameters(), net.parameters())):
            raise ValueError(f"init_from={spec.init_from!r} holds a network of another size than hidden={spec.hidden}, "
                             f"{F} columns")
        net.load_state_dict(start_net.state_dict())
    if spec.log_std_final is not None:
        net.log_std.requires_grad_(False)
    params = [p for p in net.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=spec.learning_rate, eps=1e-5, fused=True)
    if W > 1:  # the same weights in every worker; its own noise and minibatch order
        torch.manual_seed(rank_seed(spec.seed, W, rank))
    episode, log, wall_before, cpu_before = 0, [], 0.0, 0.0
    best: dict[str, Any] | None = None  # the best held-out evaluation so far (select="best_eval")
    start = latest_checkpoint(ckpts) if resume else None
    if resume and start is None and lead:
        note(f"train-rl: no checkpoint in {ckpts}; starting from scratch")
    if start is not None:
        state = torch.load(start, weights_only=False)
        check_resumable(start, state, spec)
        net.load_state_dict(state["net"])
        opt.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["torch_rngs"][rank] if W > 1 else state["torch_rng"])
        episode, log, wall_before, cpu_before = state["episode"], state["log"], state["wall_s"], state["cpu_s"]
        best = state.get("best")
        if lead:
            note(f"train-rl: resuming from {start} at {episode * spec.episode_env_steps} env steps")
    t0, c0 = time.time(), time.process_time()
    timers = np.zeros(3)  # env (rows and reward included), policy, update seconds since the last log row
    totals = np.zeros(3)
    seeds_from = rank * B  # sub-env i has the seed it has in one process, whichever worker runs it
    while episode * spec.episode_env_steps < spec.env_steps:
        rows_np = env.reset(episode_seeds(spec, episode)[seeds_from:seeds_from + B])
        stats = np.zeros(4)  # steps, reward, detected, satisfaction
        upd: dict[str, float] = {}
        for r in range(spec.episode_steps // T):
            comm.heartbeat()
            done = min(1.0, (episode * spec.episode_env_steps + r * T * spec.num_envs) / spec.std_decay_steps)
            if spec.log_std_final is not None:
                net.log_std.fill_(spec.log_std_init + (spec.log_std_final - spec.log_std_init) * done)
            if spec.learning_rate_final is not None:
                for group in opt.param_groups:
                    group["lr"] = spec.learning_rate + (spec.learning_rate_final - spec.learning_rate) * done
            buf = {k: torch.empty((T, B, N)) for k in ("actions", "logp", "values", "rewards")}
            buf["rows"] = torch.empty((T, B, N, F))
            for t in range(T):
                tic = time.process_time()
                x = torch.from_numpy(rows_np)
                with torch.inference_mode():
                    mean, value = net(x)
                    std = torch.exp(net.log_std)
                    noise = torch.randn_like(mean)
                    action = mean + std * noise
                buf["rows"][t], buf["actions"][t], buf["values"][t] = x, action, value
                buf["logp"][t] = -0.5 * noise ** 2 - net.log_std.detach() - 0.5 * np.log(2 * np.pi)
                tac = time.process_time()
                rows_np, reward, info = env.step(np.clip(action.numpy(), -1.0, 1.0))
                r_nodes = node_rewards(config, info, spec.detection_weight, spec.blame_share, spec.power_weight)
                buf["rewards"][t] = torch.from_numpy(r_nodes).float()
                stats += [1, reward.mean(), np.mean(info["detected"]), np.mean(info["link_satisfaction"])]
                timers += [time.process_time() - tac, tac - tic, 0.0]
            tic = time.process_time()
            with torch.no_grad():
                last_value = net(torch.from_numpy(rows_np))[1] if spec.gamma > 0 else None
            buf["advantages"], buf["returns"] = _advantages(spec, buf["rewards"], buf["values"], last_value)
            upd = _update(net, opt, spec, buf, comm)
            timers[2] += time.process_time() - tic
            if progress is not None and lead:
                progress(episode * spec.episode_env_steps + int(stats[0]) * spec.num_envs)
        episode += 1
        stats = comm.total(stats)  # every worker's steps (each counts its own), rewards, ...
        upd["approx_kl"] = float(comm.total(np.array([upd["approx_kl"]]))[0]) / W
        row = {"env_steps": episode * spec.episode_env_steps, "episode": episode,
               "train_reward": stats[1] / stats[0], "train_detection_rate": stats[2] / stats[0],
               "train_link_satisfaction": stats[3] / stats[0], **upd}
        if episode % spec.eval_every == 0 or episode * spec.episode_env_steps >= spec.env_steps:
            ev = evaluate(net, spec, eval_env, first=rank * (spec.eval_envs // W))
            if W > 1:  # every worker's mean over its equal share of the held-out scenarios
                ev = dict(zip(ev, (float(v) / W for v in comm.total(np.array(list(ev.values()))))))
            row.update(ev)
            if spec.select == "best_eval" and (best is None or row["eval_reward"] > best["eval_reward"]):
                best = {"episode": episode, "env_steps": row["env_steps"], "net": copy.deepcopy(net.state_dict()),
                        **{k: v for k, v in row.items() if k.startswith("eval_")}}
        timers = comm.total(timers)  # CPU seconds of all workers
        cpu_all = float(comm.total(np.array([time.process_time() - c0]))[0])
        row.update(env_s=timers[0], policy_s=timers[1], update_s=timers[2],
                   wall_s=wall_before + time.time() - t0, cpu_s=cpu_before + cpu_all)
        totals += timers
        timers = np.zeros(3)
        log.append({k: (round(v, 6) if isinstance(v, float) else v) for k, v in row.items()})
        if lead:
            write_log(log_path, log)
            note(f"train-rl: episode {episode}, {row['env_steps']} env steps, eval detected "
                 f"{row.get('eval_detection_rate', float('nan')):.4f}, links "
                 f"{row.get('eval_link_satisfaction', float('nan')):.4f}, {row['wall_s']:.0f} s")
        if episode % spec.checkpoint_every == 0:
            comm.check_same(list(net.parameters()))
            rngs = comm.gather_bytes(torch.get_rng_state().numpy().tobytes())
            if lead:
                save_checkpoint(ckpts, {"spec": spec_dict(spec), "net": net.state_dict(), "optimizer": opt.state_dict(),
                                        "torch_rng": torch.get_rng_state(), "episode": episode, "log": log,
                                        "wall_s": row["wall_s"], "cpu_s": row["cpu_s"], "best": best,
                                        **({"torch_rngs": [torch.frombuffer(bytearray(b), dtype=torch.uint8)
                                                           for b in rngs]} if W > 1 else {})})
    wall = wall_before + time.time() - t0
    cpu = cpu_before + float(comm.total(np.array([time.process_time() - c0]))[0])
    result = {"log": log, "env_steps": episode * spec.episode_env_steps, "wall_s": wall, "cpu_s": cpu,
              "env_s": totals[0], "policy_s": totals[1], "update_s": totals[2],
              "sync_s": float(comm.total(np.array([comm.wait_s]))[0]), "net": net}
    if not lead:
        return result
    write_log(log_path, log)  # the curve of this policy (a run stopped past a checkpoint left later rows)
    extra: dict[str, Any] = {}
    if spec.init_from:  # the whole chain's budget: the start's and this run's
        extra.update(start=start_info, total_env_steps=start_info["total_env_steps"] + episode * spec.episode_env_steps,
                     total_cpu_s=round(start_info["total_cpu_s"] + cpu, 1))
    if best is not None:  # the weights of the best held-out evaluation (never the benchmark's seeds)
        extra["selected"] = {k: v for k, v in best.items() if k != "net"}
        net.load_state_dict(best["net"])
    meta = policy_metadata(spec, command, env_steps=episode * spec.episode_env_steps, wall_s=round(wall, 3),
                           cpu_s=round(cpu, 3), **extra)  # ms: a tiny run's CPU time must not round to 0
    save_power_policy(out, net, meta)
    return result


__all__ = ["LOG_COLUMNS", "PowerSpec", "POWER_FEATURE_VERSION", "checkpoint_dir", "detection_blame", "evaluate",
           "latest_checkpoint", "node_rewards", "train", "train_rank"]
