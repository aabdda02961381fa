"""A native vector environment: B central units stepped as one numpy batch.

``gymnasium.make_vec("covert_env:CovertComm-v0", num_envs=B)`` builds this
class (the id's ``vector_entry_point``): a thin layer over one
:class:`covert_env.simulator.CovertSimulator` of B sub-envs. Sub-environment i
is exactly :class:`covert_env.CovertCommEnv` reset with seed ``seed + i``: the
same layouts, fading, flights, observations, rewards and info values over whole
episodes, because both run the same batch-first core.

All sub-environments share the clock: none terminates and all are truncated
together after ``max_episode_steps``. Gymnasium's three autoreset modes are
offered (``autoreset_mode=`` keyword, or the ``autoreset_mode`` metadata entry):

* ``NEXT_STEP`` (default): the step after truncation resets every sub-env
  (its actions are ignored, its rewards are 0);
* ``SAME_STEP``: the truncating step resets at once and returns the first
  observation of the next episode, with ``final_obs`` and ``final_info`` in
  the infos;
* ``DISABLED``: the caller resets, ``reset()`` or
  ``reset(options={"reset_mask": mask})`` with every sub-env in the mask (they
  share one clock).

``gymnasium.make_vec`` passes ``vector_kwargs`` only to its own Sync/Async
vector envs; give ``autoreset_mode`` to this one as a keyword:
``make_vec(id, num_envs=B, autoreset_mode="same_step")``. Infos hold the info
contract of the single environment as arrays with a leading B axis, each with
its ``_key`` mask. ``render()`` shows sub-env 0.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .actions import checked_power
from .config import ScenarioConfig
from .env_args import build_config, check_render_mode, check_positive_int, document, resolve_predictor
from .observation import CentralObserver, central_flat_space, central_space, flatten_central
from .render import RenderingMixin
from .simulator import CovertSimulator
from .validation import check_bool

ENV_KEYWORDS = ("num_envs", "preset", "config", "predictor", "max_episode_steps", "render_mode",
                "flatten_observation", "autoreset_mode", "warden_feedback", "backend")

_MODE_NAMES = {"next_step": AutoresetMode.NEXT_STEP, "same_step": AutoresetMode.SAME_STEP,
               "disabled": AutoresetMode.DISABLED}


def _autoreset_mode(value: Any) -> AutoresetMode:
    if isinstance(value, AutoresetMode):
        return value
    if isinstance(value, str):
        key = value.lower().replace("-", "_")
        for mode in AutoresetMode:
            if key in (mode.value.lower(), mode.name.lower()):
                return mode
        if key in _MODE_NAMES:
            return _MODE_NAMES[key]
    raise ValueError(f"autoreset_mode must be one of {[m.name for m in AutoresetMode]}, got {value!r}")


class CovertCommVectorEnv(RenderingMixin, VectorEnv):
    """``num_envs`` copies of ``CovertComm-v0`` stepped as one batch.

    Arguments as :class:`covert_env.CovertCommEnv` (``preset``, ``config``,
    ``predictor``, ``flatten_observation``, ``warden_feedback``, ``backend``, any configuration
    field), plus
    ``num_envs``, ``max_episode_steps`` (default 800) and ``autoreset_mode``.
    Actions: (B, N) in [-1, 1]. The observation is the single env's with a
    leading B axis.

    ## Presets (``preset=``, default ``"paper"``)

    PRESET_LIST

    ## Info (each value with a leading B axis and its ``_key`` mask)

    INFO_CONTRACT
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self,
        num_envs: int = 8,
        preset: str = "paper",
        config: ScenarioConfig | None = None,
        predictor: Any = "constant_velocity",
        max_episode_steps: int | None = 800,
        render_mode: str | None = None,
        flatten_observation: bool = False,
        autoreset_mode: Any = AutoresetMode.NEXT_STEP,
        warden_feedback: bool = False,
        backend: str | None = None,
        **overrides: Any,
    ):
        self.config = build_config(type(self).__name__, preset, config, overrides, ENV_KEYWORDS)
        self.num_envs = check_positive_int("num_envs", num_envs)
        self.max_episode_steps = check_positive_int("max_episode_steps", max_episode_steps, allow_none=True)
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.flatten_observation = check_bool("flatten_observation", flatten_observation)
        self.warden_feedback = check_bool("warden_feedback", warden_feedback)
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.sim = CovertSimulator(self.config, resolve_predictor(predictor, self.config), num_envs=self.num_envs,
                                   backend=backend)
        N = self.config.ground.num_nodes
        self.single_action_space = spaces.Box(-1.0, 1.0, (N,), np.float32)
        wf = self.warden_feedback
        self.single_observation_space = (central_flat_space(self.config, wf) if self.flatten_observation
                                         else central_space(self.config, wf))
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._renderer = None
        self._observer = CentralObserver(self.config, wf)
        self._rngs: list[np.random.Generator] | None = None
        self._state = "new"  # "new", "running", "ended" (truncated, not yet reset)

    # ------------------------------------------------------------------ reset
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset every sub-env. ``seed``: an int (sub-env i gets seed + i), a list of
        num_envs seeds, or None (each sub-env continues its own generator)."""
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if options:
            raise ValueError(f"reset options are not supported, got {sorted(options)}; pass configuration to the constructor")
        if mask is not None and not np.asarray(mask, dtype=bool).all():
            raise ValueError(
                "reset_mask must select every sub-env: they share one clock and are truncated together, "
                f"got {np.asarray(mask).tolist()}"
            )
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed must be an int or a list of num_envs={self.num_envs} seeds, got {len(seeds)}")
        if seed is not None or self._rngs is None:
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        self.sim.reset(self._rngs)
        self.steps = 0
        self._state = "running"
        if self.render_mode == "human":
            self.render()
        return self._observe(), self._infos()

    # ------------------------------------------------------------------- step
    def step(self, actions: np.ndarray):
        B, N = self.num_envs, self.config.ground.num_nodes
        if self._state == "new":
            raise RuntimeError("call reset() before step()")
        if self._state == "ended":
            if self.autoreset_mode == AutoresetMode.NEXT_STEP:  # this step only resets
                obs, infos = self.reset()
                zeros = np.zeros(B, dtype=bool)
                return obs, np.zeros(B), zeros, zeros.copy(), infos
            raise RuntimeError("the episode has ended (autoreset_mode=DISABLED): call reset() before step()")
        self.sim.step(checked_power(actions, (B, N), self.config, name="actions", backend=self.sim.backend))
        rewards = self.sim.reward.copy()
        self.steps += 1
        truncated = self.max_episode_steps is not None and self.steps >= self.max_episode_steps
        terminations = np.zeros(B, dtype=bool)
        truncations = np.full(B, truncated)
        obs, infos = self._observe(), self._infos()
        if truncated:
            self._state = "ended"
            if self.autoreset_mode == AutoresetMode.SAME_STEP:
                final_obs, final_info = obs, infos
                obs, infos = self.reset()
                infos.update({"final_obs": final_obs, "_final_obs": np.ones(B, dtype=bool),
                              "final_info": final_info, "_final_info": np.ones(B, dtype=bool)})
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    # ---------------------------------------------------------------- helpers
    def _observe(self):
        obs = self._observer.observe(self.sim)
        return flatten_central(obs) if self.flatten_observation else obs

    @property
    def nbytes_per_env(self) -> float:
        """Memory per sub-env held by the core and the observation blocks, bytes."""
        return self.sim.nbytes_per_env + self._observer.nbytes_per_env

    def _infos(self) -> dict[str, Any]:
        infos: dict[str, Any] = self.sim.info()
        for key in list(infos):
            infos[f"_{key}"] = np.ones(self.num_envs, dtype=bool)
        return infos


CovertCommVectorEnv.__doc__ = document(CovertCommVectorEnv.__doc__)  # the presets and the info contract
