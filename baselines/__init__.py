"""Power controllers behind one interface (:class:`Controller`).

``baselines.get(name, config, **options)`` returns a ready controller for a
scenario config; ``baselines.available()`` lists the names. Every controller
plans against the observation's ``uav_forecast``, so any controller runs
with any of the environment's predictors.

================  =====================================================================
name              what it solves
================  =====================================================================
uniform           paper P2': one power for all, ``max_n tau_n(C)`` (closed form)
per_node          paper P2, out-links: ``P_n = tau_n(C)`` (closed form)
two_way           P2 with >= C two-way links per node: MILP (HiGHS), min max received power
covert_first      most satisfied nodes, undetected at the forecast with a margin: MILP
covert_connected  the most connected network undetected at the forecast (same margins): greedy + flow MILP
full_power        every node at Pmax (bound)
silence           every node silent (bound)
rl                learned per-node gate on the central observation, one PPO file per preset (rl_policy.py)
rl_shared         the same gate learned per node on its own PettingZoo observation (rl_shared.py)
================  =====================================================================
"""

from __future__ import annotations

import importlib
from typing import Any

from covert_env.config import ScenarioConfig, make_config
from covert_env.validation import unknown_name

from .base import Controller

# name -> "module:Class"; imported on demand so that torch loads only for the RL policy.
REGISTRY: dict[str, str] = {
    "uniform": "baselines.uniform:UniformPower",
    "per_node": "baselines.per_node:PerNodePower",
    "two_way": "baselines.two_way:TwoWayPower",
    "covert_first": "baselines.covert_first:CovertFirst",
    "covert_connected": "baselines.covert_connected:CovertConnected",
    "full_power": "baselines.bounds:FullPower",
    "silence": "baselines.bounds:Silence",
    "rl": "baselines.rl_policy:RLPolicy",
    "rl_shared": "baselines.rl_shared:SharedRLPolicy",
}


def available() -> list[str]:
    """Names accepted by :func:`get`."""
    return sorted(REGISTRY)


def get(name: str, config: ScenarioConfig | str | None = "paper", **options: Any) -> Controller:
    """A ready controller by registry name. ``config``: a :class:`ScenarioConfig` or a
    preset name; ``options`` go to the controller's constructor."""
    if name not in REGISTRY:
        raise unknown_name("controller", name, available())
    if not isinstance(config, ScenarioConfig):
        config = make_config(config)
    module_name, cls_name = REGISTRY[name].split(":")
    cls = getattr(importlib.import_module(module_name), cls_name)
    return cls(config, **options)


__all__ = ["Controller", "REGISTRY", "available", "get"]
