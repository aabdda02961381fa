"""Decentralised agents: one learned gate shared by every node (controller ``rl_gate_shared``, formerly ``rl_shared``).

Each node decides from its own PettingZoo observation only (no other node's
power, no aggregate): the per-node gate of :mod:`baselines.rl_features`
applied to :func:`~baselines.rl_features.node_rows`. It acts through the
PettingZoo parallel env (``acts_on = "parallel"``)::

    env = covert_env.parallel_env(preset="hard_flocking", predictor="gkae")
    policy = SharedRLPolicy(env.config)
    obs, _ = env.reset(seed=0)
    obs, rewards, *_ = env.step(policy.predict(obs)[0])

Shipped as ``baselines/models/ppo_shared_<preset>.zip`` for the hard
presets; files are checked as in :func:`baselines.rl_policy.load_policy`.
The network's row does not depend on N, but a policy runs only for the N it
was trained for (``meta["num_nodes"]``); any other is refused.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np

from covert_env.config import ScenarioConfig
from covert_env.observation import node_observation_size

from .base import check_scenario_config
from .rl_features import gate_action, node_rows, node_row_size
from .rl_policy import check_policy_scenario, load_policy, network_outputs, resolve_path


class SharedRLPolicy:
    """A parameter-shared per-node PPO policy acting on the PettingZoo env's observations."""

    name = "rl_gate_shared"
    kind = "shared"
    acts_on = "parallel"

    def __init__(self, config: ScenarioConfig, path: str | Path | None = None, preset: str | None = None,
                 predictor: str = "gkae", check_scenario: bool = True):
        check_scenario_config(config)
        self.config = config
        self.path = resolve_path(config, path, preset, self.kind, predictor)
        self.model, self.meta = load_policy(self.path, self.kind)
        check_policy_scenario(self.meta, config, self.path, preset, check_fields=check_scenario)
        if tuple(self.model.observation_space.shape) != (node_row_size(config),):
            raise ValueError(f"RL policy file {str(self.path)!r} expects rows of shape "
                             f"{tuple(self.model.observation_space.shape)}, this scenario gives {(node_row_size(config),)}")
        self.predictor_name = str(self.meta["predictor"])
        self.agents = [f"node_{i}" for i in range(config.ground.num_nodes)]
        self.last_status = None

    def check_observations(self, observations: Any) -> np.ndarray:
        """(N, 8 + 3L + N) rows from the dict of agent observations, refusing another N or a bad row."""
        if not isinstance(observations, Mapping):
            raise ValueError(f"rl_gate_shared acts on the PettingZoo env: expected a dict of agent observations, "
                             f"got {type(observations).__name__}")
        trained = self.meta["num_nodes"]
        if set(observations) != set(self.agents):
            raise ValueError(
                f"rl_gate_shared policy {str(self.path)!r} was trained for N={trained} nodes (agents node_0..node_{trained - 1}); "
                f"got observations for {len(observations)} agent(s): {sorted(observations)[:3]}...; "
                f"policies are trained on a preset's scenario (`covert-uav train-rl --kind shared --preset PRESET`)"
            )
        size = node_observation_size(self.config)
        rows = np.empty((len(self.agents), size))
        for i, agent in enumerate(self.agents):
            row = np.asarray(observations[agent], dtype=float)
            if row.shape != (size,) or not np.isfinite(row).all():
                raise ValueError(f"observation of {agent} must be a finite array of shape ({size},), got shape {row.shape}")
            rows[i] = row
        return rows

    def predict(self, observations: Mapping[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[dict[str, np.ndarray], None]:
        """({agent: action (1,) float32}, None): each node's gate from its own row."""
        rows = self.check_observations(observations)
        u = network_outputs(self.model, node_rows(rows, self.config))
        actions = gate_action(u, rows[:, 0])
        return {agent: actions[i : i + 1] for i, agent in enumerate(self.agents)}, None

    def __repr__(self) -> str:
        return f"SharedRLPolicy(path={str(self.path)!r}, preset={self.meta.get('preset')!r}, N={self.meta['num_nodes']})"
