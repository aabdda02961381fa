"""``--set FIELD=VALUE``: any configuration field from the command line, typed and validated.

Each value is parsed to its field's declared type (int, float, bool, a name, or None
for the optional fields) and checked against the field's range, then with the whole config by
:func:`covert_env.config.make_config` like any keyword override; every problem is a ValueError naming the field (the CLI
exits with status 2)::

    parse_sets(["num_uavs=12", "uav_altitude_m=80"])   # {"num_uavs": 12, "uav_altitude_m": 80.0}
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
from typing import Any, Sequence

_TRUE, _FALSE = ("true", "yes", "on", "1"), ("false", "no", "off", "0")


def config_fields() -> dict[str, dataclasses.Field]:
    """Every flat config field (name -> its dataclass field: declared type, range check)."""
    from covert_env.config import _COMPONENTS, ScenarioConfig

    out = {f.name: f for f in dataclasses.fields(ScenarioConfig) if f.name not in _COMPONENTS}
    for cls in _COMPONENTS.values():
        out.update({f.name: f for f in dataclasses.fields(cls)})
    return out


def parse_value(name: str, text: str, kind: str) -> Any:
    """``text`` as a value of the type ``kind`` of field ``name``."""
    base = kind.replace(" ", "")
    if base.endswith("|None"):
        if text.strip().lower() == "none":
            return None
        base = base[: -len("|None")]
    word = text.strip()
    try:
        if base == "int":
            return int(word)
        if base == "float":
            return float(word)
    except ValueError:
        expected = "an integer" if base == "int" else "a real number"
        raise ValueError(f"--set {name}={text}: {name} takes {expected}" + (" or None" if kind.endswith("None") else "")
                         + f", got {text!r}") from None
    if base == "bool":
        if word.lower() in _TRUE:
            return True
        if word.lower() in _FALSE:
            return False
        raise ValueError(f"--set {name}={text}: {name} takes true or false, got {text!r}")
    return word


def parse_sets(values: Sequence[str] | None) -> dict[str, Any]:
    """``--set`` options -> {field: typed value}, each checked against its field's range (the
    checks between fields run when the config is built, :func:`covert_env.config.make_config`)."""
    from covert_env.config import field_ranges

    fields = config_fields()
    out: dict[str, Any] = {}
    for item in values or ():
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"--set takes FIELD=VALUE, got {item!r}")
        if name not in fields:
            close = difflib.get_close_matches(name, list(fields), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ValueError(f"--set: unknown configuration field {name!r}{hint} (the fields and their ranges: "
                             "covert_env.config.field_ranges())")
        value = parse_value(name, text, str(fields[name].type))
        check = fields[name].metadata.get("check")
        try:
            out[name] = check(name, value) if check is not None else value
        except (ValueError, TypeError) as err:
            raise ValueError(f"--set {name}={text}: {err} (accepted: {field_ranges().get(name, '?')})") from None
    return out


def add_set_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", dest="set",
                        help="set a configuration field (any of covert_env.config.field_ranges(), e.g. "
                             "--set num_uavs=12 --set uav_altitude_m=80), repeatable; recorded in the output")
