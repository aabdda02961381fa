"""The layout shows the architecture: the library imports no tool or test module, the
predictors' run-time path imports no training or evaluation code, and no import circle."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LIBRARY = ("covert_env", "predictors", "baselines", "covert_uav")
#: the predictors' run-time path: what an env or controller imports to forecast
RUN_TIME = ("predictors.base", "predictors.classical", "predictors.tracking", "predictors.learned")
MAX_LINES = 450


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> set[str]:
    """Every module an import statement of the file names (module level or inside functions),
    relative imports resolved; ``from a import b`` names ``a`` and ``a.b``."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return found


def library_files(packages=LIBRARY) -> list[Path]:
    return sorted(p for pkg in packages for p in (ROOT / pkg).rglob("*.py"))


def modules() -> set[str]:
    return {module_name(p) for p in library_files()}


def test_no_library_file_imports_a_tool_or_a_test_module():
    offenders = {module_name(p): sorted(m for m in imports_of(p) if m.split(".")[0] in ("tools", "tests", "benchmarks", "examples", "scripts", "conftest"))
                 for p in library_files()}
    assert {k: v for k, v in offenders.items() if v} == {}


def test_importing_the_library_loads_no_tool_or_test_module():
    code = ("import sys; import covert_uav, predictors, baselines, covert_env; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('tools', 'tests', 'benchmarks', 'examples', 'scripts')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_the_predictors_run_time_path_imports_no_training_or_evaluation_code():
    offenders = {}
    for p in library_files(("predictors",)):
        name = module_name(p)
        if name.startswith(RUN_TIME) or name == "predictors":
            bad = sorted(m for m in imports_of(p) if m.startswith(("predictors.training", "predictors.evaluation")))
            if bad:
                offenders[name] = bad
    assert offenders == {}


def test_no_import_circle_inside_predictors():
    known = {module_name(p) for p in library_files(("predictors",))}
    graph = {module_name(p): sorted(m for m in imports_of(p) if m in known and m != module_name(p))
             for p in library_files(("predictors",))}
    # a package's __init__ importing its own modules is how packages are built, not a circle
    graph = {k: [m for m in v if not (k == m.rpartition(".")[0])] for k, v in graph.items()}
    state: dict[str, int] = {}
    cycles = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in graph.get(node, []):
            if state.get(nxt) == 1:
                cycles.append(stack[stack.index(nxt):] + [nxt] if nxt in stack else [node, nxt])
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert cycles == []


def test_the_import_walk_sees_a_circle_when_there_is_one(tmp_path):
    """The walker resolves relative imports and imports inside functions (the circle the
    layout removed went base -> calibration -> evaluation -> base through a function)."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    from .b import g\n")
    global ROOT
    old, ROOT = ROOT, tmp_path
    try:
        assert "pkg.b" in imports_of(pkg / "a.py") and "pkg.b.g" in imports_of(pkg / "a.py")
    finally:
        ROOT = old


def test_no_library_module_is_over_the_line_budget():
    long = {module_name(p): n for p in library_files() if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert long == {}
