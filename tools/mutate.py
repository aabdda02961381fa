"""A mutation run over the physics, tracker and solver modules: does each test fail when the
behaviour it names is broken?

    python -m tools.mutate                       # every mutation of tools/mutations.py (or python tools/mutate.py)
    python -m tools.mutate --only M03,M17        # some of them
    python -m tools.mutate --budget-s 300        # stop starting new ones after 300 s
    python -m tools.mutate --json out.json       # the results as JSON too (docs/results/mutations.json
                                                 # is docs/testing.md's table: python -m tools.readme_tables)

Each mutation is one edit of one line (a text that must occur exactly once in its file, so a
stale entry is an error, not a silent pass). The repository's files (git's tracked and
untracked-but-not-ignored ones) are copied once into a temporary folder; each mutation is
applied there, its chosen tests run (``pytest -x``, under the kernel backend the mutation
names, ``COVERT_BACKEND``; no bytecode written, a fresh numba cache for a mutated compiled
kernel, and a new modification time on every write, so no stale module or compiled code
survives a restore), and the file is restored before the next one. The checkout itself
is never written. A baseline run of every chosen test on the unmutated copy comes first: a
red baseline stops the run.

Results: ``killed`` (a test failed, or the tests could not run: collection error, timeout),
``survived``, ``equivalent`` (survived, and the list argues why no test can tell). The exit
status is 0 exactly when no mutation survived unexplained and none is stale. A mutation the
budget did not reach is reported ``not run``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

if __package__ in (None, ""):  # run as a script (python tools/mutate.py): the repository root is the import root
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tools.mutations import MUTATIONS, Mutation  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


@dataclass
class Result:
    id: str
    path: str
    change: str
    status: str  # killed, survived, equivalent, stale, not run
    detail: str
    seconds: float


def repo_files(root: Path) -> list[str]:
    """Tracked and untracked-but-not-ignored files of the checkout (what a commit would hold)."""
    out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=root, capture_output=True,
                         check=True).stdout.decode()
    return sorted(f for f in out.split("\0") if f and (root / f).is_file())


def copy_repo(root: Path, dest: Path) -> None:
    for rel in repo_files(root):
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(root / rel, target)


def check_applies(m: Mutation, root: Path) -> str | None:
    """None if ``m.find`` occurs exactly once in its file, else what is wrong."""
    path = root / m.path
    if not path.is_file():
        return f"{m.path} does not exist"
    count = path.read_text().count(m.find)
    if count != 1:
        return f"the text to mutate occurs {count} times in {m.path} (expected once): {m.find!r}"
    if m.find == m.replace:
        return "the mutation changes nothing"
    return None


def run_tests(copy: Path, tests: tuple[str, ...], timeout_s: float, backend: str | None = None,
              numba_cache: Path | None = None) -> tuple[int, str]:
    env = {**os.environ, "PYTHONPATH": str(copy), "PYTHONDONTWRITEBYTECODE": "1", "MPLBACKEND": "Agg",
           "NUMBA_CACHE_DIR": str(numba_cache or copy / ".numba_cache")}
    env.pop("COVERT_BACKEND", None)
    if backend is not None:
        env["COVERT_BACKEND"] = backend
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-W", "ignore", *tests]
    try:
        proc = subprocess.run(cmd, cwd=copy, env=env, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return -1, f"timed out after {timeout_s:.0f} s"
    lines = [line for line in (proc.stdout + proc.stderr).splitlines() if line.strip()]
    failed = [line for line in lines if line.startswith(("FAILED", "ERROR"))]
    return proc.returncode, (failed[0] if failed else (lines[-1] if lines else ""))


def mutate_one(m: Mutation, copy: Path, timeout_s: float) -> Result:
    change = f"{m.find.strip()} -> {m.replace.strip()}"
    problem = check_applies(m, copy)
    if problem:
        return Result(m.id, m.path, change, "stale", problem, 0.0)
    path = copy / m.path
    original = path.read_text()
    start = time.perf_counter()
    # a mutated compiled module gets a numba cache of its own, so no compiled code outlives it (numba
    # checks only a cached kernel's own file, not the files of the kernels it calls or inlines)
    cache = copy / f".numba_cache_{m.id}" if "/_numba" in m.path else None
    try:
        _write(path, original.replace(m.find, m.replace))
        rc, detail = run_tests(copy, m.tests, timeout_s, m.backend, cache)
    finally:
        _write(path, original)  # restored whatever happened
        if cache is not None:
            shutil.rmtree(cache, ignore_errors=True)
    seconds = time.perf_counter() - start
    if rc == 0:
        status = "equivalent" if m.equivalent else "survived"
        detail = m.equivalent or f"every test of {list(m.tests)} passed"
    else:
        status = "killed"
    return Result(m.id, m.path, change, status, detail, round(seconds, 1))


_stamp = [time.time_ns()]


def _write(path: Path, text: str) -> None:
    """Write ``text`` and give the file a modification time never used before, so no cache
    keyed by (mtime, size) (Python's, numba's) can take one version for another."""
    path.write_text(text)
    _stamp[0] = max(_stamp[0] + 1_000_000, time.time_ns())
    os.utime(path, ns=(_stamp[0], _stamp[0]))


def markdown(results: list[Result]) -> str:
    rows = ["| id | file | what it breaks | change | result | by |", "|---|---|---|---|---|---|"]
    notes = {m.id: m.note for m in MUTATIONS}
    for r in results:
        change = r.change.replace("|", "\\|").replace("\n", " ")
        detail = r.detail.replace("|", "\\|")
        rows.append(f"| {r.id} | `{r.path}` | {notes.get(r.id, '')} | `{change}` | {r.status} | {detail} |")
    counts = {s: sum(r.status == s for r in results) for s in ("killed", "equivalent", "survived", "stale", "not run")}
    rows.append("")
    rows.append(", ".join(f"{v} {k}" for k, v in counts.items()) + f"; {counts['survived']} unexplained survivors")
    return "\n".join(rows)


def run(mutations: list[Mutation], budget_s: float, timeout_s: float, root: Path = ROOT,
        out=print) -> list[Result]:
    """Baseline, then each mutation in order until the budget is spent; the results."""
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="covert-mutate-") as tmp:
        copy = Path(tmp)
        copy_repo(root, copy)
        for backend in dict.fromkeys(m.backend for m in mutations):  # each backend the mutations run under
            tests = tuple(dict.fromkeys(t for m in mutations if m.backend == backend for t in m.tests))
            rc, detail = run_tests(copy, tests, max(timeout_s, 60.0) * 4, backend)
            if rc != 0:
                raise RuntimeError(f"the chosen tests fail without any mutation (backend {backend or 'default'}: "
                                   f"{detail}); fix them first")
            out(f"baseline ({backend or 'default'} backend): {len(tests)} test target(s) pass "
                f"({time.perf_counter() - started:.0f} s)")
        results = []
        for m in mutations:
            if time.perf_counter() - started > budget_s:
                results.append(Result(m.id, m.path, f"{m.find.strip()} -> {m.replace.strip()}", "not run",
                                      f"budget of {budget_s:.0f} s spent", 0.0))
                continue
            r = mutate_one(m, copy, timeout_s)
            out(f"{r.id} {r.status:10s} {r.seconds:6.1f} s  {m.path}: {m.note}  [{r.detail}]")
            results.append(r)
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="", help="comma-separated mutation ids (default: all)")
    parser.add_argument("--budget-s", type=float, default=float("inf"), help="start no mutation after this many seconds")
    parser.add_argument("--timeout-s", type=float, default=300.0, help="per-mutation test time limit (counts as killed)")
    parser.add_argument("--json", default=None, help="also write the results to this JSON file")
    parser.add_argument("--markdown", action="store_true", help="print the results as a Markdown table")
    args = parser.parse_args(argv)
    wanted = [s.strip() for s in args.only.split(",") if s.strip()]
    known = {m.id for m in MUTATIONS}
    unknown = [w for w in wanted if w not in known]
    if unknown:
        parser.error(f"unknown mutation id(s) {unknown}; known: {sorted(known)}")
    chosen = [m for m in MUTATIONS if not wanted or m.id in wanted]
    results = run(chosen, args.budget_s, args.timeout_s)
    if args.markdown:
        print(markdown(results))
    if args.json:
        Path(args.json).write_text(json.dumps([asdict(r) for r in results], indent=1))
    bad = [r for r in results if r.status in ("survived", "stale")]
    print(f"{sum(r.status == 'killed' for r in results)} killed, {sum(r.status == 'equivalent' for r in results)} "
          f"equivalent, {len(bad)} unexplained survivor(s) or stale mutation(s), "
          f"{sum(r.status == 'not run' for r in results)} not run")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
