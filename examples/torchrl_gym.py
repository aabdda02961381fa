"""TorchRL on the central unit: ``GymEnv`` by id, the native vector env through
``GymWrapper``, then one PPO iteration (collector, GAE, clipped-PPO updates).

``GymEnv("covert_env:CovertComm-v0")`` is how TorchRL's documentation makes
any registered Gymnasium env; ``GymWrapper`` wraps the package's own batched
env (``gymnasium.make_vec``) in ``autoreset_mode=DISABLED``, the mode TorchRL
prefers, so TorchRL resets it itself. Both pass ``check_env_specs``. The flat
observation (``flatten_observation=True``) is one ``"observation"`` tensor.

    pip install "covert-uav[torchrl]"
    python examples/torchrl_gym.py --iterations 50
    python examples/torchrl_gym.py --tiny       # one small iteration (the test)
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass

ENV_ID = "covert_env:CovertComm-v0"


@dataclass(frozen=True)
class Args:
    preset: str = "paper"
    predictor: str = "constant_velocity"
    num_envs: int = 8  # sub-envs of the native vector env
    iterations: int = 20  # collector batches, each followed by PPO epochs
    frames_per_batch: int = 4096  # env steps per batch, summed over sub-envs
    minibatch_size: int = 512
    epochs: int = 4
    episode_steps: int = 800  # steps per episode (truncation)
    hidden: int = 64
    lr: float = 3e-4
    seed: int = 0
    threads: int = 1  # torch CPU threads
    tiny: bool = False  # one batch of 32 steps: checks that everything runs, learns nothing


def tiny(args: Args) -> Args:
    return dataclasses.replace(args, num_envs=2, iterations=1, frames_per_batch=32, minibatch_size=16, epochs=1,
                               episode_steps=10, hidden=16)


def make_vector_env(args: Args):
    """The package's batched env in TorchRL: B sub-envs, TorchRL does the resets."""
    import gymnasium as gym
    from gymnasium.vector import AutoresetMode
    from torchrl.envs import GymWrapper

    venv = gym.make_vec(ENV_ID, num_envs=args.num_envs, autoreset_mode=AutoresetMode.DISABLED,
                        preset=args.preset, predictor=args.predictor, flatten_observation=True,
                        max_episode_steps=args.episode_steps)
    return GymWrapper(venv)


def main(args: Args) -> dict[str, float]:
    import torch
    from tensordict.nn import TensorDictModule
    from tensordict.nn.distributions import NormalParamExtractor
    from torch import nn
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs
    from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    if args.tiny:
        args = tiny(args)
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)

    # 1. One env by id, as TorchRL makes any Gymnasium env.
    single = GymEnv(ENV_ID, preset=args.preset, predictor=args.predictor, flatten_observation=True,
                    max_episode_steps=args.episode_steps)
    check_env_specs(single, seed=args.seed)
    single.close()

    # 2. The native vector env, and PPO on it.
    env = make_vector_env(args)
    check_env_specs(env, seed=args.seed)
    obs_size = env.observation_spec["observation"].shape[-1]
    act_spec = env.full_action_spec["action"]
    n_act = act_spec.shape[-1]
    actor = ProbabilisticActor(
        TensorDictModule(nn.Sequential(MLP(in_features=obs_size, out_features=2 * n_act, depth=2,
                                           num_cells=args.hidden, activation_class=nn.Tanh), NormalParamExtractor()),
                         in_keys=["observation"], out_keys=["loc", "scale"]),
        spec=act_spec, in_keys=["loc", "scale"], distribution_class=TanhNormal,
        distribution_kwargs={"low": act_spec.space.low[0], "high": act_spec.space.high[0]}, return_log_prob=True,
    )
    critic = ValueOperator(MLP(in_features=obs_size, out_features=1, depth=2, num_cells=args.hidden,
                               activation_class=nn.Tanh), in_keys=["observation"])
    collector = Collector(env, actor, frames_per_batch=args.frames_per_batch,
                          total_frames=args.frames_per_batch * args.iterations)
    buffer = ReplayBuffer(storage=LazyTensorStorage(args.frames_per_batch), sampler=SamplerWithoutReplacement(),
                          batch_size=args.minibatch_size)
    loss = ClipPPOLoss(actor_network=actor, critic_network=critic)
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    optimiser = torch.optim.Adam(loss.parameters(), args.lr)

    for i, batch in enumerate(collector):  # batch: (num_envs, steps)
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
        mean_reward = batch.get(("next", "reward")).mean().item()
        print(f"iteration {i + 1}: {batch.numel()} env steps, mean reward {mean_reward:.3f}, loss {total.item():.3f}")
    collector.shutdown()
    return {"iterations": args.iterations, "mean_reward": mean_reward, "loss": total.item(),
            "batch_shape": list(batch.batch_size)}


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
