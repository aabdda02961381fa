"""Plain RL power controllers: a network that sets every node's power itself.

``rl_power`` (:class:`PowerPolicy`) acts on the central unit's observation;
``rl_power_shared`` (:class:`SharedPowerPolicy`) is one network shared by the
nodes, each acting on its own PettingZoo observation (``acts_on = "parallel"``).
Both output the env's native action, one power per node (the network's mean,
clipped to [-1, 1]); rows and network in :mod:`baselines.power_net`, trained
by :mod:`baselines.ppo_power` (``covert-uav train-rl --algo ppo``). At a
decision they use the observation only: no true UAV position, no warden-side
value (the default observation holds none).

Shipped per hard preset as ``baselines/models/rl_power_<preset>.pt`` and
``rl_power_shared_<preset>.pt`` (GKAE forecasts in the observation), each with
a JSON copy of its metadata and its learning curve (CSV) beside it.

A policy file is one ``torch.save`` payload (format, version, the metadata,
the weights, a checksum over all of them) and a SHA-256 trailer over every
byte (:mod:`predictors.learned.fileio`'s writer), so any edited or damaged
byte, member or metadata field is refused. :func:`load_power_policy` also
refuses another format or kind, unknown payload keys, NaN weights, another
feature version, and (through :func:`baselines.rl_policy.check_policy_scenario`)
a policy trained for another scenario; every refusal is a ValueError naming the file.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from covert_env.config import PRESETS, ScenarioConfig, make_config
from covert_env.observation import node_observation_size

from .base import Controller, check_scenario_config
from .predictor_record import PREDICTOR_DIGEST_KEY, predictor_digest
from .power_net import KINDS, POWER_FEATURE_VERSION, central_rows, make_net, row_size
from .rl_policy import MODELS_DIR, check_policy_scenario, preset_of

FORMAT = "covert-uav-power-policy"
FORMAT_VERSION = 1
_PAYLOAD_KEYS = {"format", "format_version", "kind", "config", "state_dict", "info", "checksum"}
CONTROLLER_NAMES = {"central": "rl_power", "shared": "rl_power_shared"}


def power_policy_path(preset: str, kind: str = "central", predictor: str = "gkae") -> Path:
    stem = CONTROLLER_NAMES[kind] + "_" + preset + ("" if predictor == "gkae" else f"_{predictor}")
    return MODELS_DIR / f"{stem}.pt"


def shipped_power_presets(kind: str = "central", predictor: str = "gkae") -> list[str]:
    return [p for p in sorted(PRESETS) if power_policy_path(p, kind, predictor).is_file()]


def policy_metadata(spec: Any, command: str, **extra: Any) -> dict[str, Any]:
    """What a policy file carries so that a wrong kind, layout or scenario is refused."""
    import torch

    config = make_config(spec.preset)
    return {
        "algorithm": "PPO", "engine": "torch", "controller": CONTROLLER_NAMES[spec.kind], "kind": spec.kind,
        "feature_version": POWER_FEATURE_VERSION, "preset": spec.preset, "predictor": spec.predictor,
        PREDICTOR_DIGEST_KEY: predictor_digest(spec.predictor, config), "scenario": config.to_dict(), "num_nodes": config.ground.num_nodes, "num_uavs": config.uav.num_uavs,
        "row_size": row_size(config, spec.kind), "hidden": spec.hidden, "seed": spec.seed,
        "spec": dataclasses.asdict(spec), "command": command, "torch": str(torch.__version__), **extra,
    }


def start_record(path: str | Path, meta: Mapping[str, Any]) -> dict[str, Any]:
    """What a run started from another policy file (``init_from``) records of it: the file's
    digest, budget and command, the whole chain's budget, and its held-out curve (the evaluated
    rows of the CSV beside it, if there), so the budget and curve stay stated once it is replaced."""
    import csv
    import hashlib

    path = Path(path)
    rows = []
    if path.with_suffix(".csv").is_file():
        with open(path.with_suffix(".csv")) as f:
            rows = [{k: float(r[k]) for k in ("env_steps", "cpu_s", "wall_s", "eval_reward", "eval_detection_rate",
                                              "eval_link_satisfaction")} for r in csv.DictReader(f) if r.get("eval_reward")]
    return {"file": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest(), "command": meta.get("command"),
            "env_steps": meta.get("env_steps"), "cpu_s": meta.get("cpu_s"), "wall_s": meta.get("wall_s"),
            "total_env_steps": meta.get("total_env_steps", meta.get("env_steps")),
            "total_cpu_s": meta.get("total_cpu_s", meta.get("cpu_s")), "curve": rows}


def save_power_policy(path: str | Path, net: Any, meta: dict[str, Any]) -> None:
    """The policy file (checked format, atomic) and a JSON copy of its metadata beside it."""
    import json

    from predictors.learned.fileio import atomic_write, check_finite, checksum, write_payload

    path = Path(path)
    state = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
    check_finite(state, path)
    settings = {"row_size": int(meta["row_size"]), "hidden": int(meta["hidden"])}
    write_payload({"format": FORMAT, "format_version": FORMAT_VERSION, "kind": meta["kind"], "config": settings,
                   "state_dict": state, "info": meta, "checksum": checksum(meta["kind"], settings, state, meta)}, path)
    text = json.dumps(meta, indent=2, sort_keys=True).encode()
    atomic_write(path.with_suffix(".json"), lambda f: f.write(text))


def read_kind(path: str | Path) -> Any:
    """The ``kind`` a power policy file says it holds (after its integrity check), or None."""
    from predictors.learned.fileio import read_payload

    payload = read_payload(Path(path))
    return payload.get("kind") if isinstance(payload, dict) else None


def load_power_policy(path: str | Path, kind: str) -> tuple[Any, dict[str, Any]]:
    """Read, check and build a policy file of ``kind``: (network in eval mode, metadata)."""
    from predictors.learned.fileio import checksum, check_finite, load_state, read_payload

    path = Path(path)
    where = f"RL power policy file {str(path)!r}"
    if not path.is_file():
        raise FileNotFoundError(f"{where} not found; train one with `covert-uav train-rl --algo ppo --out {path}`")
    payload = read_payload(path)
    if not isinstance(payload, dict) or set(payload) != _PAYLOAD_KEYS:
        raise ValueError(f"{where}: not a {FORMAT} file (payload keys "
                         f"{sorted(payload) if isinstance(payload, dict) else type(payload).__name__})")
    settings, state, meta = payload["config"], payload["state_dict"], payload["info"]
    if (payload["format"], payload["format_version"]) != (FORMAT, FORMAT_VERSION):
        raise ValueError(f"{where}: format {payload['format']!r} version {payload['format_version']!r}, "
                         f"expected {FORMAT!r} version {FORMAT_VERSION}")
    if not (isinstance(settings, dict) and isinstance(meta, dict) and isinstance(state, dict)):
        raise ValueError(f"{where}: malformed (config, state_dict and info must be dicts)")
    if payload["checksum"] != checksum(payload["kind"], settings, state, meta):
        raise ValueError(f"{where}: checksum mismatch: the contents disagree with their stored checksum")
    if payload["kind"] != kind or meta.get("kind") != kind:
        want = {k: f"{v} ({'central unit' if k == 'central' else 'one policy per node'})" for k, v in CONTROLLER_NAMES.items()}
        raise ValueError(f"{where} is a {want.get(meta.get('kind'), repr(meta.get('kind')))} policy, "
                         f"but this controller runs {want[kind]} policies")
    if meta.get("feature_version") != POWER_FEATURE_VERSION:
        raise ValueError(f"{where} uses feature_version={meta.get('feature_version')!r}, this code expects "
                         f"{POWER_FEATURE_VERSION}; retrain it with `covert-uav train-rl --algo ppo`")
    check_finite(state, path)
    if settings != {"row_size": meta.get("row_size"), "hidden": meta.get("hidden")}:
        raise ValueError(f"{where}: its network settings {settings} disagree with its metadata")
    net = make_net(int(settings["row_size"]), kind, int(settings["hidden"]))
    load_state(net, state, path)
    net.eval()
    return net, meta


def _resolve(config: ScenarioConfig, path: Any, preset: str | None, kind: str, predictor: str) -> Path:
    if path is not None:
        return Path(path)
    preset = preset if preset is not None else preset_of(config)
    if preset is None:
        raise ValueError("this scenario matches no preset, so no shipped policy can be picked for it; pass path= "
                         "(a file written by `covert-uav train-rl --algo ppo`) or preset=")
    found = power_policy_path(preset, kind, predictor)
    if not found.is_file():
        raise FileNotFoundError(
            f"no shipped {CONTROLLER_NAMES[kind]} policy for preset {preset!r} with predictor {predictor!r} "
            f"({str(found)!r}); shipped for: {shipped_power_presets(kind, predictor)}; train one with "
            f"`covert-uav train-rl --algo ppo --kind {kind} --preset {preset}`")
    return found


class _PowerNetwork:
    """Loading and the network's decision, shared by both controllers."""

    kind = "central"

    def _load(self, config: ScenarioConfig, path: Any, preset: str | None, predictor: str, check_scenario: bool) -> None:
        import torch

        torch.set_num_threads(1)  # a decision is 25 rows: threads only add overhead
        self.path = _resolve(config, path, preset, self.kind, predictor)
        self.net, self.meta = load_power_policy(self.path, self.kind)
        check_policy_scenario(self.meta, config, self.path, preset, check_fields=check_scenario)
        if int(self.meta["row_size"]) != row_size(config, self.kind):
            raise ValueError(f"RL power policy file {str(self.path)!r} expects rows of {self.meta['row_size']} "
                             f"columns, this scenario gives {row_size(config, self.kind)}")
        self.predictor_name = str(self.meta["predictor"])

    def actions(self, rows: np.ndarray) -> np.ndarray:
        """(N,) float32 actions in [-1, 1] from the node rows (N, F): the network's mean."""
        import torch

        with torch.inference_mode():
            mean = self.net.act_mean(torch.from_numpy(np.ascontiguousarray(rows, dtype=np.float32)))
        return np.clip(mean.numpy(), -1.0, 1.0).astype(np.float32)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(path={str(self.path)!r}, preset={self.meta.get('preset')!r})"


