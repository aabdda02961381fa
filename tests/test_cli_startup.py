"""The CLI starts at once: building its parser and printing ``--help`` import none of the
heavy libraries (they load inside the command that needs them)."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("torch", "stable_baselines3", "scipy", "matplotlib", "ray", "numba")

_PROBE = """
import contextlib, io, json, sys
from covert_uav import cli
with contextlib.redirect_stdout(io.StringIO()) as out:
    try:
        cli.main(["--help"])
    except SystemExit:
        pass
heavy = %r
print(json.dumps({"help": out.getvalue(), "loaded": [m for m in heavy if m in sys.modules]}))
"""


def test_help_imports_no_heavy_library():
    # A fresh interpreter: this test process has long imported everything.
    result = subprocess.run([sys.executable, "-c", _PROBE % (HEAVY,)], capture_output=True, text=True, check=True)
    probe = json.loads(result.stdout.strip().splitlines()[-1])
    assert "train-rl" in probe["help"] and "benchmark" in probe["help"]  # the real help was printed
    assert probe["loaded"] == [], f"covert-uav --help imported {probe['loaded']}"


def test_the_probe_sees_a_heavy_import():
    # The check above can fail: a module that imports one of them is reported.
    probe = "import sys, json; import scipy.special; print(json.dumps([m for m in %r if m in sys.modules]))"
    result = subprocess.run([sys.executable, "-c", probe % (HEAVY,)], capture_output=True, text=True, check=True)
    assert json.loads(result.stdout) == ["scipy"]
