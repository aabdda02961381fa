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
covert_connected  the most connected network undetected at the forecast (same margins), then the most
                  nodes at C out-links with the budget left: greedy + flow MILP, then covert_first's MILP
full_power        every node at Pmax (bound)
silence           every node silent (bound)
rl_gate           learned keep-or-silence gate on the per-node closed form, central observation (rl_policy.py)
rl_gate_shared    the same gate learned per node on its own PettingZoo observation (rl_shared.py)
rl_power          plain RL: a network sets every node's power from the central observation (rl_power.py)
rl_power_shared   plain RL, one network shared by the nodes, each on its own observation (rl_power.py)
================  =====================================================================

What each learned controller uses at decision time: the observation only (no
true UAV position, no warden-side value), the same information as
``covert_first``. The gate rows also build their features from the closed
form's terms and their action is tau_n(C) or silence; the power rows output
the env's action directly. The old names ``rl`` and ``rl_shared`` are aliases
of ``rl_gate`` and ``rl_gate_shared`` for one release (:data:`ALIASES`; a
DeprecationWarning names the new one).
"""

from __future__ import annotations

import importlib
import warnings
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
    "rl_gate": "baselines.rl_policy:RLPolicy",
    "rl_gate_shared": "baselines.rl_shared:SharedRLPolicy",
    "rl_power": "baselines.rl_power:PowerPolicy",
    "rl_power_shared": "baselines.rl_power:SharedPowerPolicy",
}
#: old name -> new name, accepted by :func:`get` (with a DeprecationWarning) for one release
ALIASES: dict[str, str] = {"rl": "rl_gate", "rl_shared": "rl_gate_shared"}


def canonical(name: str) -> str:
    """The registry name for ``name`` (an alias gives its new name, with a DeprecationWarning)."""
    if name in ALIASES:
        warnings.warn(f"controller {name!r} is now called {ALIASES[name]!r}; the old name goes in the next release",
                      DeprecationWarning, stacklevel=3)
        return ALIASES[name]
    return name


def available() -> list[str]:
    """Names accepted by :func:`get`."""
    return sorted(REGISTRY)


def get(name: str, config: ScenarioConfig | str | None = "paper", **options: Any) -> Controller:
    """A ready controller by registry name. ``config``: a :class:`ScenarioConfig` or a
    preset name; ``options`` go to the controller's constructor."""
    name = canonical(name) if isinstance(name, str) else name
    if name not in REGISTRY:
        raise unknown_name("controller", name, available())
    if not isinstance(config, ScenarioConfig):
        config = make_config(config)
    module_name, cls_name = REGISTRY[name].split(":")
    cls = getattr(importlib.import_module(module_name), cls_name)
    return cls(config, **options)


__all__ = ["ALIASES", "Controller", "REGISTRY", "available", "canonical", "get"]
