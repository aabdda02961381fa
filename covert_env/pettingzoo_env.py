"""PettingZoo environment: one agent per ground node, all acting at once.

Agents ``node_0 .. node_{N-1}``; each chooses its own transmit power. The
model, the sensing and the reward are those of :class:`covert_env.CovertCommEnv`
(see its docstring); this module is only the multi-agent layer.

Keyword arguments: every configuration field (see ``covert_env.config``),
``preset``, ``config``, ``predictor``, ``max_cycles`` (default 800 steps,
then every agent is truncated), ``render_mode``, ``warden_feedback`` and ``backend``
(the step's kernels, ``"numba"`` or ``"numpy"``: the same numbers, see :mod:`covert_env.kernels`).

Action (per agent): ``Box(-1, 1, (1,), float32)``, the node's power on the log
scale of :mod:`covert_env.actions` (-1 is silence). Finite out-of-range values
are clipped; NaN or inf raise ``ValueError``.

Observation (per agent, ``Box(float32)`` of size 6 + 3L + N, finite bounds), about the next step:

=====================  ======  ================================================
columns                width   meaning
=====================  ======  ================================================
required_action        1       the action that gives this node C out-links
required_power_dbm/10  1       the same power, dBm / 10
own_xy/cluster_side    2       the node's position relative to the cluster centre
forecast_age           1       steps since sensing / sensing_interval
last_out_links/C       1       this node's out-links last step / C
uav_offset_km          2L      forecast UAV (x, y) minus the node's, km
uav_margin_db/10       L       power at each forecast UAV if this node alone sent Pmax, dB over P_det / 10
link_threshold_dbm/10  N       power this node needs to reach each node, dBm / 10 (itself: 6.0)
=====================  ======  ================================================

(:func:`covert_env.observation.node_layout` gives these as slices.) With
``warden_feedback=True`` two more columns follow ``forecast_age``:
``last_rx_ratio_log10`` (log10 of last step's true max_l R_l / P_det, shared)
before ``last_out_links/C`` and ``last_detected`` (1.0 if the network was
detected last step) after it, size 8 + 3L + N. They are the warden's side of
the channel, which no node measures, so the default leaves them out.

Reward: the shared reward, the same for every agent. Info: the info contract
of the Gymnasium env, one dict per agent (equal values, separate objects).
``state()``: every node's observation concatenated, then the true UAV
positions relative to the cluster centre (km) for centralised critics.

After the last step (every agent truncated) ``agents`` is empty and a further
``step`` returns empty dicts, as PettingZoo's own parallel envs do. In the AEC
form a truncated agent must be stepped with ``None`` (PettingZoo's dead-agent
convention); a real action for it is a ``ValueError`` and changes nothing. Every
other agent's action is checked at its own turn: a bad one is refused there
(``ValueError`` or ``TypeError``, naming the agent) and the same agent acts again.
Observations are fresh arrays: writing into one changes neither the env nor
``state()``.
An unknown constructor keyword is a ``TypeError``.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils import wrappers
from pettingzoo.utils.conversions import parallel_to_aec_wrapper

from .actions import action_to_power, check_actions, checked_power
from .config import ScenarioConfig
from .env_args import build_config, check_positive_int, check_render_mode, document, resolve_predictor
from .observation import NodeObserver, global_state, node_space, state_space
from .render import RenderingMixin
from .simulator import CovertSimulator
from .validation import check_bool

ENV_KEYWORDS = ("preset", "config", "predictor", "max_cycles", "render_mode", "warden_feedback", "backend")


class CovertParallelEnv(RenderingMixin, ParallelEnv):
    """Covert communication under UAV surveillance, one agent per ground node.

    The model, the keywords and the reward are :class:`covert_env.CovertCommEnv`'s;
    actions, observations, ``state()`` and the AEC form are in the module docstring
    (``help(covert_env.pettingzoo_env)``). ``max_cycles`` (default 800) steps, then every
    agent is truncated.

    ## Presets (``preset=``, default ``"paper"``)

    PRESET_LIST

    ## Info (one dict per agent, equal values, separate objects)

    INFO_CONTRACT
    """

    metadata = {"render_modes": ["human", "rgb_array"], "name": "covert_comm_v0", "is_parallelizable": True, "render_fps": 10}

    def __init__(
        self,
        preset: str = "paper",
        config: ScenarioConfig | None = None,
        predictor: Any = "constant_velocity",
        max_cycles: int = 800,
        render_mode: str | None = None,
        warden_feedback: bool = False,
        backend: str | None = None,
        **overrides: Any,
    ):
        self.config = build_config(type(self).__name__, preset, config, overrides, ENV_KEYWORDS)
        self.max_cycles = check_positive_int("max_cycles", max_cycles)
        self.warden_feedback = check_bool("warden_feedback", warden_feedback)
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        self.sim = CovertSimulator(self.config, resolve_predictor(predictor, self.config), num_envs=1, backend=backend)
        N = self.config.ground.num_nodes
        self.possible_agents = [f"node_{i}" for i in range(N)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._obs_space = node_space(self.config, self.warden_feedback)
        self._act_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.state_space = state_space(self.config, self.warden_feedback)
        self._renderer = None
        self._observer = NodeObserver(self.config, self.warden_feedback)
        self._np_random: np.random.Generator | None = None
        self._rows: np.ndarray | None = None
        self._array_keys: list[str] | None = None  # the info's array values (the same keys every step)

    @property
    def np_random(self) -> np.random.Generator:
        """The episode generator (seeded by ``reset(seed=...)``; fresh entropy if never seeded)."""
        if self._np_random is None:
            self._np_random, _ = seeding.np_random()
        return self._np_random

    @np_random.setter
    def np_random(self, value: np.random.Generator) -> None:
        self._np_random = value

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> spaces.Box:
        self._check_agent(agent)
        return self._obs_space

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Box:
        self._check_agent(agent)
        return self._act_space

    def _check_agent(self, agent: str) -> None:
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents[0]}..{self.possible_agents[-1]}")

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        # ``options`` is ignored (PettingZoo's API test passes arbitrary ones); configuration goes to the constructor.
        if seed is not None:
            self._np_random, _ = seeding.np_random(seed)
        self.sim.reset([self.np_random])
        self.agents = list(self.possible_agents)
        self.num_cycles = 0
        obs = self._observe()
        infos = self._infos()
        if self.render_mode == "human":
            self.render()
        return obs, infos

    def step(self, actions: dict[str, Any]):
        if not self.agents:  # the episode has ended: nothing acts, as in PettingZoo's own envs
            return {}, {}, {}, {}, {}
        self.sim.step(self._powers(actions)[None])
        self.num_cycles += 1
        obs = self._observe()
        reward = float(self.sim.reward[0])
        truncated = self.num_cycles >= self.max_cycles
        agents = self.agents
        rewards = dict.fromkeys(agents, reward)
        terminations = dict.fromkeys(agents, False)
        truncations = dict.fromkeys(agents, truncated)
        infos = self._infos()
        if truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def _powers(self, actions: dict[str, Any]) -> np.ndarray:
        """The (N,) powers (W) from a dict of per-agent actions, checked: the usual input (every
        agent, in order, one-number float arrays) in one kernel call."""
        if (type(actions) is dict and len(self.agents) == len(self.possible_agents)
                and actions.keys() == self._index.keys()):
            values = [actions[agent] for agent in self.agents]
            if _one_number_arrays(values):
                try:
                    return checked_power(np.concatenate(values), (len(values),), self.config, name="actions",
                                         backend=self.sim.backend)
                except ValueError:  # a bad entry is named by the checks below
                    pass
        return action_to_power(self._check(actions), self.config)

    def _check(self, actions: dict[str, Any]) -> np.ndarray:
        """The (N,) action vector from a dict of per-agent actions, checked."""
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict of agent -> action, got {type(actions).__name__}")
        every = len(self.agents) == len(self.possible_agents)
        if not (every and actions.keys() == self._index.keys()):  # the usual case: one comparison
            missing = [a for a in self.agents if a not in actions]
            if missing:
                raise ValueError(f"actions missing for agent(s) {missing}")
            unknown = [a for a in actions if a not in self._index]
            if unknown:
                raise ValueError(f"actions given for unknown agent(s) {unknown}; agents are {self.possible_agents[0]}..{self.possible_agents[-1]}")
        raw = np.empty(len(self.possible_agents))
        values = [actions[agent] for agent in self.agents]
        if _one_number_arrays(values):
            try:  # the usual input, checked as one vector; a bad entry is named by the loop below
                checked = check_actions(np.concatenate(values), (len(values),), name="actions")
                if every:  # self.agents is possible_agents, in order
                    return checked
                raw[[self._index[agent] for agent in self.agents]] = checked
                return raw
            except ValueError:
                pass
        for agent in self.agents:
            raw[self._index[agent]] = self.check_agent_action(agent, actions[agent])[0]
        return raw

    def check_agent_action(self, agent: str, value: Any) -> np.ndarray:
        """One agent's action checked (one number, finite) and clipped to [-1, 1], as (1,) float64."""
        try:
            shape = np.shape(value) if not isinstance(value, (list, tuple)) else (len(value),)
        except ValueError:  # ragged nesting
            shape = None
        if shape not in ((), (1,)):
            raise ValueError(f"action of {agent} must be one number (shape (1,)), got {value!r} (shape {shape})")
        return check_actions(np.reshape(value, (1,)) if shape == () else value, (1,), name=f"action of {agent}")

    def _observe(self) -> dict[str, np.ndarray]:
        # the observations are a copy: writing into one changes neither the env nor state()
        self._rows = self._observer.observe(self.sim, 0)
        return dict(zip(self.possible_agents, self._rows.copy()))

    def _infos(self) -> dict[str, dict[str, Any]]:
        info = self.sim.info(0)
        if self._array_keys is None:
            self._array_keys = [key for key, value in info.items() if isinstance(value, np.ndarray)]
        for key in self._array_keys:  # the agents' dicts share these arrays: none may change them
            info[key].setflags(write=False)
        copy = info.copy
        return {a: copy() for a in self.agents}

    def state(self) -> np.ndarray:
        if self._rows is None:
            raise RuntimeError("state() called before reset(); call reset() first")
        return global_state(self.sim, self._rows[None])[0]


