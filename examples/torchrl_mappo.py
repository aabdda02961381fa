"""TorchRL MAPPO over the PettingZoo env: a collector, GAE and clipped-PPO updates.

``PettingZooWrapper`` groups the N nodes into one ``"node"`` group (so one
network serves them all, batched over agents) and returns the global
``state()``; the env passes ``check_env_specs``. The actor is shared and
decentralised, the critic is centralised (MAPPO), as in TorchRL's
multi-agent PPO tutorial.

    pip install "covert-uav[torchrl]"
    python examples/torchrl_mappo.py --iterations 50
    python examples/torchrl_mappo.py --tiny     # one small iteration (the test)
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass


@dataclass(frozen=True)
class Args:
    preset: str = "paper"
    predictor: str = "constant_velocity"
    iterations: int = 20  # collector batches, each followed by PPO epochs
    frames_per_batch: int = 2000  # env steps per batch
    minibatch_size: int = 400  # env steps per gradient step
    epochs: int = 4
    episode_steps: int = 800  # max_cycles
    hidden: int = 64
    lr: float = 3e-4
    seed: int = 0
    threads: int = 1  # torch CPU threads
    tiny: bool = False  # one batch of 20 env steps: checks that everything runs, learns nothing


def tiny(args: Args) -> Args:
    return dataclasses.replace(args, iterations=1, frames_per_batch=20, minibatch_size=10, epochs=1, episode_steps=8,
                               hidden=16)


def make_env(args: Args):
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    import covert_env

    return PettingZooWrapper(
        covert_env.parallel_env(preset=args.preset, predictor=args.predictor, max_cycles=args.episode_steps),
        return_state=True,
        seed=args.seed,
    )


def main(args: Args) -> dict[str, float]:
    import torch
    from tensordict.nn import TensorDictModule
    from tensordict.nn.distributions import NormalParamExtractor
    from torch import nn
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
    from torchrl.envs.utils import check_env_specs
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    if args.tiny:
        args = tiny(args)
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    env = make_env(args)
    check_env_specs(env, seed=args.seed)
    group = "node"
    n_agents = len(env.group_map[group])
    obs_size = env.observation_spec[group, "observation"].shape[-1]
    act_spec = env.full_action_spec[group, "action"]

    actor_net = nn.Sequential(
        MultiAgentMLP(obs_size, 2 * act_spec.shape[-1], n_agents=n_agents, centralised=False, share_params=True,
                      depth=2, num_cells=args.hidden, activation_class=nn.Tanh),
        NormalParamExtractor(),
    )
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=[(group, "observation")], out_keys=[(group, "loc"), (group, "scale")]),
        spec=act_spec, in_keys=[(group, "loc"), (group, "scale")], out_keys=[(group, "action")],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": act_spec.space.low, "high": act_spec.space.high},
        return_log_prob=True,
    )
    critic = TensorDictModule(  # centralised: every node's value sees all observations (MAPPO)
        MultiAgentMLP(obs_size, 1, n_agents=n_agents, centralised=True, share_params=True,
                      depth=2, num_cells=args.hidden, activation_class=nn.Tanh),
        in_keys=[(group, "observation")], out_keys=[(group, "state_value")],
    )
    collector = Collector(env, actor, frames_per_batch=args.frames_per_batch,
                          total_frames=args.frames_per_batch * args.iterations)
    buffer = ReplayBuffer(storage=LazyTensorStorage(args.frames_per_batch), sampler=SamplerWithoutReplacement(),
                          batch_size=args.minibatch_size)
    loss = ClipPPOLoss(actor_network=actor, critic_network=critic, normalize_advantage=False)
    loss.set_keys(reward=(group, "reward"), action=(group, "action"), value=(group, "state_value"),
                  done=(group, "done"), terminated=(group, "terminated"), sample_log_prob=(group, "action_log_prob"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    optimiser = torch.optim.Adam(loss.parameters(), args.lr)

    for i, batch in enumerate(collector):
        with torch.no_grad():
            loss.value_estimator(batch, params=loss.critic_network_params, target_params=loss.target_critic_network_params)
        buffer.extend(batch.reshape(-1))
        for _ in range(args.epochs):
            for _ in range(args.frames_per_batch // args.minibatch_size):
                losses = loss(buffer.sample())
                total = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
                optimiser.zero_grad()
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                optimiser.step()
        collector.update_policy_weights_()
        mean_reward = batch.get(("next", group, "reward")).mean().item()
        print(f"iteration {i + 1}: {args.frames_per_batch} env steps, mean reward per node-step {mean_reward:.3f}, "
              f"loss {total.item():.3f}")
    collector.shutdown()
    return {"iterations": args.iterations, "mean_reward": mean_reward, "loss": total.item()}


def parse_args() -> Args:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for field in dataclasses.fields(Args):
        if field.type == "bool":
            parser.add_argument(f"--{field.name.replace('_', '-')}", action="store_true")
        else:
            parser.add_argument(f"--{field.name.replace('_', '-')}", type=type(field.default), default=field.default)
    return Args(**vars(parser.parse_args()))


if __name__ == "__main__":
    main(parse_args())
