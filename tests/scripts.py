"""Load a script of the repository (examples/, benchmarks/, tools/) as a module, for tests
that run it on a tiny budget."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def load_script(relative_path: str):
    """The module of ``ROOT / relative_path`` (e.g. ``"examples/quickstart.py"``), registered
    in ``sys.modules`` (dataclasses look their module up by name)."""
    path = ROOT / relative_path
    name = "script_" + "_".join(path.with_suffix("").parts[-2:])
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
