"""What a residual check can ask of a solve in double precision (docs/reliability.md).

Evaluating ``b − A x`` in floating point makes an error of about
``ε·(|A||x|)_i`` in row i, whatever solver produced x: no solution can be
certified below the *residual floor*

    floor = ε ‖|A| |x|‖₂ / ‖b‖₂ .

Where the stiffness contrast makes ``‖|A||x|‖ ≫ ‖b‖`` (a long chain of
springs, a soft layer that moves far under loads that stiff rows carry), the
floor exceeds a tight ``tol``; a solve is then judged converged at
:data:`FLOOR_FACTOR` times its floor instead of being refused (CHOLMOD and
SuperLU left 0.1–0.3 × the floor on chains of 50 to 400 blocks; iterative
refinement did not lower it), and reports both in ``info``. The benchmark suite uses the same number
(:func:`ffdem.benchmarks.runner.residual_floor`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

from ..assembly.lean import resolve_backend

#: A residual within this multiple of the floor is as good as double precision certifies.
FLOOR_FACTOR = 4.0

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
    """The relative residual a solve is held to: ``max(tol, FLOOR_FACTOR · floor)``."""
    return max(float(tol), FLOOR_FACTOR * float(floor))


__all__ = ["EPS", "FLOOR_FACTOR", "abs_matvec", "attainable", "residual_floor"]
