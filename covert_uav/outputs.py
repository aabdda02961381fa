"""Where a command writes: one fresh folder per run, and the JSON and CSV writers.

A run writes into ``outputs/<command>/<run name>`` (the run name defaults to
the UTC time, ``20261214-173000``), so no run overwrites another; ``--out DIR``
puts it in DIR instead, as the user asked.
"""

from __future__ import annotations

import csv
import json
import os
import time
from pathlib import Path
from typing import Any, Iterable, Sequence

DEFAULT_ROOT = Path("outputs")


def run_folder(command: str, out: str | Path | None = None, tag: str = "",
               root: str | Path = DEFAULT_ROOT) -> Path:
    """The folder a run of ``command`` writes to, created: ``out`` if given, else a new
    ``root/command/[tag-]<UTC time>`` (with ``-2``, ``-3``, ... if that exists)."""
    if out is not None:
        path = Path(out)
        path.mkdir(parents=True, exist_ok=True)
        return path
    base = Path(root) / command
    base.mkdir(parents=True, exist_ok=True)
    stem = (f"{tag}-" if tag else "") + time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    for k in range(1, 10_000):
        path = base / (stem if k == 1 else f"{stem}-{k}")
        try:
            path.mkdir()
        except FileExistsError:
            continue
        return path
    raise RuntimeError(f"could not create a new run folder under {base}")


def _plain(value: Any) -> Any:
    """numpy scalars and arrays as JSON values."""
    import numpy as np

    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def write_json(payload: Any, path: str | Path) -> Path:
    """``payload`` as indented JSON, written atomically (a temporary file beside it, then renamed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(payload, indent=2, default=_plain) + "\n"
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def write_csv(rows: Iterable[dict[str, Any]], path: str | Path, fields: Sequence[str]) -> Path:
    """One row per dict, columns ``fields``; None is written as an empty cell."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(fields), extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in fields})
    return path


def console(width: int = 100):
    """A rich Console at least ``width`` columns wide (the tables are laid out for 100, so a
    narrower terminal wraps lines instead of rich cutting names), ``width`` for a pipe or a file."""
    from rich.console import Console

    c = Console()
    return Console(width=max(c.width, width)) if c.is_terminal else Console(width=width)
