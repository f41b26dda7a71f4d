"""What a residual check can ask of a solve in double precision (docs/reliability.md).

Evaluating ``b − A x`` in floating point makes an error of about
``ε·(|A||x|)_i`` in row i, whatever solver produced x: no solution can be
certified below the *residual floor*

    floor = ε ‖|A| |x|‖₂ / ‖b‖₂ .

Where the stiffness contrast makes ``‖|A||x|‖ ≫ ‖b‖`` (a long chain of
springs, a soft layer that moves far under loads that stiff rows carry), the
floor exceeds a tight ``tol``; a solve is then returned at up to
:data:`FLOOR_FACTOR` times its floor, with a warning, instead of being
refused (CHOLMOD and SuperLU left 0.1–0.3 × the floor on chains of 50 to 400
blocks; iterative refinement did not lower it), and reports both in
``info``. The benchmark suite uses the same number
(:func:`ffdem.benchmarks.runner.residual_floor`).

What a solve may return (:func:`judge`; docs/reliability.md, "The residual
floor"):

- the residual and the floor both within ``tol``: the answer, silently;
- a residual above ``tol`` and above ``FLOOR_FACTOR`` × the floor: the solver
  fell short of what double precision allows, a :class:`~ffdem.errors.SolverError`;
- a residual above ``tol`` (or a floor above it) but within ``FLOOR_FACTOR``
  × the floor: the best that double precision can certify. It is returned
  with an :class:`~ffdem.errors.AccuracyWarning` naming the residual
  achieved, the floor, ``tol`` and an estimate of the displacements' error,
  as long as the residual and the floor stay within :data:`MAX_RESIDUAL`
  and the error estimate within :data:`MAX_ERROR`; past either it is a
  :class:`~ffdem.errors.SolverError`: the answer is then set by rounding,
  not by the model.

The floor is the unbalanced force that rounding the products ``K x`` alone
makes, relative to the loads; it is also what a relative perturbation of
K's entries by ε (their rounding at assembly) does to equilibrium. A
returned answer is therefore in equilibrium with the loads to about
``max(residual, floor)`` of them, and its reactions balance the applied
loads to that fraction (the unbalanced force is the rigid-body projection of
the residual, at most √(blocks) times its norm): no solver can promise more.
"""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..assembly.lean import resolve_backend
from ..errors import AccuracyWarning, SolverError

#: A residual within this multiple of the floor is as good as double precision certifies.
FLOOR_FACTOR = 4.0

#: The largest relative residual (and residual floor) a solve that misses its
#: ``tol`` may be returned at, with an :class:`~ffdem.errors.AccuracyWarning`;
#: past it the solve is a :class:`~ffdem.errors.SolverError`. At 1e-2 the
#: unbalanced force is 1 % of the applied loads, a thousand times 3DEC's
#: default equilibrium ratio (1e-5) and of the order of the uncertainty of the
#: loads and joint stiffnesses a model is built from: past it the numerical
#: error is as large as the data's and the reactions, tractions and stresses
#: are no equilibrium state of the model. The cases on either side, as measured
#: in the session that set the bound (2026-12-25; the 80-digit references were a
#: session script, not in the repository; tol 1e-10): a 1000-block cantilever
#: under a tip shear (residual 1.4e-5,
#: floor 5.6e-5, displacement error 5.7e-6, estimated 3.1e-6) and a 2 × 2 × 6
#: column with k_n 10¹² times stiffer in its upper half under a vertical load
#: (residual 1.2e-3, floor 3.3e-3, error 1.6e-3 direct and 6.1e-3 AMG
#: against an 80-digit solution of the same K, estimated 5.8e-3 and 7.0e-3)
#: are usable and returned with the warning; the same column under a lateral
#: load (residual 1.5e-2, floor 7.8e-2, reactions 3.5 % out of balance) and
#: a 2 × 2 × 2 grid at
#: k_s / k_n = 1e-16 under a lateral load (residual 1.0, floor 3.2,
#: displacements 28 % off, reactions balancing 2.9 N of 4 N) or a layer of
#: 1e-6 Pa/m joints in a 1e9 Pa/m grid (residual 0.7–1.2) are not.
#: tests/solvers/test_acceptance.py.
MAX_RESIDUAL = 1e-2

#: The largest estimated relative error of the displacements
#: (:func:`error_estimate`) a solve that misses its ``tol`` may be returned at:
#: past 10 % the displacements do not have one significant digit.
MAX_ERROR = 1e-1

#: Relative residual to which an iterative solver solves for the correction
#: of :func:`error_estimate`: the estimate needs its size, not its digits.
ESTIMATE_RTOL = 0.1

