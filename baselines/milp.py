"""A thin wrapper over SciPy's ``milp`` (HiGHS) shared by the MILP controllers.

Two ways to bound a solve:

* ``node_limit`` (the default way): HiGHS stops after that many branch-and-bound
  nodes. Work, not time, is counted, so the same problem gives the same
  answer on an idle and on a loaded machine.
* ``time_limit_s``: a wall-clock budget for the whole call. HiGHS checks its
  clock only now and then (its set-up before the first node can take seconds
  on large problems), so the solve runs in a forked child process that is
  stopped at the deadline; HiGHS's own limit is set a little earlier so that
  it can hand back its best point when it has one. The answer then depends on
  machine load: use it for real-time budgets, not for benchmarks.

HiGHS 1.x prints a stray debug line (``HighsMipSolverData::transformNewIntegerFeasibleSolution
tmpSolver.run();``) to the process's standard output whatever its output options
say (an upstream bug, jump-dev/HiGHS.jl#312). A solve therefore runs with file
descriptor 1 pointed at the null device (:func:`quiet_stdout`); set
``baselines.milp.QUIET = False`` to see HiGHS's output. Another thread's writes to
standard output during a solve are dropped with it.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import sys
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, milp
from scipy.sparse import coo_array, csr_array

from covert_env.validation import check_integer, check_positive

#: default branch-and-bound node budget of the controllers: machine-independent
DEFAULT_NODE_LIMIT = 2000
#: share of a wall-clock budget given to HiGHS's own limit (the rest is start-up and hand-back)
_HIGHS_SHARE = 0.8
#: what a wall-clock solve keeps for the caller's work after the child is stopped:
#: this share of the remaining budget, and at least _RESERVE_S seconds
_RESERVE_SHARE = 0.05
_RESERVE_S = 0.01
_stopped: list = []  # killed solver processes not yet reaped
#: run every solve with standard output (file descriptor 1) silenced, see the module's docstring
QUIET = True


def _flush_c_stdio() -> None:
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no C library to ask (not on Linux/macOS): nothing buffered there
        pass


@contextlib.contextmanager
def quiet_stdout():
    """File descriptor 1 on the null device inside the block (C and Python writes alike), restored after."""
    try:
        saved = os.dup(1) if QUIET else None
    except OSError:  # no descriptor 1 to silence
        saved = None
    if saved is None:
        yield
        return
    if sys.stdout is not None:
        sys.stdout.flush()
    _flush_c_stdio()
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        yield
    finally:
        _flush_c_stdio()
        os.dup2(saved, 1)
        os.close(null)
        os.close(saved)


@dataclass(frozen=True)
class Rows:
    """Constraint rows ``lo <= A x <= hi`` as triplets: entry k is ``A[row[k], col[k]] = val[k]``.
    Built with numpy, the form for large models (a list of dict rows is the simple form)."""

    row: np.ndarray
    col: np.ndarray
    val: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    @staticmethod
    def concatenate(blocks: list["Rows"]) -> "Rows":
        """Blocks stacked in order (each block's rows numbered from 0)."""
        offsets = np.cumsum([0] + [len(b.lo) for b in blocks[:-1]])
        return Rows(
            row=np.concatenate([b.row + o for b, o in zip(blocks, offsets)]),
            col=np.concatenate([b.col for b in blocks]),
            val=np.concatenate([b.val for b in blocks]),
            lo=np.concatenate([b.lo for b in blocks]),
            hi=np.concatenate([b.hi for b in blocks]),
        )


@dataclass(frozen=True)
class Solution:
    """``x`` is None when no feasible point was found within the limits;
    ``optimal`` is False when a limit stopped the solve; ``infeasible``: HiGHS proved
    that no point exists."""

    x: np.ndarray | None
    optimal: bool
    message: str
    infeasible: bool = False


def check_limits(time_limit_s: object, node_limit: object) -> tuple[float | None, int | None]:
    """Validate a controller's solver limits (None: no such limit)."""
    t = None if time_limit_s is None else check_positive("time_limit_s", time_limit_s, maximum=1e6, unit="s")
    n = None if node_limit is None else check_integer("node_limit", node_limit, minimum=1, maximum=10**9)
    return t, n


def solve(
    cost: np.ndarray,
    rows: "list[tuple[dict[int, float], float, float]] | Rows",
    lower: np.ndarray,
    upper: np.ndarray,
    integer: np.ndarray,
    *,
    node_limit: int | None = DEFAULT_NODE_LIMIT,
    deadline: float | None = None,
    mip_rel_gap: float = 1e-6,
) -> Solution:
    """Minimise ``cost @ x`` subject to ``lo <= row @ x <= hi`` for every
    ``(row, lo, hi)`` in ``rows`` (row: {variable index: coefficient}),
    ``lower <= x <= upper`` and integrality where ``integer`` is True.

    ``deadline`` is a :func:`time.perf_counter` instant by which the call
    returns (None: no wall-clock limit, the result is repeatable)."""
    n = len(cost)
    constraints = []
    if isinstance(rows, Rows):
        if len(rows.lo):
            matrix = coo_array((rows.val, (rows.row, rows.col)), shape=(len(rows.lo), n)).tocsr()
            constraints.append(LinearConstraint(matrix, rows.lo, rows.hi))
    elif rows:
        data, indices, indptr = [], [], [0]
        for row, _, _ in rows:
            indices.extend(row.keys())
            data.extend(row.values())
            indptr.append(len(indices))
        matrix = csr_array((np.asarray(data, float), np.asarray(indices, int), np.asarray(indptr, int)), shape=(len(rows), n))
        lo = np.array([r[1] for r in rows], dtype=float)
        hi = np.array([r[2] for r in rows], dtype=float)
        constraints.append(LinearConstraint(matrix, lo, hi))
    options: dict[str, object] = {"mip_rel_gap": mip_rel_gap, "presolve": True}
    if node_limit is not None:
        options["node_limit"] = int(node_limit)
    problem = (np.asarray(cost, dtype=float), np.asarray(integer, dtype=int), Bounds(lower, upper), constraints)
    if deadline is None:
        return _run(problem, options)
    return _run_until(problem, options, deadline)


def _run(problem: tuple, options: dict[str, object]) -> Solution:
    cost, integrality, bounds, constraints = problem
    with quiet_stdout():
        result = milp(cost, integrality=integrality, bounds=bounds, constraints=constraints, options=options)
    x = None if result.x is None else np.asarray(result.x, dtype=float)
    return Solution(x=x, optimal=result.status == 0, message=str(result.message), infeasible=result.status == 2)


def _child(conn, problem: tuple, options: dict[str, object]) -> None:
    try:
        result: object = _run(problem, options)
    except Exception as err:  # noqa: BLE001 - handed to the parent, which raises it
        result = err
    conn.send(result)
    conn.close()


def _run_until(problem: tuple, options: dict[str, object], deadline: float) -> Solution:
    """Solve in a forked child and stop it at ``deadline``; in-process (HiGHS's
    own limit only) where ``fork`` is not available."""
    _reap()
    remaining = deadline - time.perf_counter()
    if remaining <= _RESERVE_S:
        return Solution(x=None, optimal=False, message="wall-clock limit reached before the solve")
    options = {**options, "time_limit": _HIGHS_SHARE * remaining}
    if "fork" not in multiprocessing.get_all_start_methods():
        return _run(problem, options)
    ctx = multiprocessing.get_context("fork")
    receive, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_child, args=(send, problem, options), daemon=True)
    child.start()
    send.close()
    try:
        wait = deadline - max(_RESERVE_S, _RESERVE_SHARE * remaining) - time.perf_counter()
        if wait > 0 and receive.poll(wait):
            try:
                result = receive.recv()
            except EOFError:  # the child died without an answer
                return Solution(x=None, optimal=False, message="the solver process ended without a result")
            if isinstance(result, Exception):
                raise result
            return result
        return Solution(x=None, optimal=False, message="wall-clock limit reached; solve stopped")
    finally:
        receive.close()
        if child.is_alive():
            child.kill()  # reaped at a later call: waiting for it to exit would spend the caller's budget
            _stopped.append(child)
        else:
            child.join()


def _reap() -> None:
    """Collect stopped solver processes that have exited since."""
    for child in list(_stopped):
        child.join(timeout=0)
        if child.exitcode is not None:
            _stopped.remove(child)
