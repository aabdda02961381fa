"""UAV trajectory forecasters behind one interface (:class:`Predictor`).

``predictors.get(name, **options)`` returns a ready predictor. The oracle
(true future positions) is not here: only the environment knows the future,
so ``predictor="oracle"`` is handled by :mod:`covert_env`.
"""

from __future__ import annotations

import importlib
from typing import Any

from .base import Predictor, check_horizon, check_tracks

# name -> "module:Class"; imported on demand so that torch loads only for learned models.
REGISTRY: dict[str, str] = {
    "last_seen": "predictors.last_seen:LastSeen",
    "constant_velocity": "predictors.constant_velocity:ConstantVelocity",
    "gkae": "predictors.gkae:GKAEPredictor",
    "kae": "predictors.gkae:KAEPredictor",
    "gkae_nograph": "predictors.gkae:GKAENoGraph",
    "gru": "predictors.seq_gru:GRUPredictor",
    "transformer": "predictors.seq_transformer:TransformerPredictor",
    "constant_turn": "predictors.constant_turn:ConstantTurn",
    "dmd": "predictors.dmd:DelayDMD",
}


def available() -> list[str]:
    """Names accepted by :func:`get`."""
    return sorted(REGISTRY)


def get(name: str, **options: Any) -> Predictor:
    """A ready predictor by registry name.

    Fitted or learned predictors come ready: their ``load_default(**options)``
    loads the shipped model, or for learned ones the file ``path=...``
    (``untrained=True`` gives the bare class instead, e.g. an unfitted DMD).
    Other options go to the constructor."""
    if isinstance(name, Predictor):
        if options:
            raise ValueError(f"options {sorted(options)} given with a predictor instance {name!r}")
        return name
    if name not in REGISTRY:
        hint = " ('oracle' is env-side: pass predictor='oracle' to the environment)" if name == "oracle" else ""
        raise ValueError(f"unknown predictor {name!r}; expected one of {available()}{hint}")
    module_name, cls_name = REGISTRY[name].split(":")
    cls = getattr(importlib.import_module(module_name), cls_name)
    if hasattr(cls, "load_default") and not options.get("untrained", False):
        return cls.load_default(**options)
    options.pop("untrained", None)
    return cls(**options)


__all__ = ["Predictor", "REGISTRY", "available", "check_horizon", "check_tracks", "get"]
