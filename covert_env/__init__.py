"""covert_env: the simulator and its environments.

* :func:`parallel_env` / :func:`env`: PettingZoo, one agent per ground node.
* :class:`CovertCommEnv`: Gymnasium, the central unit; registered in the
  package's namespace as ``covert_env/CovertComm-v0`` (short form
  ``CovertComm-v0``) when this package is imported, so
  ``gymnasium.make("covert_env:CovertComm-v0")`` works without an import.
* :class:`CovertCommVectorEnv`: B central units stepped as one numpy batch,
  ``gymnasium.make_vec("covert_env:CovertComm-v0", num_envs=B)``.
* :class:`CovertSimulator`, :func:`make_config`: the batch-first model underneath (its loops in
  :mod:`covert_env.kernels`: compiled with numba, or the numpy reference).
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from .actions import action_to_power, power_to_action
from .config import PRESETS, ScenarioConfig, make_config
from .gym_env import CovertCommEnv
from .pettingzoo_env import CovertParallelEnv, env, parallel_env, raw_env
from .simulator import CovertSimulator
from .vector_env import CovertCommVectorEnv

__version__ = "0.1.0"

DEFAULT_MAX_EPISODE_STEPS = 800
ENV_ID = "covert_env/CovertComm-v0"
SHORT_ENV_ID = "CovertComm-v0"


def _register() -> None:
    """One id in the package's namespace, and the short id that ``"covert_env:CovertComm-v0"``
    (Gymnasium's import-on-demand form) looks up; both list under "covert_env"."""
    for env_id in (ENV_ID, SHORT_ENV_ID):
        if env_id not in registry:
            register(
                id=env_id,
                entry_point="covert_env.gym_env:CovertCommEnv",
                vector_entry_point="covert_env.vector_env:CovertCommVectorEnv",
                max_episode_steps=DEFAULT_MAX_EPISODE_STEPS,
            )
    registry[SHORT_ENV_ID].namespace = "covert_env"


_register()

__all__ = [
    "PRESETS",
    "CovertCommEnv",
    "CovertParallelEnv",
    "CovertSimulator",
    "CovertCommVectorEnv",
    "ENV_ID",
    "ScenarioConfig",
    "action_to_power",
    "env",
    "make_config",
    "parallel_env",
    "power_to_action",
    "raw_env",
]