EPS = float(np.finfo(float).eps)


def residual_floor(A: Any, x: np.ndarray, b: np.ndarray) -> float:
    """``ε ‖|A||x|‖ / ‖b‖`` (0 for b = 0): the smallest certifiable relative residual.

    Parameters
    ----------
    A : (n, n) sparse matrix
    x, b : (n,) float
    """
    nb = float(np.linalg.norm(b))
    if nb == 0 or not np.all(np.isfinite(x)):
        return 0.0
    return EPS * float(np.linalg.norm(abs_matvec(A, np.abs(x)))) / nb


#: Rows of A per slice in :func:`abs_matvec` (BSR: block rows).
_ROWS_PER_SLICE = 1 << 13


def abs_matvec(A: Any, y: np.ndarray, use_numba: bool | None = None) -> np.ndarray:
    """``|A| y`` for a CSR or BSR matrix, without a copy of A's values.

    ``abs(A)`` would copy all of A's values (as large as the matrix itself,
    at the end of a solve when the preconditioner is also alive). With numba
    (:mod:`._numba_accuracy`; None: when available) one loop reads A's arrays
    in place; the numpy path takes a slice of rows at a time, with a
    temporary of a few MB. Both sum every row in scipy's order: the values
    of ``abs(A) @ y``.

    Parameters
    ----------
    A : (n, m) sparse matrix; other types fall back to ``abs(A) @ y``
    y : (m,) float
    use_numba : bool or None
    """
    if not (sp.isspmatrix_csr(A) or sp.isspmatrix_bsr(A)):
        return np.asarray(abs(A) @ y)
    bsr = sp.isspmatrix_bsr(A)
    if A.dtype == np.float64 and np.asarray(y).dtype == np.float64 and resolve_backend(use_numba):
        from . import _numba_accuracy

        data = A.data if bsr else A.data.reshape(-1, 1, 1)
        six = data.shape[1:] == (6, 6)
        kernel = _numba_accuracy.abs_bsr6_matvec if six else _numba_accuracy.abs_bsr_matvec
        return kernel(A.indptr, A.indices, data, np.ascontiguousarray(y), A.shape[0])
    br = A.blocksize[0] if bsr else 1
    n_rows = len(A.indptr) - 1
    out = np.empty(A.shape[0], dtype=np.result_type(A.dtype, y.dtype))
    for r0 in range(0, n_rows, _ROWS_PER_SLICE):
        r1 = min(n_rows, r0 + _ROWS_PER_SLICE)
        p0, p1 = int(A.indptr[r0]), int(A.indptr[r1])
        parts = (np.abs(A.data[p0:p1]), A.indices[p0:p1], A.indptr[r0 : r1 + 1] - p0)
        shape = (br * (r1 - r0), A.shape[1])
        if bsr:
            S: Any = sp.bsr_matrix(parts, shape=shape, blocksize=A.blocksize)
        else:
            S = sp.csr_matrix(parts, shape=shape)
        out[br * r0 : br * r1] = S @ y
    return out


def attainable(tol: float, floor: float) -> float:
    """What a solver can reach: ``max(tol, FLOOR_FACTOR · floor)``.

    An iterative solver stops there (a residual below the floor cannot be
    certified); whether its answer is returned, and with what warning, is
    :func:`judge`'s decision.
    """
    return max(float(tol), FLOOR_FACTOR * float(floor))


def accepted(tol: float, floor: float) -> float:
    """The largest relative residual a solve is returned at: :func:`attainable`, capped.

    ``max(tol, min(FLOOR_FACTOR · floor, MAX_RESIDUAL))``: a residual above
    ``tol`` but within this comes with an :class:`~ffdem.errors.AccuracyWarning`
    (:func:`judge`).
    """
    return max(float(tol), min(FLOOR_FACTOR * float(floor), MAX_RESIDUAL))


def tol_met(residual: float, floor: float, tol: float) -> bool:
    """True when ``tol`` is met and certifiable: the residual and its floor both within it."""
    return bool(residual <= tol and floor <= tol)


def error_estimate(dx: np.ndarray, x: np.ndarray) -> float:
    """``‖dx‖∞ / ‖x‖∞`` for the correction ``dx ≈ K⁻¹ (b − K x)`` of ``x``.

    The correction of one step of iterative refinement is the error of x to
    the accuracy that the residual ``b − K x`` is known: its order of
    magnitude at the floor, where that residual is mostly rounding (on the
    column and cantilever cases of :data:`MAX_RESIDUAL` it was within 0.3–4
    times the error against an 80-digit solution, in a session measurement). ∞ for a non-finite
    correction, 0 for x = 0 = dx.
    """
    if not np.all(np.isfinite(dx)):
        return float("inf")
    nx = float(np.max(np.abs(x))) if x.size else 0.0
    nd = float(np.max(np.abs(dx))) if dx.size else 0.0
    return nd / nx if nx > 0 else (0.0 if nd == 0 else float("inf"))


