"""Gymnasium environment for the central unit: one action vector with all N powers."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .actions import action_to_power, check_action
from .config import ScenarioConfig, make_config
from .observation import CentralObserver, central_space
from .render import RenderingMixin
from .simulator import CovertSimulator, shared_reward


class CovertCommEnv(RenderingMixin, gym.Env):
    """Covert communication under UAV surveillance, seen by the central unit (CU).

    N ground nodes must each keep C out-links at the target SNR while L UAVs
    fly overhead; a UAV detects the network when the power it receives exceeds
    P_det. The CU senses the UAVs every ``sensing_interval`` steps and acts on
    its predictor's forecast in between (DESIGN.md, sections 1-5).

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
    last_rx_ratio_log10   (1,)      log10 of last step's max_l R_l / P_det
    ====================  ========  =====================================================

    dBm values are clipped to [-120, 60]. With ``fading_known=False`` the
    thresholds are those of an outage target on Rayleigh links.

    ## Reward

    ``satisfaction_reward * (fraction of nodes with >= C out-links)
    - detection_penalty * detected - power_penalty * mean(P) / Pmax``.

    ## Episode end

    Never terminates; truncated after ``max_episode_steps`` (registered
    default 800 steps = 80 s, ten sensing windows) by Gymnasium's TimeLimit.

    ## Info

    At reset and every step: ``uav_positions`` (L, 3) m, ``node_positions``
    (N, 3) m, ``tx_power`` (N,) W, ``received_power`` (L,) W, ``rx_ratio``,
    ``detected``, ``out_links`` (N,), ``connected``, plus
    ``link_satisfaction``, ``forecast_next`` (L, 3) m, ``steps_since_sensing``.

    ## Arguments

    ``preset`` (``"paper"``, ``"hard"``, ``"flocking"``, ``"patrol"``), a
    ``config`` (:class:`ScenarioConfig`), any flat configuration field (e.g.
    ``uav_altitude_m=150.0``), ``predictor`` (``"oracle"``, a name in
    ``predictors.available()`` or a Predictor), ``render_mode``.

    ## Example

    >>> import gymnasium as gym
    >>> env = gym.make("covert_env:CovertComm-v0", preset="paper", predictor="constant_velocity")
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

    ## Version history

    * v0: initial release.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self,
        preset: str = "paper",
        config: ScenarioConfig | None = None,
        predictor: Any = "constant_velocity",
        render_mode: str | None = None,
        **overrides: Any,
    ):
        self.config = make_config(config if config is not None else preset, **overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.sim = CovertSimulator(self.config, predictor)
        N = self.config.ground.num_nodes
        self.action_space = spaces.Box(-1.0, 1.0, (N,), np.float32)
        self.observation_space = central_space(self.config)
        self._observer = CentralObserver(self.config)
        self._renderer = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if options:
            raise ValueError(
                f"reset options are not supported, got {sorted(options)}; pass configuration to the constructor "
                f"(e.g. gym.make('covert_env:CovertComm-v0', uav_altitude_m=150.0))"
            )
        self.sim.reset(self.np_random)
        if self.render_mode == "human":
            self.render()
        return self._observer.observe(self.sim), self.sim.info()

    def step(self, action: np.ndarray):
        a = check_action(action, self.config.ground.num_nodes)
        self.sim.step(action_to_power(a, self.config))
        reward = shared_reward(self.sim)
        if self.render_mode == "human":
            self.render()
        return self._observer.observe(self.sim), reward, False, False, self.sim.info()
