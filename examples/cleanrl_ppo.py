"""CleanRL-style PPO (continuous actions) on the native vector env, in one file.

``gymnasium.make_vec("covert_env:CovertComm-v0", num_envs=B, ...)`` steps B
central units as one numpy batch. It runs in ``SAME_STEP`` autoreset mode: the
step that ends an episode already returns the next episode's first
observation, with the last one in ``infos["final_obs"]``, which bootstraps the
value of truncated episodes (the env never terminates, it is only truncated).
The rest follows CleanRL's ``ppo_continuous_action.py``.

    python examples/cleanrl_ppo.py --total-timesteps 500000
    python examples/cleanrl_ppo.py --tiny       # one small update (the test)
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass

import numpy as np

ENV_ID = "covert_env:CovertComm-v0"


@dataclass(frozen=True)
class Args:
    preset: str = "paper"
    predictor: str = "constant_velocity"
    total_timesteps: int = 200_000  # env steps, summed over sub-envs
    num_envs: int = 8
    num_steps: int = 256  # rollout length per sub-env and update
    episode_steps: int = 800  # steps per episode (truncation)
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    num_minibatches: int = 8
    update_epochs: int = 4
    clip_coef: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    hidden: int = 64
    seed: int = 0
    threads: int = 1  # torch CPU threads
    tiny: bool = False  # one update on 2 x 16 steps, past one episode end: checks that everything runs


def tiny(args: Args) -> Args:
    return dataclasses.replace(args, total_timesteps=32, num_envs=2, num_steps=16, episode_steps=10, num_minibatches=2,
                               update_epochs=1, hidden=16)


def make_agent(obs_size: int, n_act: int, hidden: int):
    import torch
    from torch import nn

    def mlp(out: int, std: float) -> nn.Sequential:
        layers = [nn.Linear(obs_size, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(), nn.Linear(hidden, out)]
        for layer in layers[::2]:
            nn.init.orthogonal_(layer.weight, np.sqrt(2))
            nn.init.zeros_(layer.bias)
        nn.init.orthogonal_(layers[-1].weight, std)
        return nn.Sequential(*layers)

    class Agent(nn.Module):
        def __init__(self):
            super().__init__()
            self.critic = mlp(1, 1.0)
            self.actor_mean = mlp(n_act, 0.01)
            self.actor_logstd = nn.Parameter(torch.zeros(1, n_act))

        def get_value(self, x):
            return self.critic(x)

        def get_action_and_value(self, x, action=None):
            mean = self.actor_mean(x)
            dist = torch.distributions.Normal(mean, self.actor_logstd.expand_as(mean).exp())
            if action is None:
                action = dist.sample()
            return action, dist.log_prob(action).sum(1), dist.entropy().sum(1), self.critic(x)

    return Agent()


def main(args: Args) -> dict[str, float]:
    import gymnasium as gym
    import torch
    from gymnasium.vector import AutoresetMode

    if args.tiny:
        args = tiny(args)
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    envs = gym.make_vec(ENV_ID, num_envs=args.num_envs, autoreset_mode=AutoresetMode.SAME_STEP,
                        preset=args.preset, predictor=args.predictor, flatten_observation=True,
                        max_episode_steps=args.episode_steps)
    obs_size = envs.single_observation_space.shape[0]
    n_act = envs.single_action_space.shape[0]
    agent = make_agent(obs_size, n_act, args.hidden)
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)

    B, T = args.num_envs, args.num_steps
    batch_size = B * T
    minibatch_size = batch_size // args.num_minibatches
    obs = torch.zeros((T, B, obs_size))
    actions = torch.zeros((T, B, n_act))
    logprobs, rewards, dones, values = (torch.zeros((T, B)) for _ in range(4))
    next_obs = torch.as_tensor(envs.reset(seed=args.seed)[0])
    next_done = torch.zeros(B)
    returns_seen: list[float] = []
    episode_return = np.zeros(B)
    num_updates = max(1, args.total_timesteps // batch_size)

    for update in range(num_updates):
        for step in range(T):
            obs[step], dones[step] = next_obs, next_done
            with torch.no_grad():
                action, logprob, _, value = agent.get_action_and_value(next_obs)
            values[step], actions[step], logprobs[step] = value.flatten(), action, logprob
            next_np, reward, terminations, truncations, infos = envs.step(action.numpy())
            episode_return += reward
            ended = np.logical_or(terminations, truncations)
            if truncations.any():  # bootstrap truncated episodes from their last observation
                final = torch.as_tensor(np.stack(infos["final_obs"][truncations]))
                with torch.no_grad():
                    reward = reward.copy()
                    reward[truncations] += args.gamma * agent.get_value(final).flatten().numpy()
            returns_seen += episode_return[ended].tolist()
            episode_return[ended] = 0.0
            rewards[step] = torch.as_tensor(reward, dtype=torch.float32)
            next_obs, next_done = torch.as_tensor(next_np), torch.as_tensor(ended, dtype=torch.float32)

        with torch.no_grad():  # GAE
            next_value = agent.get_value(next_obs).flatten()
            advantages = torch.zeros_like(rewards)
            last = torch.zeros(B)
            for t in reversed(range(T)):
                not_done = 1.0 - (next_done if t == T - 1 else dones[t + 1])
                nxt = next_value if t == T - 1 else values[t + 1]
                delta = rewards[t] + args.gamma * nxt * not_done - values[t]
                advantages[t] = last = delta + args.gamma * args.gae_lambda * not_done * last
            returns = advantages + values

        b_obs, b_actions = obs.reshape(-1, obs_size), actions.reshape(-1, n_act)
        b_logprobs, b_advantages = logprobs.reshape(-1), advantages.reshape(-1)
        b_returns, b_values = returns.reshape(-1), values.reshape(-1)
        for _ in range(args.update_epochs):
            order = torch.randperm(batch_size)
            for start in range(0, batch_size, minibatch_size):
                mb = order[start : start + minibatch_size]
                _, newlogprob, entropy, newvalue = agent.get_action_and_value(b_obs[mb], b_actions[mb])
                ratio = (newlogprob - b_logprobs[mb]).exp()
                adv = b_advantages[mb]
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                pg_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)).mean()
                v_loss = 0.5 * ((newvalue.flatten() - b_returns[mb]) ** 2).mean()
                loss = pg_loss - args.ent_coef * entropy.mean() + args.vf_coef * v_loss
                optimizer.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()
        recent = float(np.mean(returns_seen[-B:])) if returns_seen else float("nan")
        print(f"update {update + 1}/{num_updates}: {(update + 1) * batch_size} env steps, "
              f"episode return {recent:.2f}, loss {loss.item():.3f}")
    envs.close()
    return {"env_steps": num_updates * batch_size, "episodes": len(returns_seen), "return_recent": recent,
            "loss": loss.item()}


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
