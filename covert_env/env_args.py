"""What every environment layer shares: its keyword arguments, the predictor it uses, and
the manual of its presets and info contract (:data:`PRESET_DOC`, :data:`INFO_DOC`, put into
each environment's docstring by :func:`document`; a test checks them against the code).

Unknown keywords are a ``TypeError``, as Python raises for an unexpected keyword
argument (clients such as TorchRL rely on that to retry without an option), with
a did-you-mean over the environment's own keywords and every configuration field.
"""

from __future__ import annotations

from typing import Any, Mapping

from .config import FIELD_NAMES, ScenarioConfig, make_config
from .simulator import ORACLE
from .validation import did_you_mean


#: every preset of :data:`covert_env.config.PRESETS`, in its order, and what it is
PRESET_DOC: dict[str, str] = {
    "paper": "the paper's Tables I and II, with docs/model.md's choices for what they omit",
    "hard": "detection binds: UAVs at 150 m, a 15 dB SNR target",
    "flocking": "a manoeuvring swarm whose UAVs steer each other",
    "patrol": "waypoint patrols over the surveillance zone",
    "hard_flocking": "hard and flocking together: forecast quality decides the outcome",
    "hard_flocking_noisy": "hard_flocking with 1 m of Gaussian sensing noise per coordinate",
}

#: every key of the info contract (:meth:`covert_env.simulator.CovertSimulator.info`), in its order
INFO_DOC: dict[str, str] = {
    "uav_positions": "(L, 3) m, the UAVs' true positions",
    "node_positions": "(N, 3) m, the ground nodes' positions",
    "tx_power": "(N,) W, each node's transmit power this step",
    "received_power": "(L,) W, the aggregate power R_l each UAV receives",
    "rx_ratio": "max over UAVs of R_l / P_det",
    "detected": "whether a UAV detected the network this step",
    "detection_probability": "the network's detection probability (0 or 1 under the threshold detectors)",
    "uav_detection_probability": "(L,), each UAV's detection probability",
    "out_links": "(N,), each node's out-links at the target SNR",
    "connected": "whether the two-way link graph is one component",
    "connected_pairs": "share of node pairs that reach each other over two-way links",
    "largest_component": "share of the nodes in the largest component of that graph",
    "sink_reach": "share of the nodes in a component with one of the config's sink_nodes (none named: "
                  "largest_component)",
    "link_satisfaction": "share of nodes with at least C out-links",
    "forecast_next": "(L, 3) m, the forecast UAV positions for the next step",
    "steps_since_sensing": "steps since the last sensing instant",
}


def document(doc: str | None) -> str | None:
    """``doc`` with its lines ``PRESET_LIST`` and ``INFO_CONTRACT`` replaced by the bullet lists of
    :data:`PRESET_DOC` and :data:`INFO_DOC`, indented as the marker line is."""
    if doc is None:  # python -OO
        return None
    lines = []
    for line in doc.splitlines():
        name = line.strip()
        table = {"PRESET_LIST": PRESET_DOC, "INFO_CONTRACT": INFO_DOC}.get(name)
        if table is None:
            lines.append(line)
            continue
        indent = line[: len(line) - len(line.lstrip())]
        lines += [f"{indent}* ``{key}``: {text}" for key, text in table.items()]
    return "\n".join(lines) + ("\n" if doc.endswith("\n") else "")


def build_config(env_name: str, preset: Any, config: ScenarioConfig | None, overrides: Mapping[str, Any],
                 env_keywords: tuple[str, ...]) -> ScenarioConfig:
    """The scenario of an environment from ``preset``/``config`` and flat overrides."""
    unknown = [k for k in overrides if k not in FIELD_NAMES]
    if unknown:
        valid = list(env_keywords) + sorted(FIELD_NAMES)
        key = unknown[0]
        hint = did_you_mean(key, valid)
        raise TypeError(
            f"{env_name}() got an unexpected keyword argument {key!r}{hint} "
            f"Its keywords are {', '.join(env_keywords)}, and any configuration field "
            f"(covert_env.config.FIELD_NAMES), e.g. uav_altitude_m, target_snr_db."
        )
    if config is not None and preset != "paper":  # "paper": the envs' default, so not known to be given
        raise ValueError(f"{env_name}(): give preset or config, not both (got preset={preset!r} and a config, which "
                         f"fixes every field; make_config({preset!r}, ...) builds a config from a preset)")
    return make_config(config if config is not None else preset, **overrides)


def resolve_predictor(predictor: Any, config: ScenarioConfig) -> Any:
    """The predictor an environment drives through ``reset``/``sense``: ``"oracle"`` stays a
    string; a registry name gives a fresh :func:`predictors.for_scenario`: bound to the scenario
    (its physical bounds and tracker settings come from ``config``), and a learned name on a
    scenario with imperfect sensing runs through the tracker (``NAME+tracker``); a
    Predictor instance is used as it is; any other object with ``predict(track, horizon)`` is
    wrapped by :func:`predictors.as_predictor`."""
    if isinstance(predictor, str) and predictor == ORACLE:
        return ORACLE
    import predictors

    if isinstance(predictor, str):
        if not predictors.known(predictor):
            raise ValueError(
                f"predictor must be 'oracle' or one of {predictors.available()} (each also as NAME+tracker), "
                f"got {predictor!r}"
            )
        resolved = predictors.for_scenario(predictor, config)
    elif callable(getattr(predictor, "sense", None)):
        resolved = predictor
    elif callable(getattr(predictor, "predict", None)):
        resolved = predictors.as_predictor(predictor)
    else:
        raise ValueError(
            f"predictor must be 'oracle', a name in {predictors.available()} or an object with "
            f"predict(track, horizon), got {predictor!r}"
        )
    _check_track_length(resolved, config)
    return resolved


def _check_track_length(predictor: Any, config: ScenarioConfig) -> None:
    """A predictor that forecasts from the sensed tracks as they are (no tracker) needs tracks of
    its ``min_track_length``: refuse a shorter ``track_length`` now, not at the first reset."""
    need = getattr(predictor, "min_track_length", None)
    if getattr(predictor, "tracker_config", None) is not None or not isinstance(need, int):
        return
    have = config.sensing.track_length
    if have < need:
        name = getattr(predictor, "name", "") or type(predictor).__name__
        raise ValueError(
            f"track_length={have} is too short for predictor {name!r}, which needs tracks of at least {need} "
            f"positions (its min_track_length); set track_length >= {need}, or use {name + '+tracker'!r} "
            f"(a tracker fuses every sensing instant and accepts tracks of 2 positions)"
        )


def check_positive_int(name: str, value: Any, allow_none: bool = False) -> int | None:
    from .validation import check_integer

    if value is None and allow_none:
        return None
    return check_integer(name, value, minimum=1)


def check_render_mode(render_mode: Any, modes: list[str]) -> str | None:
    """``render_mode``: None or one of the environment's ``metadata["render_modes"]``."""
    if render_mode is not None and render_mode not in modes:
        raise ValueError(f"render_mode must be one of {modes} or None, got {render_mode!r}")
    return render_mode
