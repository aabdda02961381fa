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

Policy files are written by :func:`save_policy` (training calls it) and
checked on load (:func:`load_policy`): the zip may hold only the members an
SB3 PPO file has plus :data:`DIGEST_MEMBER`, a sha256 over the names and bytes
of every other member (so every weight, the optimizer state, the SB3 data with
every hyperparameter, and every metadata field are covered: any edit made
without the package's writer is refused); the metadata may hold only the keys
in :data:`META_KEYS`. The file must hold a PPO model (an A2C or SAC zip is
refused, whatever its metadata says), carry this project's metadata with the
right controller kind and feature layout, weights that match the digest stored
with them, and be trained for this scenario (same N and L always; the same
scenario fields unless ``check_scenario=False``). Every failure is a
ValueError naming the file and the mismatch.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import zipfile
import zlib
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from covert_env.actions import action_to_power
from covert_env.config import PRESETS, ScenarioConfig, make_config

from .base import Controller
from .predictor_record import PREDICTOR_DIGEST_KEY
from .rl_features import FEATURE_VERSION, central_row_size, central_rows, gate_action

MODELS_DIR = Path(__file__).resolve().parent / "models"
META_ATTR = "covert_rl"
#: attributes only PPO saves in an SB3 zip (A2C, SAC, TD3, DQN lack some of them)
_PPO_KEYS = ("n_epochs", "clip_range", "batch_size", "target_kl")
#: scenario fields that do not change what a policy faces (the reward is for training only)
_IGNORED_FIELDS = ("detection_penalty", "satisfaction_reward", "power_penalty")
#: the zip member holding the file digest (SB3 ignores members that are not data or .pth)
DIGEST_MEMBER = "covert_rl.sha256"
#: the members an SB3 PPO zip may hold (the first two it must)
SB3_MEMBERS = ("data", "policy.pth", "policy.optimizer.pth", "pytorch_variables.pth",
               "_stable_baselines3_version", "system_info.txt")
#: the metadata keys a policy file may carry (no other is allowed); a new key goes here
META_KEYS = frozenset({
    "algorithm", "controller", "kind", "feature_version", "preset", "predictor", "scenario", "num_nodes",
    "num_uavs", "seed", "spec", "command", "stable_baselines3", "env_steps_done", "wall_s", "weights_sha256",
    PREDICTOR_DIGEST_KEY,
})
#: the keys a file may lack: those only a finished run has (a training checkpoint lacks them) and the
#: predictor file's digest (files written before it was recorded); every other key is required
OPTIONAL_META_KEYS = frozenset({"env_steps_done", "wall_s", PREDICTOR_DIGEST_KEY})


def policy_path(preset: str, kind: str = "central", predictor: str = "gkae") -> Path:
    """The shipped file for a preset: ppo_<preset>.zip, ppo_shared_<preset>.zip, + _<predictor> unless gkae."""
    stem = ("ppo_" if kind == "central" else "ppo_shared_") + preset
    if predictor != "gkae":
        stem += f"_{predictor}"
    return MODELS_DIR / f"{stem}.zip"


def train_command(preset: str, kind: str = "central", predictor: str = "gkae") -> str:
    """The ``covert-uav train-rl`` line that writes the file :func:`policy_path` looks for."""
    path = policy_path(preset, kind, predictor)
    try:
        path = path.relative_to(Path.cwd())
    except ValueError:
        pass
    return " ".join(["covert-uav train-rl --algo gate", *(["--kind shared"] if kind == "shared" else []), f"--preset {preset}",
                     *([f"--predictor {predictor}"] if predictor != "gkae" else []), f"--out {path}"])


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
            f"shipped for: {shipped_presets(kind, predictor)}; make it with `{train_command(preset, kind, predictor)}`"
        )
    return found


def _zip_data(path: Path) -> dict[str, Any]:
    """The SB3 ``data`` member of a policy file, parsed (not checked: see :func:`load_policy`)."""
    return _parse_data(_members(path.read_bytes() if path.is_file() else b"", f"RL policy file {str(path)!r}"),
                       f"RL policy file {str(path)!r}")


def _members(raw: bytes, where: str) -> dict[str, bytes]:
    """Every member of a policy zip by name, refusing a bad zip, repeated, unknown or missing members."""
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as z:
            names = z.namelist()
            members = {name: z.read(name) for name in names}
    except (zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, OSError, EOFError, ValueError, RuntimeError,
            NotImplementedError) as err:  # a bad CRC, a bad compressed stream, an encrypted member ...
        raise ValueError(f"{where} is not a Stable-Baselines3 model zip: {err}") from None
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"{where} holds the member(s) {repeated} more than once; the file is corrupted or edited")
    unknown = sorted(set(names) - set(SB3_MEMBERS) - {DIGEST_MEMBER})
    if unknown:
        raise ValueError(f"{where} holds member(s) {unknown} that a policy file does not have "
                         f"(expected some of {list(SB3_MEMBERS)} and {DIGEST_MEMBER!r})")
    missing = [n for n in SB3_MEMBERS[:2] if n not in members]
    if missing:
        raise ValueError(f"{where} is not a Stable-Baselines3 model zip: no member(s) {missing}")
    return members


def _parse_data(members: dict[str, bytes], where: str) -> dict[str, Any]:
    try:
        data = json.loads(members["data"])
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{where} is not a Stable-Baselines3 model zip: its data is not JSON ({err})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{where} is not a Stable-Baselines3 model zip: its data is a {type(data).__name__}")
    return data


