"""A trained Stable-Baselines3 PPO policy as a controller.

The policy sees a fixed, normalised vector built from the central unit's Dict
observation (:func:`rl_features`) and acts as a *correction* to the per-node
closed form: ``a = clip(required_action + residual_scale * u, -1, 1)`` with
``u`` in [-1, 1] the network's output (:func:`to_env_action`;
``residual_scale = 0`` means ``a = u``, plain absolute actions). The same
preprocessing is applied in training (:class:`RLEnvWrapper`) and at run time
(:class:`RLPolicy`), and every feature is relative (dB over P_det, km, action
units), so a policy runs on any scenario with the same N and L.

Features (float32, size N + L*N + L + 2 + 3L):

====================  =======  ===============================================
block                 width    meaning
====================  =======  ===============================================
required_action       N        per-node closed form tau_n(C), action units
contribution_db/10    L*N      power at forecast UAV l if node n sends tau_n(C), dB over P_det / 10, clipped [-6, 2]
closed_form_ratio     L        log10 of the aggregate at UAV l under the closed form / P_det, clipped [-6, 2]
forecast_age          1        steps since sensing / sensing_interval
last_rx_ratio_log10   1        last step's max_l R_l / P_det, log10 / 6
uav_forecast_km       3L       forecast UAV positions relative to the centre, km
====================  =======  ===============================================

Shipped policy ``baselines/models/ppo_covert.zip``: trained on the paper preset
with the constant-velocity forecaster (not the oracle), one torch thread, by::

    python -m covert_uav.cli train-rl --preset paper --predictor constant_velocity \
        --timesteps 600000 --n-envs 8 --seed 0 --learning-rate 1e-3 --log-std-init -1.5 \
        --out baselines/models/ppo_covert.zip --log-dir outputs/train-rl/tb --checkpoint-every 50000

(8 min 46 s wall clock). Evaluated by ``python -m covert_uav.cli eval-rl
--preset paper --seeds 10`` (seeds 1000..1009, 800 steps, constant-velocity
forecaster): detection rate 0, link satisfaction 1.000, mean reward 0.9994,
mean power 0.60 mW, max rx_ratio 0.99; the per-node closed form gives 0,
1.000, 0.9997, 0.26 mW, 0.47. It is not better than the closed form, which
is optimal here (DESIGN.md section 6), and it does not transfer to the
"hard" preset (detection rate 0.68 against the closed form's 0.14).

Usage::

    policy = RLPolicy.load_default(config)
    action, _ = policy.predict(obs, deterministic=True)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from covert_env.actions import action_to_power
from covert_env.config import ScenarioConfig

from .base import Controller

#: the policy shipped with the project
DEFAULT_MODEL_PATH = Path(__file__).resolve().parent / "models" / "ppo_covert.zip"
#: version of the feature layout; a model trained on another layout is refused
FEATURE_VERSION = 1
#: name of the metadata attribute saved inside the SB3 zip
META_ATTR = "covert_rl"

_CLIP_LOG_RATIO = (-6.0, 2.0)


def feature_size(config: ScenarioConfig) -> int:
    N, L = config.ground.num_nodes, config.uav.num_uavs
    return N + L * N + L + 2 + 3 * L


def feature_space(config: ScenarioConfig) -> spaces.Box:
    return spaces.Box(-10.0, 10.0, (feature_size(config),), np.float32)


def rl_features(obs: Mapping[str, np.ndarray], config: ScenarioConfig) -> np.ndarray:
    """The policy's input vector from one Dict observation (see the module table)."""
    pmax_dbm = 10.0 * np.log10(config.ground.max_power_w) + 30.0
    pdet_dbm = 10.0 * np.log10(config.detection.detection_threshold_w) + 30.0
    req_dbm = np.minimum(np.asarray(obs["required_power_dbm"], dtype=float), pmax_dbm)
    contrib_db = req_dbm[None, :] + np.asarray(obs["uav_gain_db"], dtype=float) - pdet_dbm  # (L, N)
    contrib_log = np.clip(contrib_db / 10.0, *_CLIP_LOG_RATIO)
    ratio = np.log10(np.maximum((10.0 ** (contrib_db / 10.0)).sum(axis=1), 1e-12))
    parts = [
        np.asarray(obs["required_action"], dtype=float),
        contrib_log.reshape(-1),
        np.clip(ratio, *_CLIP_LOG_RATIO),
        np.asarray(obs["forecast_age"], dtype=float).reshape(-1),
        np.asarray(obs["last_rx_ratio_log10"], dtype=float).reshape(-1) / 6.0,
        np.clip(np.asarray(obs["uav_forecast"], dtype=float).reshape(-1) / 1000.0, -10.0, 10.0),
    ]
    return np.concatenate(parts).astype(np.float32)


def to_env_action(policy_action: np.ndarray, obs: Mapping[str, np.ndarray], residual_scale: float) -> np.ndarray:
    """The env's action from the network's output ``u``: a correction to the closed form."""
    u = np.clip(np.asarray(policy_action, dtype=float).reshape(-1), -1.0, 1.0)
    if residual_scale == 0.0:
        return u.astype(np.float32)
    a = np.asarray(obs["required_action"], dtype=float) + residual_scale * u
    return np.clip(a, -1.0, 1.0).astype(np.float32)


