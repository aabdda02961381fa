"""Atomic writes and the checked file format of every learned predictor.

A model file is one ``torch.save`` dict (format name and version, the model
kind ``"gkae"``, ``"gru"``, ..., its settings, the weights, training info and a
SHA-256 checksum over their contents) followed by a trailer holding the
SHA-256 of all the bytes before it. :func:`load_model` refuses, with a
ValueError naming the file and what is wrong, anything it cannot vouch for: a
missing trailer or a digest that does not match (any flipped byte, a
truncation, an edit), an unreadable payload, another format or kind,
contents that disagree with their checksum, NaN or infinite weights, and
(:func:`load_state`) weights that do not fit the stored settings.

Version 3 adds an optional ``gate`` (a :class:`predictors.learned.gate.CorrectionGate`
as plain lists, or None), covered by the checksum; version-2 files (no gate) still load,
and a file without a gate has the same checksum in both versions.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from pathlib import Path
from typing import Any, BinaryIO, Callable

import torch

FORMAT = "covert-uav-learned-predictor"
FORMAT_VERSION = 3
#: versions load_model reads (2: before the gate)
READABLE_VERSIONS = (2, 3)
TRAILER = b"\ncovert-uav-sha256:"  # followed by 64 hex digits


def atomic_write(path: str | Path, write: Callable[[BinaryIO], None]) -> Path:
    """Call ``write(fh)`` on a temporary file next to ``path``, then rename it over ``path``:
    a crash never leaves half a file. Parent folders are created."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        write(fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


def atomic_torch_save(obj: Any, path: str | Path) -> Path:
    return atomic_write(path, lambda fh: torch.save(obj, fh))


def checksum(kind: str, config: dict[str, Any], state: dict[str, torch.Tensor], info: dict[str, Any],
             gate: dict[str, Any] | None = None) -> str:
    """SHA-256 over the kind, settings, info, the gate (if any) and every weight (name, dtype, shape, bytes)."""
    h = hashlib.sha256()
    head = {"kind": kind, "config": config, "info": info} | ({} if gate is None else {"gate": gate})
    h.update(json.dumps(head, sort_keys=True, default=str).encode())
    for name in sorted(state):
        t = state[name].detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.numpy().tobytes())
    return h.hexdigest()


def save_model(path: str | Path, kind: str, config: dict[str, Any], state: dict[str, torch.Tensor], info: dict[str, Any],
               gate: dict[str, Any] | None = None) -> Path:
    """Write a model file atomically, with its checksum; ``gate``: a correction gate's stored form, or None."""
    state = {k: v.detach().cpu().clone() for k, v in state.items()}
    check_finite(state, path)
    payload = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "kind": kind,
        "config": config,
        "state_dict": state,
        "info": info,
        "gate": gate,
        "checksum": checksum(kind, config, state, info, gate),
    }
    return write_payload(payload, path)


def write_payload(payload: dict[str, Any], path: str | Path) -> Path:
    """``torch.save`` of ``payload`` plus the SHA-256 trailer, written atomically."""
    buf = io.BytesIO()
    torch.save(payload, buf)
    data = buf.getvalue()
    return atomic_write(path, lambda fh: fh.write(data + TRAILER + hashlib.sha256(data).hexdigest().encode()))


def read_payload(path: Path) -> Any:
    """The payload of a :func:`write_payload` file, after checking its trailer."""
    raw = path.read_bytes()
    cut = len(raw) - len(TRAILER) - 64
    if cut < 0 or raw[cut : cut + len(TRAILER)] != TRAILER:
        raise ValueError(f"{path}: no integrity trailer (truncated, or not written by covert-uav)")
    data, digest = raw[:cut], raw[cut + len(TRAILER) :]
    if hashlib.sha256(data).hexdigest().encode() != digest:
        raise ValueError(f"{path}: checksum mismatch: the file was damaged or edited after it was written")
    try:
        return torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types for a damaged payload
        raise ValueError(f"{path}: not a readable model file ({type(err).__name__}: {err})") from None


def load_model(path: str | Path, kind: str, with_gate: bool = False) -> tuple:
    """Read and verify a model file of ``kind``: (settings, weights, info), and with ``with_gate`` its
    gate's stored form (None for a file without one, and for every version-2 file)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"model file {path} does not exist")
    payload = read_payload(path)
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(f"{path}: not a {FORMAT} file")
    version = payload.get("format_version")
    if version not in READABLE_VERSIONS:
        raise ValueError(f"{path}: format_version {version!r} is not supported (expected one of {READABLE_VERSIONS})")
    if payload.get("kind") != kind:
        raise ValueError(f"{path}: holds a {payload.get('kind')!r} model, expected {kind!r}")
    config, state, info = payload.get("config"), payload.get("state_dict"), payload.get("info")
    if not isinstance(config, dict) or not isinstance(info, dict) or not isinstance(state, dict):
        raise ValueError(f"{path}: malformed model file (config, state_dict and info must be dicts)")
    if not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"{path}: malformed model file (state_dict holds non-tensors)")
    gate = payload.get("gate") if version >= 3 else None
    if gate is not None and not isinstance(gate, dict):
        raise ValueError(f"{path}: malformed model file (gate must be a dict or None)")
    if payload.get("checksum") != checksum(kind, config, state, info, gate):
        raise ValueError(f"{path}: checksum mismatch: the contents disagree with their stored checksum")
    check_finite(state, path)
    return (config, state, info, gate) if with_gate else (config, state, info)


def check_finite(state: dict[str, torch.Tensor], path: str | Path) -> None:
    for name, t in state.items():
        if t.is_floating_point() and not torch.isfinite(t).all():
            raise ValueError(f"{path}: weight {name!r} holds NaN or infinite values")


def load_state(net: torch.nn.Module, state: dict[str, torch.Tensor], path: str | Path) -> None:
    """``net.load_state_dict`` with a ValueError naming the file when names or sizes disagree with the settings."""
    try:
        net.load_state_dict(state)
    except RuntimeError as err:
        lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()][1:4]
        raise ValueError(f"{path}: weights do not fit the stored settings: {' '.join(lines)}") from None
