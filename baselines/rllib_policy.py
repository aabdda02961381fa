"""An RLlib checkpoint as a controller (``covert-uav train-rl --engine rllib``).

The checkpoint's shared RLModule maps each node's row to the mean of its
Gaussian: for a plain power policy (metadata ``action="ppo"``, controller
``rl_power_shared``) the row is the node's own observation and the mean,
clipped to [-1, 1], is its action; for a gate (``rl_gate_shared``) the row
is :func:`baselines.rl_features.node_rows` and the gate of
:mod:`baselines.rl_features` turns the mean into the node's action.
Acts through the PettingZoo env (``acts_on = "parallel"``) as
:class:`baselines.rl_shared.SharedRLPolicy` does, for the N it was trained
for. Needs Ray RLlib (``pip install "covert-uav[rllib]"``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from covert_env.config import ScenarioConfig

from .base import check_scenario_config
from .rl_features import FEATURE_VERSION, gate_action, node_rows
from .rl_shared import SharedRLPolicy

META_FILE = "covert_rl.json"


class RLlibPolicy(SharedRLPolicy):
    """The shared per-node policy of an RLlib checkpoint folder."""

    name = "rl_gate_shared"

    def __init__(self, config: ScenarioConfig, path: str | Path, preset: str | None = None,
                 check_scenario: bool = True):
        from .rl_policy import check_policy_scenario

        check_scenario_config(config)
        self.config = config
        self.path = Path(path)
        where = f"RLlib checkpoint {str(self.path)!r}"
        if not (self.path / META_FILE).is_file():
            raise FileNotFoundError(f"{where} has no {META_FILE}; was it written by `covert-uav train-rl --engine rllib`?")
        meta = json.loads((self.path / META_FILE).read_text())
        if meta.get("algorithm") != "PPO" or meta.get("engine") != "rllib":
            raise ValueError(f"{where}: expected an RLlib PPO checkpoint, its metadata says "
                             f"algorithm={meta.get('algorithm')!r}, engine={meta.get('engine')!r}")
        from .power_net import POWER_FEATURE_VERSION

        self.action = meta.get("action", "gate")
        expected = POWER_FEATURE_VERSION if self.action == "ppo" else FEATURE_VERSION
        if meta.get("feature_version") != expected:
            raise ValueError(f"{where} uses feature_version={meta.get('feature_version')!r}, this code expects {expected}")
        self.name = "rl_power_shared" if self.action == "ppo" else "rl_gate_shared"
        check_policy_scenario(meta, config, self.path, preset, check_fields=False)
        if check_scenario and meta.get("preset") is not None:
            from .rl_policy import preset_of

            here = preset_of(config)
            if here is not None and here != meta["preset"]:
                raise ValueError(f"{where} was trained on preset {meta['preset']!r}, not on preset {here!r}; "
                                 f"pass check_scenario=False to run it there anyway")
        try:
            from ray.rllib.core.rl_module.rl_module import RLModule
        except ImportError as err:
            raise ImportError('loading an RLlib checkpoint needs Ray RLlib: pip install "covert-uav[rllib]"') from err
        module_dir = self.path / "learner_group" / "learner" / "rl_module" / meta.get("policy_id", "shared")
        if not module_dir.is_dir():
            raise ValueError(f"{where} has no RLModule folder {str(module_dir)!r}")
        self.module = RLModule.from_checkpoint(str(module_dir.resolve()))
        self.meta = meta
        self.predictor_name = str(meta["predictor"])
        self.agents = [f"node_{i}" for i in range(config.ground.num_nodes)]
        self.last_status = None

    def predict(self, observations: Mapping[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[dict[str, np.ndarray], None]:
        import torch

        rows = self.check_observations(observations)
        x = rows.astype(np.float32) if self.action == "ppo" else node_rows(rows, self.config)
        with torch.no_grad():
            out = self.module.forward_inference({"obs": torch.as_tensor(x)})
        u = out["action_dist_inputs"].numpy()[:, 0]  # Gaussian: (mean, log_std) per action dimension
        actions = np.clip(u, -1.0, 1.0).astype(np.float32) if self.action == "ppo" else gate_action(u, rows[:, 0])
        return {agent: actions[i : i + 1] for i, agent in enumerate(self.agents)}, None

    def __repr__(self) -> str:
        return f"RLlibPolicy(path={str(self.path)!r}, preset={self.meta.get('preset')!r})"
