"""A BenchMARL task for the PettingZoo env: one agent per ground node.

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig
    from covert_env.integrations.benchmarl import CovertCommTask

    task = CovertCommTask.PAPER.get_task()      # or get_task({"max_cycles": 200, "predictor": "gkae"})
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=MlpConfig.get_from_yaml(),
               critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=ExperimentConfig.get_from_yaml()).run()

One member per preset; the task's config holds keyword arguments of
:func:`covert_env.parallel_env` (``max_cycles``, ``predictor``, any
configuration field) on top of :data:`DEFAULT_CONFIG`. The env is TorchRL's
``PettingZooWrapper`` with the global ``state()`` (for centralised critics)
and the nodes in one group, ``"node"``; actions are continuous.
"""

from __future__ import annotations

import copy
from typing import Any, Callable

try:
    from benchmarl.environments.common import Task, TaskClass
    from torchrl.data import Composite
    from torchrl.envs import EnvBase, PettingZooWrapper
except ImportError as err:  # pragma: no cover - exercised only without BenchMARL
    raise ImportError(
        "covert_env.integrations.benchmarl needs BenchMARL: pip install 'covert-uav[benchmarl]' (or pip install benchmarl)"
    ) from err

from ..config import PRESETS
from ..pettingzoo_env import parallel_env

#: what every task's config starts from; a task's own config overrides it
DEFAULT_CONFIG: dict[str, Any] = {"max_cycles": 800, "predictor": "constant_velocity"}


def _only(spec: Composite, groups: list[str], key: str) -> Composite:
    """The per-group entries named ``key`` of a spec (BenchMARL asks for observation and info apart)."""
    spec = spec.clone()
    for group in groups:
        for name in list(spec[group].keys()):
            if name != key:
                del spec[group][name]
    if "state" in spec.keys():
        del spec["state"]
    return spec


class CovertCommClass(TaskClass):
    """Builds the env of one :class:`CovertCommTask` member (``name`` is the preset, upper case)."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None, device) -> Callable[[], EnvBase]:
        kwargs = {**DEFAULT_CONFIG, **copy.deepcopy(self.config), "preset": self.name.lower()}
        return lambda: PettingZooWrapper(parallel_env(render_mode="rgb_array", **kwargs), return_state=True,
                                         seed=seed, device=device)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_state(self) -> bool:
        return True

    def has_render(self, env: EnvBase) -> bool:
        return True

    def max_steps(self, env: EnvBase) -> int:
        return int({**DEFAULT_CONFIG, **self.config}["max_cycles"])

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return env.group_map

    def observation_spec(self, env: EnvBase) -> Composite:
        return _only(env.observation_spec, list(self.group_map(env)), "observation")

    def info_spec(self, env: EnvBase) -> Composite | None:
        return _only(env.observation_spec, list(self.group_map(env)), "info")

    def state_spec(self, env: EnvBase) -> Composite | None:
        return Composite({"state": env.observation_spec["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None  # every node acts at every step

    @staticmethod
    def env_name() -> str:
        return "covert_comm"


class _CovertCommTasks(Task):
    """The behaviour of :data:`CovertCommTask`, whose members are made from the presets below."""

    @staticmethod
    def associated_class():
        return CovertCommClass

    def get_task(self, config: dict[str, Any] | None = None) -> CovertCommClass:
        """The task with ``config`` (keyword arguments of ``parallel_env``) over :data:`DEFAULT_CONFIG`.

        BenchMARL's own default reads a YAML file shipped inside BenchMARL; this
        package ships none, so the defaults live here.
        """
        config = dict(config or {})
        if "preset" in config:
            raise ValueError(f"the preset is the task member (CovertCommTask.{self.name}); "
                             f"config must not hold 'preset', got preset={config['preset']!r}")
        return CovertCommClass(name=self.name, config={**DEFAULT_CONFIG, **config})

    def get_from_yaml(self, path: str | None = None) -> CovertCommClass:
        """Only with a ``path`` (BenchMARL has no YAML of this task); without one, :meth:`get_task`."""
        if path is None:
            return self.get_task()
        return super().get_from_yaml(path)


#: One BenchMARL task per preset of :data:`covert_env.PRESETS` (``CovertCommTask.PAPER``, ``.HARD``, ...);
#: made from the presets so that a new preset is a new task.
CovertCommTask = _CovertCommTasks("CovertCommTask", [name.upper() for name in PRESETS], module=__name__,
                                  qualname="CovertCommTask")
