"""One checked linear solve of the elastic system: factor, solve, judge the residual.

Two things make a correct answer look wrong in double precision
(docs/reliability.md):

- **the residual floor** (:mod:`ffdem.solvers.accuracy`): ``K x − F`` cannot
  be evaluated below about ``ε‖|K||x|‖``; a solve is held to
  ``max(tol, FLOOR_FACTOR × floor)``, not to a ``tol`` no solver can certify;
- **rounding-level pivots**: once :func:`~ffdem.analyses.supports.plan_supports`
  has found every part supported, the elastic K is positive definite in exact
  arithmetic (every contact joins its blocks in all six relative DOFs with
  k_n, k_s > 0). A direct factor that still meets a non-positive pivot met one
  of rounding size: springs with k_s / k_n near ε make some pivots
  ``k_s − (k_n-sized terms that cancel)``. Calling that a mechanism would be
  wrong; the factor is retried with every diagonal raised by
  :data:`PIVOT_SHIFT` of itself (a perturbation of the size of the rounding
  already in K), refined against the true K, and the residual check decides:
  loads that reach the soft modes leave a residual far above the floor and
  the solve fails with :class:`~ffdem.errors.SolverError` saying why.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..errors import MechanismError, SolverError
from ..solvers.accuracy import attainable, residual_floor
from ..solvers.base import LinearSolver

log = logging.getLogger(__name__)

#: Relative diagonal raise for a factor retried after a rounding-level pivot.
PIVOT_SHIFT = 1e-12
#: Iterative-refinement steps tried while the residual exceeds what is attainable.
REFINE_STEPS = 2


@dataclass(frozen=True)
class Solved:
    """A checked solution: ``x``, its relative residual, its floor, what was done."""

    x: np.ndarray
    residual: float
    floor: float
    shifted: bool
    refined: int
    factor_time: float
    solve_time: float


def _rel(K: Any, x: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(K @ x - b)) / max(float(np.linalg.norm(b)), 1e-300)


def _factor(solver: LinearSolver, K: Any, B: np.ndarray | None, block_rows: bool) -> bool:
    """Factor K; True when the factor is of the diagonally shifted K (see module)."""
    try:
        solver.factorize(K, near_nullspace=B)
        return False
    except MechanismError as exc:
        if block_rows:  # iterative solvers do not fail on pivots
            raise
        d = np.abs(K.diagonal())
        log.info("direct factor met a non-positive pivot (%s); retrying with the diagonal "
                 "raised by %.0e of itself", exc, PIVOT_SHIFT)  # fmt: skip
        Ks = (sp.csr_matrix(K) + sp.diags(PIVOT_SHIFT * d)).tocsr()
        Ks.sort_indices()
        try:
            solver.factorize(Ks, near_nullspace=B)
        except MechanismError:
            raise exc from None
        return True


def checked_solve(
    solver: LinearSolver,
    K: Any,
    rhs: np.ndarray,
    tol: float,
    B: np.ndarray | None = None,
    block_rows: bool = False,
) -> Solved:
    """Factor K, solve ``K x = rhs``, and check the residual against what is attainable.

    Parameters
    ----------
    solver : LinearSolver
    K : (n, n) sparse
        Condensed (direct) or block-reduced (AMG) stiffness, N/m, N, N·m.
    rhs : (n,) float
    tol : float
        Relative residual asked for.
    B : (n, 6) float, optional
        Near-null space (block-reduced solvers).

    Raises
    ------
    SolverError
        Non-finite values, or a residual above ``max(tol, FLOOR_FACTOR × floor)``.
    MechanismError
        A non-positive pivot that remains after the diagonal shift.
    """
    t = time.perf_counter()
    shifted = _factor(solver, K, B, block_rows)
    t_factor = time.perf_counter() - t
    t = time.perf_counter()
    x = solver.solve(rhs)
    t_solve = time.perf_counter() - t
    if not np.all(np.isfinite(x)):
        raise SolverError(f"the linear solve ({solver.name}) returned non-finite values")
    # An iterative solver has just measured both on the same K and x.
    known = solver.known_residual(x) if block_rows else None
    res, floor = known if known is not None else (_rel(K, x, rhs), residual_floor(K, x, rhs))
    refined = 0
    while res > attainable(tol, floor) and refined < REFINE_STEPS and not block_rows:
        x_new = x + solver.solve(rhs - K @ x)
        res_new = _rel(K, x_new, rhs) if np.all(np.isfinite(x_new)) else np.inf
        refined += 1
        if not res_new < res:
            break  # keep the best iterate
        x, res = x_new, res_new
        floor = residual_floor(K, x, rhs)
    if res > attainable(tol, floor) and np.linalg.norm(rhs) > 0:
        why = (
            "; the stiffness is singular to double precision (a rounding-level pivot: "
            "spring ratios such as k_s / k_n near 1e-16) and the loads reach its soft modes"
            if shifted
            else "; the stiffness is ill-conditioned"
        )
        raise SolverError(
            f"linear solve residual {res:.2e} exceeds tol {tol:g} and the attainable "
            f"floor {floor:.2e} ({solver.name}){why}"
        )
    return Solved(x, res, floor, shifted, refined, t_factor, t_solve)


__all__ = ["PIVOT_SHIFT", "Solved", "checked_solve"]
