"""UAV trajectory forecasters behind one interface (:class:`Predictor`).

``predictors.get(name, **options)`` returns a ready predictor, exactly the one
named. ``predictors.for_scenario(name, config)`` returns the one a scenario
should use for that name, bound to it; the envs and the benchmark resolve names
through it. The two differ for the learned forecasters (:data:`LEARNED`) only:

* ``NAME`` is the model trained on clean tracks (``predictors/models/NAME.pt``),
  forecasting from the sensed track as it is;
* ``NAME+tracker`` is the model trained on what the tracker feeds it at run time
  (``NAME_tracked.pt``, :mod:`predictors.training.tracked_data`): sensed flights
  with noise, dropouts and every sensing interval, fused by the tracker;
* on a scenario with imperfect sensing (:func:`perfect_sensing` false: sensing
  noise, dropouts or a delay) ``for_scenario`` resolves ``NAME`` to
  ``NAME+tracker``: a learned model never meets noisy tracks it was not trained
  on unless one asks for it by building the predictor oneself.

The oracle (true future positions) is not here: only the environment knows the
future, so ``predictor="oracle"`` is handled by :mod:`covert_env`.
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
#: the learned forecasters: a clean-track model (NAME) and a tracked one (NAME+tracker) each
LEARNED = ("gkae", "gkae_nograph", "kae", "gru", "transformer")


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
        base = name[: -len(TRACKED_SUFFIX)]
        if base in LEARNED and "path" not in options and not options.get("untrained", False):
            options = {**options, "tracked": True}  # the model trained on the tracker's input
        return tracked(get(base, **options))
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


def perfect_sensing(config: Any) -> bool:
    """Whether a scenario (a config or preset name) senses every UAV at every instant, without
    noise or delay: the only sensing a clean-track learned model was trained on."""
    from covert_env.config import make_config

    s = (make_config(config) if isinstance(config, str) else config).sensing
    return s.sensing_noise_m == 0 and s.sensing_dropout == 0 and s.sensing_delay_steps == 0


def scenario_name(name: str, config: Any) -> str:
    """The registry name a scenario uses for ``name``: ``NAME+tracker`` for a learned ``NAME``
    where sensing is imperfect (:func:`perfect_sensing`), else ``name`` itself."""
    if isinstance(name, str) and name in LEARNED and not perfect_sensing(config):
        return name + TRACKED_SUFFIX
    return name


def for_scenario(name: str, config: Any, **options: Any) -> Predictor:
    """:func:`get` of :func:`scenario_name`, bound to the scenario (:meth:`Predictor.for_scenario`)."""
    from covert_env.config import make_config

    cfg = make_config(config) if isinstance(config, str) else config
    return get(scenario_name(name, cfg), **options).for_scenario(cfg)


__all__ = ["LEARNED", "Predictor", "REGISTRY", "TRACKED_SUFFIX", "as_predictor", "available", "check_horizon", "check_tracks", "for_scenario", "get", "known",
           "perfect_sensing", "scenario_name", "tracked"]