def file_digest(members: Mapping[str, bytes]) -> str:
    """sha256 over every member but :data:`DIGEST_MEMBER`, in name order: name, length, bytes."""
    h = hashlib.sha256()
    for name in sorted(members):
        if name != DIGEST_MEMBER:
            blob = members[name]
            h.update(name.encode() + b"\0" + len(blob).to_bytes(8, "little"))
            h.update(blob)
    return h.hexdigest()


def weights_digest(model: Any) -> str:
    """sha256 over the policy's parameters in state_dict order (names, shapes, bytes)."""
    h = hashlib.sha256()
    for name, tensor in model.policy.state_dict().items():
        t = tensor.detach().cpu().contiguous()
        h.update(name.encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.numpy().tobytes())
    return h.hexdigest()


def signed_zip(members: Mapping[str, bytes]) -> bytes:
    """A policy zip of ``members`` (SB3's, in their order) with :data:`DIGEST_MEMBER` appended."""
    body = {k: v for k, v in members.items() if k != DIGEST_MEMBER}
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as z:
        for name, blob in body.items():
            z.writestr(zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0)), blob)
        z.writestr(zipfile.ZipInfo(DIGEST_MEMBER, date_time=(1980, 1, 1, 0, 0, 0)), file_digest(body))
    return out.getvalue()


def atomic_write(path: Path, write: Any) -> None:
    """Write a file through ``write(f)`` into a temporary beside it, then rename: whole or absent."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _check_meta_keys(meta: Mapping[str, Any], where: str) -> None:
    unknown, missing = sorted(set(meta) - META_KEYS), sorted(META_KEYS - OPTIONAL_META_KEYS - set(meta))
    if unknown or missing:
        what = "; ".join(([f"unknown key(s) {unknown}"] if unknown else []) + ([f"no {missing}"] if missing else []))
        raise ValueError(f"{where}: its covert-uav metadata has {what}; a policy file carries "
                         f"{sorted(META_KEYS)} (baselines.rl_policy.META_KEYS; {sorted(OPTIONAL_META_KEYS)} optional)")


def save_policy(model: Any, path: str | Path, meta: Mapping[str, Any]) -> Path:
    """Write a PPO ``model`` as a policy file: the SB3 zip with ``meta`` plus the weights' digest
    (``weights_sha256``) in its data, signed with :data:`DIGEST_MEMBER`, and a JSON copy of the
    metadata beside it (``.json``); both written atomically. ``meta`` must hold every key of
    :data:`META_KEYS` but ``weights_sha256`` (those of :data:`OPTIONAL_META_KEYS` may be left out) and no other. Returns the path."""
    path = Path(path)
    where = f"RL policy file {str(path)!r}"
    if path.suffix != ".zip":
        raise ValueError(f"path must name a .zip file, got {str(path)!r}")
    full = {**meta, "weights_sha256": weights_digest(model)}
    _check_meta_keys(full, where)
    model.covert_rl = full
    buffer = io.BytesIO()
    model.save(buffer, include=[META_ATTR])
    raw = signed_zip(_members(buffer.getvalue(), where))
    atomic_write(path, lambda f: f.write(raw))
    text = json.dumps(full, indent=2, sort_keys=True).encode()
    atomic_write(path.with_suffix(".json"), lambda f: f.write(text))
    return path


def load_policy(path: str | Path, kind: str) -> tuple[Any, dict[str, Any]]:
    """Load and check a policy file of ``kind`` ("central" or "shared"); returns (model, metadata)."""
    path = Path(path)
    where = f"RL policy file {str(path)!r}"
    if not path.is_file():
        raise FileNotFoundError(f"{where} not found; train one with `covert-uav train-rl --out {path}`")
    raw = path.read_bytes()  # checked and loaded from these bytes: nothing can change in between
    members = _members(raw, where)
    data = _parse_data(members, where)
    missing = [k for k in _PPO_KEYS if k not in data]
    if missing:
        raise ValueError(f"{where} does not hold a PPO model (no {missing} in its data; an A2C, SAC or other "
                         f"algorithm's zip?); this controller runs PPO policies only")
    meta = data.get(META_ATTR)
    if not isinstance(meta, dict) or "num_nodes" not in meta:
        raise ValueError(f"{where} has no covert-uav metadata ({META_ATTR!r}); was it written by `covert-uav train-rl`?")
    if DIGEST_MEMBER not in members:
        raise ValueError(f"{where} has no file digest ({DIGEST_MEMBER!r}): it was not written by this package's "
                         f"writer (baselines.rl_policy.save_policy, used by `covert-uav train-rl`), or is older")
    stored, found = members[DIGEST_MEMBER].decode("ascii", "replace"), file_digest(members)
    if stored != found:
        raise ValueError(f"{where}: its contents do not match the digest stored with them ({stored[:80]!r} stored, "
                         f"{found!r} found); the file is corrupted or edited")
    _check_meta_keys(meta, where)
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
        model = PPO.load(io.BytesIO(raw), device="cpu")
    except Exception as err:  # SB3 raises zipfile, pickle, json or torch errors on a bad file
        raise ValueError(f"{where} could not be loaded as an SB3 PPO model: {err}") from err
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
        saved = {k: tuple(v) if isinstance(v, list) else v for k, v in saved.items()}  # JSON stores tuples as lists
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
