"""Gymnasium environment for the central unit: one action vector with all N powers.

A thin layer over :class:`covert_env.simulator.CovertSimulator` with a batch of one.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .actions import checked_power
from .config import ScenarioConfig
from .env_args import build_config, check_render_mode, document, resolve_predictor
from .observation import CentralObserver, central_flat_space, central_space
from .render import RenderingMixin
from .simulator import CovertSimulator
from .validation import check_bool

ENV_KEYWORDS = ("preset", "config", "predictor", "render_mode", "flatten_observation", "warden_feedback", "backend")


class CovertCommEnv(RenderingMixin, gym.Env):
    """Covert communication under UAV surveillance, seen by the central unit (CU).

    N ground nodes must each keep C out-links at the target SNR while L UAVs
    fly overhead; a UAV detects the network when the power it receives exceeds
    P_det. The CU senses the UAVs every ``sensing_interval`` steps and acts on
    its predictor's forecast in between (docs/model.md, sections 1-5).

    ## Action space

    ``Box(-1, 1, (N,), float32)``: one number per node, mapped to transmit
    power on a log scale, ``P = Pmax * 10 ** (-power_decades * (1 - a) / 2)``;
    ``a = -1`` is silence. Defaults: a = 1 is 0.1 W, a = 0 is 0.32 mW, a just
    above -1 is 1 uW. Finite out-of-range values are clipped; NaN/inf raise.
    See :mod:`covert_env.actions` (``power_to_action`` for controllers).

    ## Observation space (``Dict``, float32; all about the next step)

    ====================  ========  =====================================================
    key                   shape     meaning
    ====================  ========  =====================================================
    required_power_dbm    (N,)      power each node needs for C out-links, dBm
    required_action       (N,)      the same as an action (capped at Pmax)
    link_threshold_dbm    (N, N)    power node i needs to reach j, dBm (diagonal: 60)
    node_xy               (N, 2)    node positions relative to the cluster centre, m
    uav_forecast          (L, 3)    forecast UAV positions relative to the centre, m
    uav_gain_db           (L, N)    air-ground gain from node n to forecast UAV l, dB
    forecast_age          (1,)      steps since sensing / sensing_interval
    ====================  ========  =====================================================

    With ``warden_feedback=True`` one more key, ``last_rx_ratio_log10`` (1,):
    log10 of last step's true max_l R_l / P_det. That is the warden's side of
    the channel, which a real central unit does not measure, so it is left out
    by default; the option states the assumption that the network learns it.

    dBm values are clipped to [-120, 60]. With ``fading_known=False`` the
    thresholds are those of an outage target on Rayleigh links.

    With ``flatten_observation=True`` the observation is one finite
    ``Box`` (float32): the Dict's values, row-major, concatenated in the order
    of the table above (:func:`covert_env.observation.central_flat_layout`
    gives each key's slice). This is what RLlib, Tianshou and SB3's
    ``MlpPolicy`` take without a wrapper.

    ## Reward

    ``satisfaction_reward * (fraction of nodes with >= C out-links)
    - detection_penalty * detection_probability - power_penalty * mean(P) / Pmax``;
    the detection probability is 0 or 1 under the threshold detectors.

    ## Episode end

    Never terminates; truncated after ``max_episode_steps`` (registered
    default 800 steps = 80 s, ten sensing windows) by Gymnasium's TimeLimit.

    ## Info

    At reset and every step, a dict of:

    INFO_CONTRACT

    ## Arguments

    ``preset`` (default ``"paper"``; :data:`covert_env.config.PRESETS`), a
    ``config`` (:class:`ScenarioConfig`), any flat configuration field (e.g.
    ``uav_altitude_m=150.0``), ``predictor`` (``"oracle"``, a name in
    ``predictors.available()`` or a Predictor), ``render_mode``,
    ``flatten_observation``, ``warden_feedback``, ``backend`` (the step's kernels, ``"numba"``
    or ``"numpy"``: the same numbers, see :mod:`covert_env.kernels`). An unknown keyword is a
    ``TypeError``, a misspelled preset a ``ValueError`` with a did-you-mean. The presets:

    PRESET_LIST

    ## Example

    >>> import gymnasium as gym
    >>> env = gym.make("covert_env:CovertComm-v0", preset="paper", predictor="constant_velocity")
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

    ## Version history

    * v0: initial release; the batch-first core, the radiometer-ready info
      contract, the sensing model and ``flatten_observation`` came later
      without changing the default observation or dynamics. The warden-feedback key
      ``last_rx_ratio_log10`` left the default observation (``warden_feedback=True``
      keeps it).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self,
        preset: str = "paper",
        config: ScenarioConfig | None = None,
        predictor: Any = "constant_velocity",
        render_mode: str | None = None,
        flatten_observation: bool = False,
        warden_feedback: bool = False,
        backend: str | None = None,
        **overrides: Any,
    ):
        self.config = build_config(type(self).__name__, preset, config, overrides, ENV_KEYWORDS)
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.flatten_observation = check_bool("flatten_observation", flatten_observation)
        self.warden_feedback = check_bool("warden_feedback", warden_feedback)
        self.sim = CovertSimulator(self.config, resolve_predictor(predictor, self.config), num_envs=1, backend=backend)
        N = self.config.ground.num_nodes
        self.action_space = spaces.Box(-1.0, 1.0, (N,), np.float32)
        self._action_shape = (N,)
        wf = self.warden_feedback
        self.observation_space = (central_flat_space(self.config, wf) if self.flatten_observation
                                  else central_space(self.config, wf))
        self._renderer = None
        self._observer = CentralObserver(self.config, wf)
        self._ready = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if options:
            raise ValueError(
                f"reset options are not supported, got {sorted(options)}; pass configuration to the constructor "
                f"(e.g. gym.make('covert_env:CovertComm-v0', uav_altitude_m=150.0))"
            )
        self.sim.reset([self.np_random])
        self._ready = True
        if self.render_mode == "human":
            self.render()
        return self._observe(), self.sim.info(0)

    def step(self, action: np.ndarray):
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        self.sim.step(checked_power(action, self._action_shape, self.config, backend=self.sim.backend)[None])
        if self.render_mode == "human":
            self.render()
        return self._observe(), float(self.sim.reward[0]), False, False, self.sim.info(0)

    def _observe(self):
        if self.flatten_observation:
            return self._observer.observe_flat(self.sim, 0)
        return self._observer.observe(self.sim, 0)


CovertCommEnv.__doc__ = document(CovertCommEnv.__doc__)  # the presets and the info contract
