"""A thin wrapper over SciPy's ``milp`` (HiGHS) shared by the MILP controllers."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, milp
from scipy.sparse import csr_array


@dataclass(frozen=True)
class Solution:
    """``x`` is None when HiGHS found no feasible point; ``optimal`` is False when it
    stopped at the time limit with one."""

    x: np.ndarray | None
    optimal: bool
    message: str


def solve(
    cost: np.ndarray,
    rows: list[tuple[dict[int, float], float, float]],
    lower: np.ndarray,
    upper: np.ndarray,
    integer: np.ndarray,
    time_limit_s: float,
    mip_rel_gap: float = 1e-6,
) -> Solution:
    """Minimise ``cost @ x`` subject to ``lo <= row @ x <= hi`` for every
    ``(row, lo, hi)`` in ``rows`` (row: {variable index: coefficient}),
    ``lower <= x <= upper`` and integrality where ``integer`` is True."""
    if not (np.isfinite(time_limit_s) and time_limit_s > 0):
        raise ValueError(f"time_limit_s must be a finite number > 0 s, got {time_limit_s!r}")
    n = len(cost)
    constraints = []
    if rows:
        data, indices, indptr = [], [], [0]
        for row, _, _ in rows:
            indices.extend(row.keys())
            data.extend(row.values())
            indptr.append(len(indices))
        matrix = csr_array((np.asarray(data, float), np.asarray(indices, int), np.asarray(indptr, int)), shape=(len(rows), n))
        lo = np.array([r[1] for r in rows], dtype=float)
        hi = np.array([r[2] for r in rows], dtype=float)
        constraints.append(LinearConstraint(matrix, lo, hi))
    result = milp(
        np.asarray(cost, dtype=float),
        integrality=np.asarray(integer, dtype=int),
        bounds=Bounds(lower, upper),
        constraints=constraints,
        options={"time_limit": float(time_limit_s), "mip_rel_gap": mip_rel_gap, "presolve": True},
    )
    x = None if result.x is None else np.asarray(result.x, dtype=float)
    return Solution(x=x, optimal=result.status == 0, message=str(result.message))