CovertParallelEnv.__doc__ = document(CovertParallelEnv.__doc__)  # the presets and the info contract


def _one_number_arrays(values: list[Any]) -> bool:
    """Whether every value is a plain numeric array of shape (1,)."""
    for value in values:
        if type(value) is not np.ndarray or value.shape != (1,) or value.dtype.kind not in "iuf":
            return False
    return True


class _AECWrapper(parallel_to_aec_wrapper):
    """PettingZoo's parallel-to-AEC conversion with its dead-agent rule as a clear error: a
    truncated agent must be stepped with ``None``; anything else raises and changes nothing."""

    def step(self, action):
        agent = self.agent_selection
        if self.terminations.get(agent) or self.truncations.get(agent):
            if action is not None:
                raise ValueError(
                    f"{agent} is done (terminated or truncated): the only valid action is None, got {action!r}"
                )
        elif agent is not None:  # checked at the agent's own turn: a bad action is refused before it is kept
            action = self.env.check_agent_action(agent, action)
        super().step(action)


def parallel_env(**kwargs: Any) -> CovertParallelEnv:
    """The PettingZoo parallel environment; keyword arguments as :class:`CovertParallelEnv`."""
    return CovertParallelEnv(**kwargs)


def raw_env(**kwargs: Any):
    """The AEC form without PettingZoo's checking wrappers."""
    return _AECWrapper(CovertParallelEnv(**kwargs))


def env(**kwargs: Any):
    """The AEC form, with PettingZoo's order-enforcing wrapper."""
    return wrappers.OrderEnforcingWrapper(_AECWrapper(CovertParallelEnv(**kwargs)))
