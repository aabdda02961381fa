"""The central unit's learned gate (controller ``rl_gate``, formerly ``rl``) and the checks on policy files.

A per-node network with shared weights (:mod:`baselines.rl_features`) reads
one row per node built from the central Dict observation and gates the
per-node closed form: keep tau_n(C) or stay silent. Trained by
:mod:`baselines.rl_training` (``covert-uav train-rl``).

One policy per preset ships under ``baselines/models/``:
``ppo_<preset>.zip`` (GKAE forecasts in the observation, the pairing the
benchmark runs) and, for the hard presets, ``ppo_<preset>_last_seen.zip``
(the same training with ``last_seen`` positions: what the forecast is worth
to the policy). Each zip has a JSON copy of its metadata beside it (preset,
predictor, steps, seed, wall time, the command). ``RLPolicy(config)`` picks
the file for the config's preset.

Every policy file is checked on load (:func:`load_policy`): it must hold a
PPO model (an A2C or SAC zip is refused, whatever its metadata says), carry
this project's metadata with the right controller kind and feature layout,
weights that match the digest stored with them, and be trained for this
scenario (same N and L always; the same scenario fields unless
``check_scenario=False``). Every failure is a ValueError naming the file and
the mismatch.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from covert_env.actions import action_to_power
from covert_env.config import PRESETS, ScenarioConfig, make_config

from .base import Controller
from .rl_features import FEATURE_VERSION, central_row_size, central_rows, gate_action

MODELS_DIR = Path(__file__).resolve().parent / "models"
META_ATTR = "covert_rl"
#: attributes only PPO saves in an SB3 zip (A2C, SAC, TD3, DQN lack some of them)
_PPO_KEYS = ("n_epochs", "clip_range", "batch_size", "target_kl")
#: scenario fields that do not change what a policy faces (the reward is for training only)
_IGNORED_FIELDS = ("detection_penalty", "satisfaction_reward", "power_penalty")


def policy_path(preset: str, kind: str = "central", predictor: str = "gkae") -> Path:
    """The shipped file for a preset: ppo_<preset>.zip, ppo_shared_<preset>.zip, + _<predictor> unless gkae."""
    stem = ("ppo_" if kind == "central" else "ppo_shared_") + preset
    if predictor != "gkae":
        stem += f"_{predictor}"
    return MODELS_DIR / f"{stem}.zip"


def shipped_presets(kind: str = "central", predictor: str = "gkae") -> list[str]:
    return [p for p in sorted(PRESETS) if policy_path(p, kind, predictor).is_file()]


def preset_of(config: ScenarioConfig) -> str | None:
    """The preset whose configuration equals ``config``, or None."""
    flat = config.to_dict()
    for name in PRESETS:
        if make_config(name).to_dict() == flat:
            return name
    return None


def resolve_path(config: ScenarioConfig, path: str | Path | None, preset: str | None, kind: str,
                 predictor: str) -> Path:
    """``path`` if given, else the shipped file for ``preset`` (or the config's own preset)."""
    if path is not None:
        return Path(path)
    preset = preset if preset is not None else preset_of(config)
    if preset is None:
        raise ValueError(
            "this scenario matches no preset, so no shipped policy can be picked for it; pass path= "
            "(a file written by `covert-uav train-rl`) or preset="
        )
    found = policy_path(preset, kind, predictor)
    if not found.is_file():
        raise FileNotFoundError(
            f"no shipped {kind} policy for preset {preset!r} with predictor {predictor!r} ({str(found)!r}); "
            f"shipped for: {shipped_presets(kind, predictor)}; train one with `covert-uav train-rl --preset {preset}`"
        )
    return found


def _zip_data(path: Path) -> dict[str, Any]:
    try:
        with zipfile.ZipFile(path) as z:
            return json.loads(z.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError, OSError) as err:
        raise ValueError(f"RL policy file {str(path)!r} is not a Stable-Baselines3 model zip: {err}") from None


def load_policy(path: str | Path, kind: str) -> tuple[Any, dict[str, Any]]:
    """Load and check a policy file of ``kind`` ("central" or "shared"); returns (model, metadata)."""
    path = Path(path)
    where = f"RL policy file {str(path)!r}"
    if not path.is_file():
        raise FileNotFoundError(f"{where} not found; train one with `covert-uav train-rl --out {path}`")
    data = _zip_data(path)
    missing = [k for k in _PPO_KEYS if k not in data]
    if missing:
        raise ValueError(f"{where} does not hold a PPO model (no {missing} in its data; an A2C, SAC or other "
                         f"algorithm's zip?); this controller runs PPO policies only")
    meta = data.get(META_ATTR)
    if not isinstance(meta, dict) or "num_nodes" not in meta:
        raise ValueError(f"{where} has no covert-uav metadata ({META_ATTR!r}); was it written by `covert-uav train-rl`?")
    if meta.get("algorithm") != "PPO":
        raise ValueError(f"{where}: its metadata says algorithm={meta.get('algorithm')!r}, expected 'PPO'")
    if meta.get("feature_version") != FEATURE_VERSION:
        raise ValueError(f"{where} uses feature_version={meta.get('feature_version')!r}, this code expects "
                         f"{FEATURE_VERSION}; retrain it with `covert-uav train-rl`")
    if meta.get("kind") != kind:
        want = {"central": "rl_gate (central unit)", "shared": "rl_gate_shared (one policy per node)"}
        raise ValueError(f"{where} is a {want.get(meta.get('kind'), repr(meta.get('kind')))} policy, "
                         f"but this controller runs {want[kind]} policies")
    from stable_baselines3 import PPO

    try:
        model = PPO.load(str(path), device="cpu")
    except Exception as err:  # SB3 raises zipfile, pickle, json or torch errors on a bad file
        raise ValueError(f"{where} could not be loaded as an SB3 PPO model: {err}") from err
    from .rl_training import weights_digest

    digest = weights_digest(model)
    if meta.get("weights_sha256") != digest:
        raise ValueError(f"{where}: its weights do not match the digest stored with them "
                         f"({meta.get('weights_sha256')!r} stored, {digest!r} found); the file is corrupted or edited")
    import torch

    if not all(torch.isfinite(t).all() for t in model.policy.state_dict().values()):
        raise ValueError(f"{where} has NaN or infinite weights")
    return model, meta


def check_policy_scenario(meta: Mapping[str, Any], config: ScenarioConfig, path: Path, preset: str | None,
                   check_fields: bool = True) -> None:
    """Refuse a policy trained for another scenario, naming the file and the mismatch."""
    where = f"RL policy file {str(path)!r}"
    N, L = config.ground.num_nodes, config.uav.num_uavs
    if meta["num_nodes"] != N:
        raise ValueError(f"{where} was trained for N={meta['num_nodes']} ground nodes, but the scenario has "
                         f"num_nodes={N}; train a policy for N={N} (`covert-uav train-rl --preset ...`)")
    if meta.get("num_uavs") != L:
        raise ValueError(f"{where} was trained for L={meta.get('num_uavs')} UAVs, but the scenario has num_uavs={L}")
    if preset is not None and meta.get("preset") != preset:
        raise ValueError(f"{where} was trained on preset {meta.get('preset')!r}, not on preset {preset!r}")
    if check_fields:
        # a field the file predates is taken at its default (new fields default to the old behaviour)
        saved = {**ScenarioConfig().to_dict(), **meta.get("scenario", {})}
        diff = {k: (saved.get(k), v) for k, v in config.to_dict().items()
                if k not in _IGNORED_FIELDS and saved.get(k) != v}
        if diff:
            shown = ", ".join(f"{k}: trained {a!r}, scenario {b!r}" for k, (a, b) in sorted(diff.items()))
            raise ValueError(f"{where} was trained for another scenario (preset {meta.get('preset')!r}): {shown}; "
                             f"pass check_scenario=False to run it there anyway")


def network_outputs(model: Any, rows: np.ndarray) -> np.ndarray:
    """The deterministic network output u for each row (..., F) -> (...)."""
    import torch

    with torch.no_grad():
        x = torch.as_tensor(rows.reshape(-1, rows.shape[-1]))
        policy = model.policy
        latent = policy.mlp_extractor.forward_actor(policy.extract_features(x, policy.pi_features_extractor))
        return policy.action_net(latent).numpy().reshape(rows.shape[:-1])


class RLPolicy(Controller):
    """The learned per-node gate behind the controller interface.

    ``path``: a policy file (default: the shipped one for ``preset``, or for
    the preset ``config`` equals); ``predictor``: which shipped variant
    ("gkae", or "last_seen" for the ablation). ``check_scenario=False`` runs a
    policy on a scenario other than its own (same N and L).
    """

    name = "rl_gate"
    kind = "central"

    def __init__(self, config: ScenarioConfig, path: str | Path | None = None, preset: str | None = None,
                 predictor: str = "gkae", check_scenario: bool = True):
        super().__init__(config)
        self.path = resolve_path(config, path, preset, self.kind, predictor)
        self.model, self.meta = load_policy(self.path, self.kind)
        check_policy_scenario(self.meta, config, self.path, preset, check_fields=check_scenario)
        if tuple(self.model.observation_space.shape) != (central_row_size(config),):
            raise ValueError(f"RL policy file {str(self.path)!r} expects rows of shape "
                             f"{tuple(self.model.observation_space.shape)}, this scenario gives {(central_row_size(config),)}")
        self.predictor_name = str(self.meta["predictor"])

    @classmethod
    def load_default(cls, config: ScenarioConfig, **options: Any) -> "RLPolicy":
        """The shipped policy for the config's preset."""
        return cls(config, **options)

    def predict(self, observation: Mapping[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """SB3-style: (action (N,) float32 in [-1, 1], None); always deterministic."""
        obs = self.check_observation(observation)
        u = network_outputs(self.model, central_rows(obs, self.config))
        return gate_action(u, obs["required_action"]), None

    def powers(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        action, _ = self.predict(obs)
        return action_to_power(action.astype(float), self.config)

    def __repr__(self) -> str:
        return f"RLPolicy(path={str(self.path)!r}, preset={self.meta.get('preset')!r}, predictor={self.predictor_name!r})"