class RLEnvWrapper(gym.Wrapper):
    """CovertComm-v0 as PPO sees it: feature vector in, correction to the closed form out."""

    def __init__(self, env: gym.Env, residual_scale: float = 0.5):
        super().__init__(env)
        if not (isinstance(residual_scale, (int, float)) and 0.0 <= residual_scale <= 2.0):
            raise ValueError(f"residual_scale must be a number in [0, 2], got {residual_scale!r}")
        self.residual_scale = float(residual_scale)
        self.config = env.unwrapped.config
        self.observation_space = feature_space(self.config)
        self.action_space = spaces.Box(-1.0, 1.0, (self.config.ground.num_nodes,), np.float32)
        self._last_obs: Mapping[str, np.ndarray] | None = None

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._last_obs = obs
        return rl_features(obs, self.config), info

    def step(self, action: np.ndarray):
        if self._last_obs is None:
            raise RuntimeError("call reset() before step()")
        a = to_env_action(action, self._last_obs, self.residual_scale)
        obs, reward, terminated, truncated, info = self.env.step(a)
        self._last_obs = obs
        return rl_features(obs, self.config), reward, terminated, truncated, info


def model_metadata(config: ScenarioConfig, residual_scale: float, **extra: Any) -> dict[str, Any]:
    """What is saved with a model so that a wrong scenario can be refused on load."""
    return {
        "feature_version": FEATURE_VERSION,
        "num_nodes": config.ground.num_nodes,
        "num_uavs": config.uav.num_uavs,
        "residual_scale": float(residual_scale),
        **extra,
    }


def load_model(path: str | Path):
    """Load an SB3 PPO zip; missing or unreadable files raise errors naming the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"RL policy file {str(path)!r} not found; train one with `covert-uav train-rl --out {path}`"
        )
    from stable_baselines3 import PPO

    try:
        model = PPO.load(str(path), device="cpu")
    except Exception as err:  # SB3 raises zipfile, pickle, json or torch errors on a bad file
        raise ValueError(f"RL policy file {str(path)!r} could not be loaded as an SB3 PPO model: {err}") from err
    return model


class RLPolicy(Controller):
    """A trained PPO policy (SB3) behind the controller interface.

    ``path``: an SB3 PPO zip written by ``covert-uav train-rl`` (default: the
    shipped ``baselines/models/ppo_covert.zip``) or an already loaded
    ``model``. A policy trained for another N or L is refused with an error
    naming both.
    """

    name = "rl"

    def __init__(self, config: ScenarioConfig, path: str | Path | None = None, model: Any = None):
        super().__init__(config)
        if model is not None and path is not None:
            raise ValueError(f"give either path or model, not both; got path={str(path)!r} and a model")
        self.path = Path(path) if path is not None else (None if model is not None else DEFAULT_MODEL_PATH)
        self.model = model if model is not None else load_model(self.path)
        self.meta = self._check_model(self.model)
        self.residual_scale = float(self.meta["residual_scale"])

    @classmethod
    def load_default(cls, config: ScenarioConfig, **options: Any) -> "RLPolicy":
        """The shipped policy, ``baselines/models/ppo_covert.zip``."""
        return cls(config, path=DEFAULT_MODEL_PATH, **options)

    def _check_model(self, model: Any) -> dict[str, Any]:
        where = f"RL policy {str(self.path)!r}" if self.path is not None else "the RL model"
        meta = getattr(model, META_ATTR, None)
        if not isinstance(meta, dict) or "num_nodes" not in meta:
            raise ValueError(f"{where} has no covert-uav metadata ({META_ATTR!r}); was it written by `covert-uav train-rl`?")
        if meta.get("multi_agent"):
            raise ValueError(f"{where} is a multi-agent (per-node) policy; RLPolicy runs central-unit policies only")
        if meta.get("feature_version") != FEATURE_VERSION:
            raise ValueError(
                f"{where} uses feature_version={meta.get('feature_version')!r}, this code expects {FEATURE_VERSION}; retrain it"
            )
        N, L = self.config.ground.num_nodes, self.config.uav.num_uavs
        if meta["num_nodes"] != N:
            raise ValueError(
                f"{where} was trained for N={meta['num_nodes']} ground nodes, but the scenario has num_nodes={N}; "
                f"train a policy for N={N} with `covert-uav train-rl --num-nodes {N}`"
            )
        if meta.get("num_uavs") != L:
            raise ValueError(
                f"{where} was trained for L={meta.get('num_uavs')} UAVs, but the scenario has num_uavs={L}"
            )
        if tuple(model.observation_space.shape) != (feature_size(self.config),):
            raise ValueError(
                f"{where} expects observations of shape {tuple(model.observation_space.shape)}, "
                f"this scenario gives {(feature_size(self.config),)}"
            )
        return meta

    def predict(
        self,
        observation: Mapping[str, np.ndarray],
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """SB3-style: (action (N,) float32 in [-1, 1], None)."""
        obs = self.check_observation(observation)
        u, _ = self.model.predict(rl_features(obs, self.config), deterministic=deterministic)
        return to_env_action(u, obs, self.residual_scale), None

    def powers(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        action, _ = self.predict(obs)
        return action_to_power(action.astype(float), self.config)

    def __repr__(self) -> str:
        return f"RLPolicy(path={str(self.path)!r}, N={self.meta['num_nodes']}, residual_scale={self.residual_scale})"
