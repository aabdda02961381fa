"""PettingZoo environment: one agent per ground node, all acting at once.

Agents ``node_0 .. node_{N-1}``; each chooses its own transmit power. The
model, the sensing and the reward are those of :class:`covert_env.CovertCommEnv`
(see its docstring); this module is only the multi-agent layer.

Keyword arguments: every configuration field (see ``covert_env.config``),
``preset``, ``config``, ``predictor``, ``max_cycles`` (default 800 steps,
then every agent is truncated) and ``render_mode``.

Action (per agent): ``Box(-1, 1, (1,), float32)``, the node's power on the log
scale of :mod:`covert_env.actions` (-1 is silence). Finite out-of-range values
are clipped; NaN or inf raise ``ValueError``.

Observation (per agent, ``Box(float32)`` of size 8 + 3L + N), about the next step:

=====================  ======  ================================================
columns                width   meaning
=====================  ======  ================================================
required_action        1       the action that gives this node C out-links
required_power_dbm/10  1       the same power, dBm / 10
own_xy/cluster_side    2       the node's position relative to the cluster centre
forecast_age           1       steps since sensing / sensing_interval
last_rx_ratio_log10    1       log10 of last step's max_l R_l / P_det (shared)
last_out_links/C       1       this node's out-links last step / C
last_detected          1       1.0 if the network was detected last step
uav_offset_km          2L      forecast UAV (x, y) minus the node's, km
uav_margin_db/10       L       power at each forecast UAV if this node alone sent Pmax, dB over P_det / 10
link_threshold_dbm/10  N       power this node needs to reach each node, dBm / 10 (itself: 6.0)
=====================  ======  ================================================

(:func:`covert_env.observation.node_layout` gives these as slices.)

Reward: the shared reward, the same for every agent. Info: the info contract
of the Gymnasium env, the same dict under every agent. ``state()``: every
node's observation concatenated, then the true UAV positions relative to the
cluster centre (km) for centralised critics.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec
from pettingzoo.utils import wrappers

from .actions import action_to_power, check_action
from .config import ScenarioConfig, make_config
from .render import RenderingMixin
from .observation import NodeObserver, node_observation_size, node_space
from .simulator import CovertSimulator, shared_reward


class CovertParallelEnv(RenderingMixin, ParallelEnv):
    """Covert communication under UAV surveillance, one agent per ground node."""

    metadata = {"render_modes": ["human", "rgb_array"], "name": "covert_comm_v0", "is_parallelizable": True, "render_fps": 10}

    def __init__(
        self,
        preset: str = "paper",
        config: ScenarioConfig | None = None,
        predictor: Any = "constant_velocity",
        max_cycles: int = 800,
        render_mode: str | None = None,
        **overrides: Any,
    ):
        self.config = make_config(config if config is not None else preset, **overrides)
        if isinstance(max_cycles, bool) or not isinstance(max_cycles, (int, np.integer)) or max_cycles < 1:
            raise ValueError(f"max_cycles must be a positive integer, got {max_cycles!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.max_cycles = int(max_cycles)
        self.render_mode = render_mode
        self.sim = CovertSimulator(self.config, predictor)
        N = self.config.ground.num_nodes
        self.possible_agents = [f"node_{i}" for i in range(N)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._obs_space = node_space(self.config)
        self._act_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        L = self.config.uav.num_uavs
        self.state_space = spaces.Box(-np.inf, np.inf, (N * node_observation_size(self.config) + 3 * L,), np.float32)
        self._observer = NodeObserver(self.config)
        self._renderer = None
        self._np_random = None

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Box:
        return self._act_space

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        # ``options`` is ignored (PettingZoo's API test passes arbitrary ones); configuration goes to the constructor.
        if seed is not None or self._np_random is None:
            self._np_random = np.random.default_rng(seed)
        self.sim.reset(self._np_random)
        self.agents = list(self.possible_agents)
        self.num_cycles = 0
        obs = self._observe()
        info = self.sim.info()
        if self.render_mode == "human":
            self.render()
        return obs, {a: info for a in self.agents}

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset()")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions missing for agent(s) {missing}")
        unknown = [a for a in actions if a not in self._index]
        if unknown:
            raise ValueError(f"actions given for unknown agent(s) {unknown}; agents are {self.possible_agents[0]}..{self.possible_agents[-1]}")
        N = self.config.ground.num_nodes
        raw = np.empty(N)
        for agent in self.agents:
            value = np.asarray(actions[agent], dtype=float).reshape(-1)
            if value.size != 1:
                raise ValueError(f"action of {agent} must hold one number, got shape {np.shape(actions[agent])}")
            raw[self._index[agent]] = value[0]
        try:
            a = check_action(raw, N)
        except ValueError as err:
            bad = [self.possible_agents[i] for i in np.flatnonzero(~np.isfinite(raw))]
            raise ValueError(f"actions must be finite; got {raw[~np.isfinite(raw)].tolist()} from {bad}") from err
        self.sim.step(action_to_power(a, self.config))
        self.num_cycles += 1
        obs = self._observe()
        reward = shared_reward(self.sim)
        info = self.sim.info()
        truncated = self.num_cycles >= self.max_cycles
        agents = self.agents
        rewards = {a: reward for a in agents}
        terminations = {a: False for a in agents}
        truncations = {a: truncated for a in agents}
        infos = {a: info for a in agents}
        if truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def _observe(self) -> dict[str, np.ndarray]:
        rows = self._observer.observe(self.sim)
        self._last_rows = rows
        return {a: rows[i] for i, a in enumerate(self.possible_agents)}

    def state(self) -> np.ndarray:
        uav = self.sim.uav_positions.copy()
        uav[:, :2] -= self.sim.centre_xy
        return np.concatenate([self._last_rows.reshape(-1), (uav / 1000.0).reshape(-1)]).astype(np.float32)



def parallel_env(**kwargs: Any) -> CovertParallelEnv:
    """The PettingZoo parallel environment; keyword arguments as :class:`CovertParallelEnv`."""
    return CovertParallelEnv(**kwargs)


def raw_env(**kwargs: Any):
    """The AEC form without PettingZoo's checking wrappers."""
    return parallel_to_aec(CovertParallelEnv(**kwargs))


def env(**kwargs: Any):
    """The AEC form, with PettingZoo's order-enforcing wrapper."""
    return wrappers.OrderEnforcingWrapper(parallel_to_aec(CovertParallelEnv(**kwargs)))
