"""UAV trajectory forecasters behind one interface (:class:`Predictor`).

``predictors.get(name, **options)`` returns a ready predictor. The oracle
(true future positions) is not here: only the environment knows the future,
so ``predictor="oracle"`` is handled by :mod:`covert_env`.
"""

from __future__ import annotations

import importlib
from typing import Any

from covert_env.validation import unknown_name

from .base import Predictor, as_predictor, check_horizon, check_tracks, tracked

#: suffix of a registry name that forecasts from the tracker's smoothed track (e.g. "gkae+tracker")
TRACKED_SUFFIX = "+tracker"

# name -> "module:Class"; imported on demand so that torch loads only for learned models.
REGISTRY: dict[str, str] = {
    "last_seen": "predictors.classical.last_seen:LastSeen",
    "constant_velocity": "predictors.classical.constant_velocity:ConstantVelocity",
    "gkae": "predictors.learned.gkae:GKAEPredictor",
    "kae": "predictors.learned.gkae:KAEPredictor",
    "gkae_nograph": "predictors.learned.gkae:GKAENoGraph",
    "gru": "predictors.learned.seq_gru:GRUPredictor",
    "transformer": "predictors.learned.seq_transformer:TransformerPredictor",
    "constant_turn": "predictors.classical.constant_turn:ConstantTurn",
    "dmd": "predictors.classical.dmd:DelayDMD",
}


def available() -> list[str]:
    """Names accepted by :func:`get` (each also with the suffix ``+tracker``)."""
    return sorted(REGISTRY)


def known(name: str) -> bool:
    """Whether :func:`get` accepts ``name``: a registry name, or one with the suffix ``+tracker``."""
    base = name[: -len(TRACKED_SUFFIX)] if isinstance(name, str) and name.endswith(TRACKED_SUFFIX) else name
    return isinstance(base, str) and base in REGISTRY


def get(name: str, **options: Any) -> Predictor:
    """A ready predictor by registry name.

    Fitted or learned predictors come ready: their ``load_default(**options)``
    loads the shipped model, ``path=PATH`` loads a model file of one's own
    instead (``cls.load(path, **options)``), and ``untrained=True`` gives the
    bare class (e.g. an unfitted DMD). Other options go to the constructor.

    ``NAME+tracker`` is :func:`predictors.base.tracked` around ``get(NAME)``: through
    ``sense`` it forecasts from the smoothed track of a tracker fusing every instant."""
    if isinstance(name, str) and name.endswith(TRACKED_SUFFIX) and name[: -len(TRACKED_SUFFIX)] in REGISTRY:
        return tracked(get(name[: -len(TRACKED_SUFFIX)], **options))
    if isinstance(name, Predictor):
        if options:
            raise ValueError(f"options {sorted(options)} given with a predictor instance {name!r}")
        return name
    if name not in REGISTRY:
        hint = " ('oracle' is env-side: pass predictor='oracle' to the environment)" if name == "oracle" else ""
        raise unknown_name("predictor", name, available(), hint=hint)
    module_name, cls_name = REGISTRY[name].split(":")
    cls = getattr(importlib.import_module(module_name), cls_name)
    path = options.pop("path", None)
    if path is not None:
        if not hasattr(cls, "load"):
            raise ValueError(f"predictor {name!r} has no model file to load (got path={path!r}); path= is for the learned ones, e.g. 'gkae'")
        return cls.load(path, **options)
    if hasattr(cls, "load_default") and not options.get("untrained", False):
        return cls.load_default(**options)
    options.pop("untrained", None)
    return cls(**options)


__all__ = ["Predictor", "REGISTRY", "TRACKED_SUFFIX", "as_predictor", "available", "check_horizon", "check_tracks", "get", "known", "tracked"]