def accuracy_message(
    residual: float,
    floor: float,
    tol: float,
    what: str,
    estimate: float | None = None,
    in_info: bool = True,
) -> str:
    """What a solve that missed ``tol`` achieved, in words (the :class:`AccuracyWarning`'s).

    ``in_info``: the solve's ``Result.info`` says so too (``tol_met`` False).
    """
    est = (
        f"; estimated relative error of the displacements {estimate:.1e}"
        if estimate is not None
        else ""
    )
    tail = "; info['tol_met'] is False" if in_info else ""
    return (
        f"{what} reached a relative residual of {residual:.2e}, not the tol {tol:g} asked "
        f"for: double precision cannot certify less than the residual floor {floor:.2e} on "
        "this model (a large stiffness contrast, or many blocks in a chain, makes the "
        "internal forces far larger than the loads). The answer balances the loads to about "
        f"{max(residual, floor):.1e} of them{est}{tail}"
    )


def judge(
    residual: float,
    floor: float,
    tol: float,
    what: str,
    estimate: float | None = None,
    why: str = "",
) -> bool:
    """The acceptance rule of a solve (module docstring): True when ``tol`` is met.

    Parameters
    ----------
    residual, floor : float
        Relative residual ``‖b − K x‖ / ‖b‖`` of the answer and its floor.
    tol : float
        Relative residual asked for.
    what : str
        The solve, for the messages (``"the linear solve (cholmod)"``).
    estimate : float, optional
        Estimated relative error of the displacements (:func:`error_estimate`).
    why : str
        Appended to the message of a residual above the floor.

    Returns
    -------
    bool
        True when ``tol`` is met (:func:`tol_met`); False when the answer is
        returned with an :class:`~ffdem.errors.AccuracyWarning` (issued here).

    Raises
    ------
    SolverError
        A residual above ``tol`` and ``FLOOR_FACTOR`` × the floor (the solver
        fell short), or one at the floor past :data:`MAX_RESIDUAL` or
        :data:`MAX_ERROR` (double precision cannot resolve the model).
    """
    if tol_met(residual, floor, tol):
        return True
    if not (np.isfinite(residual) and np.isfinite(floor)):
        raise SolverError(f"{what} gave a non-finite residual ({residual}, floor {floor})")
    if residual > attainable(tol, floor):
        raise SolverError(
            f"{what}: residual {residual:.2e} exceeds tol {tol:g} and the attainable "
            f"floor {floor:.2e} ({FLOOR_FACTOR:g} × the floor is accepted){why}"
        )
    reached = max(residual, floor)
    if reached > max(tol, MAX_RESIDUAL) or (estimate is not None and estimate > MAX_ERROR):
        est = (
            ""
            if estimate is None
            else f", estimated relative error of the displacements {estimate:.1e}"
        )
        raise SolverError(
            f"{what} cannot resolve this model in double precision: relative residual "
            f"{residual:.2e}, residual floor {floor:.2e} (the smallest residual double "
            f"precision can certify here){est}, tol {tol:g}. Past a residual of "
            f"{MAX_RESIDUAL:g} (or an error of {MAX_ERROR:g}) the answer is set by rounding, "
            "not by the model: the ratio of the stiffest to the softest springs (or the "
            f"number of blocks in a chain) is too large for double precision{why}"
        )
    warn_user(accuracy_message(residual, floor, tol, what, estimate), AccuracyWarning)
    return False


_PACKAGE_DIR = str(Path(__file__).resolve().parents[1]) + os.sep


def warn_user(message: str, category: type[Warning]) -> None:
    """``warnings.warn`` at the first frame outside ffdem (the user's call of ``ffdem.solve``)."""
    frame: Any = sys._getframe(0)
    level = 1
    while frame is not None and str(Path(frame.f_code.co_filename).resolve()).startswith(
        _PACKAGE_DIR
    ):
        frame = frame.f_back
        level += 1
    warnings.warn(message, category, stacklevel=level)


__all__ = [
    "EPS",
    "ESTIMATE_RTOL",
    "FLOOR_FACTOR",
    "MAX_ERROR",
    "MAX_RESIDUAL",
    "abs_matvec",
    "accepted",
    "accuracy_message",
    "attainable",
    "error_estimate",
    "judge",
    "residual_floor",
    "tol_met",
    "warn_user",
]
