"""Which predictor model file a learned policy was trained beside, and a note when a run pairs it with another.

A learned controller reads the central unit's forecasts in its observation. A policy
trained beside one GKAE file and run beside another (a retrained model, a file of one's
own) sees forecasts it was never trained on; nothing in the forecasts says so. Training
therefore records the SHA-256 of the model file its environment's predictor loads
(:data:`PREDICTOR_DIGEST_KEY` in the policy's metadata; None for a predictor without a
file: the classical ones, ``last_seen``, ``oracle``), and :func:`mismatch_note` compares
it with the file a run loads. The benchmark and ``covert-uav eval-rl`` print the note;
the run goes on (the policy may still do well: docs/rl.md measures one such pairing).

A policy file written before this record existed carries no key, and is not checked:
the shipped policies predate it (docs/rl.md says which GKAE they were trained with).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any, Mapping

#: the metadata key: the sha256 (hex) of the predictor's model file at training, or None
PREDICTOR_DIGEST_KEY = "predictor_sha256"


def predictor_file(name: str, config: Any, model_path: str | Path | None = None) -> Path | None:
    """The model file predictor ``name`` loads on scenario ``config``: ``model_path`` if given, else the
    shipped file of the name the scenario runs (``NAME+tracker``'s tracked model where sensing is
    imperfect, as the environment resolves it); None for a predictor without one."""
    import predictors
    from predictors.evaluation.calibration import model_file

    if not isinstance(name, str) or not predictors.known(name):
        return None  # "oracle" (env-side) and predictor objects have no file to name
    return model_file(predictors.scenario_name(name, config), model_path)


def predictor_digest(name: str, config: Any, model_path: str | Path | None = None) -> str | None:
    """SHA-256 (hex) of :func:`predictor_file`'s bytes, None without a file (or where it is missing)."""
    file = predictor_file(name, config, model_path)
    if file is None or not Path(file).is_file():
        return None
    return hashlib.sha256(Path(file).read_bytes()).hexdigest()


def mismatch_note(meta: Mapping[str, Any], name: str, config: Any, model_path: str | Path | None = None,
                  where: str = "the policy", hint: str = "") -> str | None:
    """A sentence when a policy's recorded training file differs from the one predictor ``name``
    loads in this run on ``config`` (``model_path``: a file of one's own), else None (also for a
    policy that records nothing). ``hint``: how the caller's command runs a file of one's own."""
    if PREDICTOR_DIGEST_KEY not in meta:
        return None
    trained = meta[PREDICTOR_DIGEST_KEY]
    now = predictor_digest(name, config, model_path)
    if trained == now:
        return None
    file = predictor_file(name, config, model_path)
    was = "no model file" if trained is None else f"a model file of sha256 {str(trained)[:12]}"
    runs = "no model file" if now is None else f"{str(file)!r} (sha256 {now[:12]})"
    return (f"{where} was trained beside predictor {meta.get('predictor')!r} with {was}; this run's "
            f"{name!r} loads {runs}, so the forecasts in its observations are not those it was trained on "
            f"(retrain it, or run it beside its training file{': ' + hint if hint else ''})")
