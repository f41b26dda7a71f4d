"""One checked linear solve of the elastic system: factor, solve, judge the residual.

Two things make a correct answer look wrong in double precision
(docs/reliability.md):

- **the residual floor** (:mod:`ffdem.solvers.accuracy`): ``K x − F`` cannot
  be evaluated below about ``ε‖|K||x|‖``. A direct solve above
  ``max(tol, FLOOR_FACTOR × floor)`` is refined (:data:`REFINE_STEPS`); then
  the answer is judged by
  :func:`~ffdem.solvers.accuracy.judge`: within ``FLOOR_FACTOR`` × the floor
  it is the best double precision certifies and is returned with an
  :class:`~ffdem.errors.AccuracyWarning` that names the residual, the floor,
  ``tol`` and an estimate of the displacements' error (the size of one
  refinement correction), unless residual or floor exceed
  :data:`~ffdem.solvers.accuracy.MAX_RESIDUAL` (1 % of the loads out of
  balance) or the estimate :data:`~ffdem.solvers.accuracy.MAX_ERROR`: then,
  as for a residual above the floor, the solve is a
  :class:`~ffdem.errors.SolverError`. ``solver.info`` (and so
  ``Result.info``) gets ``tol_met`` and, where ``tol`` was missed,
  ``error_estimate``;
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

Equilibrium: the reactions ffdem reports balance the applied loads up to the
rigid-body projection ``Rᵀ (K x − b)`` of the free rows' residual (a rigid
motion strains no spring, so ``Rᵀ K = 0`` on the whole system) plus the
rounding of the spring forces, which is the floor's: the accepted
``max(residual, floor)`` bounds both, relative to the loads, and no separate
check on the condensed system could say more without the rigid modes of its
rows.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..errors import MechanismError, SolverError
from ..solvers.accuracy import (
    ESTIMATE_RTOL,
    FLOOR_FACTOR,
    attainable,
    error_estimate,
    judge,
    residual_floor,
    tol_met,
)
from ..solvers.base import LinearSolver

log = logging.getLogger(__name__)

#: Relative diagonal raise for a factor retried after a rounding-level pivot.
PIVOT_SHIFT = 1e-12
#: Iterative-refinement steps tried while the residual exceeds what is attainable (direct).
REFINE_STEPS = 2


@dataclass(frozen=True)
class Solved:
    """A checked solution: ``x``, its relative residual, its floor, what was done.

    ``tol_met`` is False for an answer returned with an
    :class:`~ffdem.errors.AccuracyWarning`; ``error_estimate`` is then the
    estimated relative error of x (None where ``tol`` was met, or where the
    estimate's solve failed).
    """

    x: np.ndarray
    residual: float
    floor: float
    shifted: bool
    refined: int
    factor_time: float
    solve_time: float
    tol_met: bool = True
    error_estimate: float | None = None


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
    """Factor K, solve ``K x = rhs``, and judge the answer (module docstring).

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

    Warns
    -----
    AccuracyWarning
        ``tol`` missed (or not certifiable: a floor above it) by an answer at
        its floor and within the bounds of :func:`~ffdem.solvers.accuracy.judge`.

    Raises
    ------
    SolverError
        Non-finite values, a residual above ``max(tol, FLOOR_FACTOR × floor)``,
        or one at its floor past ``MAX_RESIDUAL`` / ``MAX_ERROR``.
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
    estimate: float | None = None  # of the error of the current x
    # Refinement only below the floor's reach: at the floor the residual is rounding, and
    # steps chosen by it made the answer worse (contrast 1e12: residual 1.2e-3 → 9.2e-4,
    # error 1.6e-3 → 4.6e-3 against an 80-digit solution of the same K; a session
    # measurement, 2026-12-25).
    while res > attainable(tol, floor) and refined < REFINE_STEPS and not block_rows:
        dx = solver.solve(rhs - K @ x)
        estimate = error_estimate(dx, x)
        x_new = x + dx
        res_new = _rel(K, x_new, rhs) if np.all(np.isfinite(x_new)) else np.inf
        refined += 1
        if not res_new < res:
            break  # keep the best iterate (its error estimate is the one just made)
        x, res, estimate = x_new, res_new, None
        floor = residual_floor(K, x, rhs)
    met = tol_met(res, floor, tol) or not np.linalg.norm(rhs) > 0
    if not met:
        if estimate is None and res <= FLOOR_FACTOR * floor:  # it will be returned or judged
            estimate = _estimate(solver, K, x, rhs, block_rows)
        why = (
            "; the stiffness is singular to double precision (a rounding-level pivot: "
            "spring ratios such as k_s / k_n near 1e-16) and the loads reach its soft modes"
            if shifted
            else "; the stiffness is ill-conditioned"
        )
        if block_rows and solver.info.get("cg_indefinite") and estimate is None:
            raise SolverError(
                f"the linear solve ({solver.name}) missed tol {tol:g} (relative residual "
                f"{res:.2e}, floor {floor:.2e}) after its CG met a negative curvature, and "
                "no error estimate could be made: the matrix or its preconditioner is not "
                "positive definite in double precision; use method='direct'"
            )
        judge(res, floor, tol, f"the linear solve ({solver.name})", estimate, why)
    solver.info["tol_met"] = met
    if met:
        solver.info.pop("error_estimate", None)
        estimate = None
    else:
        solver.info["error_estimate"] = estimate
    return Solved(x, res, floor, shifted, refined, t_factor, t_solve, met, estimate)


def _estimate(
    solver: LinearSolver, K: Any, x: np.ndarray, rhs: np.ndarray, block_rows: bool
) -> float | None:
    """Relative error of x from one correction ``K⁻¹ (rhs − K x)`` (None if its solve fails).

    A direct factor solves for it exactly; an iterative solver to
    :data:`~ffdem.solvers.accuracy.ESTIMATE_RTOL` (a few iterations), with
    its ``info`` of the solve itself kept.
    """
    kept = dict(solver.info)
    try:
        r = rhs - K @ x
        dx = solver.solve_to(r, ESTIMATE_RTOL) if block_rows else solver.solve(r)
    except SolverError as exc:
        log.info("no error estimate: its correction solve failed (%s)", exc)
        return None
    finally:
        solver.info.clear()
        solver.info.update(kept)
    return error_estimate(dx, x)


__all__ = ["PIVOT_SHIFT", "Solved", "checked_solve"]