class PowerPolicy(_PowerNetwork, Controller):
    """``rl_power``: the central unit's network, every node's power from the central observation.

    ``path``: a policy file (default: the shipped one for ``preset`` or for the preset the
    config equals); ``check_scenario=False`` runs it on another scenario with the same N and L."""

    name = "rl_power"
    kind = "central"

    def __init__(self, config: ScenarioConfig, path: str | Path | None = None, preset: str | None = None,
                 predictor: str = "gkae", check_scenario: bool = True):
        Controller.__init__(self, config)
        self._load(config, path, preset, predictor, check_scenario)

    def predict(self, observation: Mapping[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """SB3-style: (action (N,) float32 in [-1, 1], None); always the mean."""
        obs = self.check_observation(observation)
        return self.actions(central_rows(obs, self.config)), None

    def powers(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        from covert_env.actions import action_to_power

        return action_to_power(self.predict(obs)[0].astype(float), self.config)


class SharedPowerPolicy(_PowerNetwork):
    """``rl_power_shared``: one network, each node's power from its own PettingZoo observation."""

    name = "rl_power_shared"
    kind = "shared"
    acts_on = "parallel"

    def __init__(self, config: ScenarioConfig, path: str | Path | None = None, preset: str | None = None,
                 predictor: str = "gkae", check_scenario: bool = True):
        check_scenario_config(config)
        self.config = config
        self._load(config, path, preset, predictor, check_scenario)
        self.agents = [f"node_{i}" for i in range(config.ground.num_nodes)]
        self.last_status = None

    def predict(self, observations: Mapping[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[dict[str, np.ndarray], None]:
        """({agent: action (1,) float32}, None): each node's power from its own row."""
        if not isinstance(observations, Mapping) or set(observations) != set(self.agents):
            got = sorted(observations)[:3] if isinstance(observations, Mapping) else type(observations).__name__
            raise ValueError(f"rl_power_shared policy {str(self.path)!r} acts on the PettingZoo env's observations of "
                             f"agents node_0..node_{len(self.agents) - 1}; got {got}")
        size = node_observation_size(self.config)
        rows = np.empty((len(self.agents), size), dtype=np.float32)
        for i, agent in enumerate(self.agents):
            row = np.asarray(observations[agent], dtype=np.float32)
            if row.shape != (size,) or not np.isfinite(row).all():
                raise ValueError(f"observation of {agent} must be a finite array of shape ({size},), got shape {row.shape}")
            rows[i] = row
        a = self.actions(rows)
        return {agent: a[i : i + 1] for i, agent in enumerate(self.agents)}, None


__all__ = ["KINDS", "PowerPolicy", "SharedPowerPolicy", "load_power_policy", "power_policy_path", "save_power_policy"]
