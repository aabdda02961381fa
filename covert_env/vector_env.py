"""A native vector environment: B central units stepped together in numpy.

``gymnasium.make_vec("covert_env:CovertComm-v0", num_envs=B)`` builds this
class (the id's ``vector_entry_point``). Sub-environment i is exactly
:class:`covert_env.CovertCommEnv` reset with seed ``seed + i``: the same
layouts, fading, flights, observations, rewards and info values; only the
step of all B is one set of numpy calls over (B, N, N) arrays instead of B
sets, which is where a single environment spends its time.

All sub-environments share the clock: none terminates, all are truncated
together after ``max_episode_steps``, and, as Gymnasium's default
``NEXT_STEP`` autoreset says, the following ``step`` resets them all (its
actions are ignored, its rewards are 0). Infos hold the info contract of the
single environment as arrays with a leading B axis, each with its ``_key``
mask. Rendering is not offered: render one :class:`CovertCommEnv`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import VectorEnv
from gymnasium.vector.utils import batch_space

from . import channel
from .actions import action_to_power
from .config import ScenarioConfig, make_config
from .observation import central_blocks, central_space, log_ratio
from .simulator import CovertSimulator, resolve_predictor, reward

try:  # gymnasium >= 1.1
    from gymnasium.vector import AutoresetMode

    _METADATA = {"autoreset_mode": AutoresetMode.NEXT_STEP}
except ImportError:  # pragma: no cover
    _METADATA = {}

INFO_KEYS = ("uav_positions", "node_positions", "tx_power", "received_power", "rx_ratio",
             "detected", "out_links", "connected", "link_satisfaction", "steps_since_sensing")


class CovertCommVectorEnv(VectorEnv):
    """``num_envs`` copies of ``CovertComm-v0`` stepped as one batch.

    Arguments as :class:`covert_env.CovertCommEnv` (``preset``, ``config``,
    ``predictor``, any configuration field), plus ``num_envs`` and
    ``max_episode_steps`` (default 800). Actions: (B, N) in [-1, 1]. The
    observation is the single env's Dict with a leading B axis.
    """

    metadata = {**_METADATA, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 8,
        preset: str = "paper",
        config: ScenarioConfig | None = None,
        predictor: Any = "constant_velocity",
        max_episode_steps: int | None = 800,
        render_mode: str | None = None,
        **overrides: Any,
    ):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if max_episode_steps is not None and (isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, (int, np.integer)) or max_episode_steps < 1):
            raise ValueError(f"max_episode_steps must be a positive integer or None, got {max_episode_steps!r}")
        if render_mode is not None:
            raise ValueError(f"the vector environment does not render (render_mode={render_mode!r}); render one CovertCommEnv")
        self.config = make_config(config if config is not None else preset, **overrides)
        self.num_envs = int(num_envs)
        self.max_episode_steps = max_episode_steps
        self.render_mode = None
        shared = resolve_predictor(predictor)  # one model for all sub-environments
        self.sims = [CovertSimulator(self.config, shared) for _ in range(self.num_envs)]
        N = self.config.ground.num_nodes
        self.single_action_space = spaces.Box(-1.0, 1.0, (N,), np.float32)
        self.single_observation_space = central_space(self.config)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._needs_reset = True
        self._seed_next: int | None = None

    # ------------------------------------------------------------------ reset
    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        if options:
            raise ValueError(f"reset options are not supported, got {sorted(options)}; pass configuration to the constructor")
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed must be an int or a list of num_envs={self.num_envs} seeds, got {len(seeds)}")
        if seed is not None or not hasattr(self, "_rngs"):
            self._rngs = [np.random.default_rng(s) for s in seeds]
        for sim, rng in zip(self.sims, self._rngs):
            sim.reset(rng)
        self._stack_windows()
        self.steps = 0
        self._needs_reset = False
        zeros = np.zeros((self.num_envs, self.config.ground.num_nodes))
        self._last = {
            "uav_positions": np.stack([sim.uav_positions for sim in self.sims]), "tx_power": zeros, "out_links": zeros.astype(int), "received_power": np.zeros((self.num_envs, self.config.uav.num_uavs)),
            "rx_ratio": np.zeros(self.num_envs), "detected": np.zeros(self.num_envs, bool),
            "connected": np.zeros(self.num_envs, bool), "link_satisfaction": np.zeros(self.num_envs),
        }
        return self._observe(), self._infos()

    # ------------------------------------------------------------------- step
    def step(self, actions: np.ndarray):
        if self._needs_reset:  # NEXT_STEP autoreset: this step only resets
            obs, infos = self.reset()
            zeros = np.zeros(self.num_envs, dtype=bool)
            return obs, np.zeros(self.num_envs), zeros, zeros.copy(), infos
        cfg = self.config
        B, N = self.num_envs, cfg.ground.num_nodes
        a = np.asarray(actions, dtype=float)
        if a.shape != (B, N):
            raise ValueError(f"actions must have shape (num_envs, N) = ({B}, {N}), got {a.shape}")
        if not np.isfinite(a.sum()):
            bad = np.argwhere(~np.isfinite(a))[0].tolist()
            raise ValueError(f"actions must be finite; got {a[tuple(bad)]} at (env, node) {bad}")
        power = action_to_power(np.minimum(np.maximum(a, -1.0), 1.0), cfg)

        j = self.sims[0].t - self.sims[0].sensed_at  # the clock is shared
        reach = power[:, :, None] >= self._threshold[:, j]
        out_links = reach.sum(axis=2)
        satisfied = np.count_nonzero(out_links >= cfg.ground.required_links, axis=1)
        two_way = reach & reach.transpose(0, 2, 1)
        received, rx_ratio, detected = channel.detection(cfg, self._gain[:, j], power)
        connected = batched_is_connected(two_way)
        self._last = {
            "uav_positions": self._uav[:, j], "tx_power": power, "out_links": out_links, "received_power": received,
            "rx_ratio": rx_ratio, "detected": detected, "connected": connected, "link_satisfaction": satisfied / N,
        }
        sensed = [sim.advance() for sim in self.sims]  # the clocks are shared: all sense together
        if sensed[0]:
            self._stack_windows()
        rewards = reward(cfg, satisfied, detected, power.sum(axis=1))
        self.steps += 1
        truncated = self.max_episode_steps is not None and self.steps >= self.max_episode_steps
        self._needs_reset = truncated
        terminations = np.zeros(B, dtype=bool)
        truncations = np.full(B, truncated)
        return self._observe(), rewards, terminations, truncations, self._infos()

    # ---------------------------------------------------------------- helpers
    def _stack_windows(self) -> None:
        """Stack every sub-environment's window and observation blocks (once per window)."""
        windows = [sim.window for sim in self.sims]
        self._threshold = np.stack([w.threshold for w in windows])
        self._gain = np.stack([w.gain for w in windows])
        self._uav = np.stack([w.uav_positions for w in windows])
        blocks, node_xy = zip(*(central_blocks(sim) for sim in self.sims))
        self._blocks = {k: np.stack([b[k] for b in blocks]) for k in blocks[0]}
        self._node_xy = np.stack(node_xy)
        self._nodes = np.stack([sim.node_positions for sim in self.sims])

    def _observe(self) -> dict[str, np.ndarray]:
        sim = self.sims[0]
        j = sim.t - sim.sensed_at
        obs = {key: block[:, j] for key, block in self._blocks.items()}
        obs["node_xy"] = self._node_xy.copy()
        obs["last_rx_ratio_log10"] = np.array([[log_ratio(x)] for x in self._last["rx_ratio"]], dtype=np.float32)
        return obs

    def _infos(self) -> dict[str, Any]:
        sim = self.sims[0]
        infos: dict[str, Any] = {
            "node_positions": self._nodes.copy(),
            **{k: np.array(v) for k, v in self._last.items()},
            "steps_since_sensing": np.full(self.num_envs, sim.t - sim.sensed_at),
        }
        for key in list(infos):
            infos[f"_{key}"] = np.ones(self.num_envs, dtype=bool)
        return infos


def batched_is_connected(adjacency: np.ndarray) -> np.ndarray:
    """:func:`covert_env.channel.is_connected` for a stack of graphs (B, N, N) -> (B,) bool."""
    B, n, _ = adjacency.shape
    a = adjacency.astype(np.float32)
    reached = a[:, 0, :].copy()
    reached[:, 0] = 1.0
    count = np.count_nonzero(reached, axis=1)
    while True:
        grown = np.matmul(reached[:, None, :], a)[:, 0, :]
        grown += reached
        new_count = np.count_nonzero(grown, axis=1)
        if (new_count == count).all():
            return count == n
        reached, count = np.minimum(grown, 1.0, out=grown), new_count
