"""Direct sparse solvers: CHOLMOD (scikit-sparse) and a SciPy fallback.

CHOLMOD choices follow the measurements of docs/theory.md §12.4:

- the symbolic analysis is done once per sparsity pattern and reused for new
  values (ffdem keeps one pattern per model, explicit zeros included);
- supernodal mode, so that a matrix that is not positive definite raises
  instead of being LDLᵀ-factored silently;
- nested-dissection ordering (``nesdis``; metis is as good, AMD worse);
- 64-bit indices when the factor may exceed 2³¹ entries;
- a warning when the BLAS under CHOLMOD is the reference BLAS.
"""

from __future__ import annotations

import logging
import os
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import InputError, MechanismError, SolverError
from .base import LinearSolver
from .blas import system_blas_kind

log = logging.getLogger(__name__)

try:
    from sksparse import cholmod as _cholmod

    HAVE_CHOLMOD = True
except ImportError:  # pragma: no cover - depends on the machine
    _cholmod = None
    HAVE_CHOLMOD = False

_warned: set[str] = set()

#: Direct back ends accepted by :func:`direct_solver` and ``solve(backend=...)``.
BACKENDS = ("auto", "cholmod", "superlu", "scipy")
#: CHOLMOD fill-reducing orderings.
ORDERINGS = ("nesdis", "metis", "amd", "colamd", "natural", "default", "best")

#: DOF count above which 64-bit indices are used. docs/theory.md §12.4: nnz(L) of
#: block lattices passing 2³¹ between 125k and 216k blocks (750k–1.3M DOFs); this
#: threshold stays below that with margin. A 32-bit analysis that CHOLMOD still
#: finds too large is retried with 64-bit indices.
LONG_INDEX_DOFS = 600_000


#: Message of the one warning a process gets when CHOLMOD would have been used.
NO_CHOLMOD = (
    "scikit-sparse (CHOLMOD) is not installed: method='auto' uses AMG and "
    "method='direct' SciPy's SuperLU, which is 20-40x slower than CHOLMOD. "
    "pip install 'ffdem[cholmod]' after apt-get install libsuitesparse-dev."
)

_PACKAGE_DIR = str(Path(__file__).resolve().parents[1]) + os.sep


def _user_stacklevel() -> int:
    """``stacklevel`` of the first frame outside ffdem, seen from :func:`_warn_once`.

    The depth from ``ffdem.solve`` to here differs between the linear, Newton
    and auto paths, so it is counted instead of fixed: the warning then points
    at the user's own line (the call of ``ffdem.solve``).
    """
    frame = sys._getframe(1)  # _warn_once
    level = 1
    while frame is not None and str(Path(frame.f_code.co_filename).resolve()).startswith(
        _PACKAGE_DIR
    ):
        frame = frame.f_back  # type: ignore[assignment]
        level += 1
    return level


def _warn_once(key: str, message: str, category: type[Warning] = RuntimeWarning) -> None:
    """One warning per ``key`` and process, at the user's line (not also a log line)."""
    if key in _warned:
        return
    _warned.add(key)
    log.debug(message)
    warnings.warn(message, category, stacklevel=_user_stacklevel())


def _needs_long(A: sp.csr_matrix) -> bool:
    return bool(A.shape[0] > LONG_INDEX_DOFS)


def _as_csc(A: sp.csr_matrix, index_dtype: type) -> sp.csc_matrix:
    """The CSC view of a symmetric CSR matrix (same arrays), with the wanted index type.

    The attributes are set directly because SciPy's constructor may recast the
    index arrays to the smallest type that fits, which defeats ``use_long``.
    """
    csc = sp.csc_matrix(A.shape)
    csc.data = A.data
    csc.indices = A.indices.astype(index_dtype, copy=False)
    csc.indptr = A.indptr.astype(index_dtype, copy=False)
    return csc


class CholmodSolver(LinearSolver):
    """Supernodal Cholesky through CHOLMOD, reusing the analysis per pattern.

    Parameters
    ----------
    ordering : str
        CHOLMOD ordering method: ``"nesdis"`` (default), ``"metis"``, ``"amd"``, ...
    use_long : bool or None
        Force 64-bit indices; ``None`` uses them above ``LONG_INDEX_DOFS`` DOFs,
        or when a 32-bit analysis is reported too large.
    """

    name = "cholmod"

    def __init__(self, ordering: str = "nesdis", use_long: bool | None = None) -> None:
        super().__init__()
        if not HAVE_CHOLMOD:
            raise SolverError("scikit-sparse (CHOLMOD) is not installed")
        if ordering not in ORDERINGS:
            raise InputError(f"unknown CHOLMOD ordering {ordering!r}; use one of {ORDERINGS}")
        self.ordering = ordering
        self.use_long = use_long
        self._factor: Any = None
        self._structure: tuple[np.ndarray, np.ndarray] | None = None
        self._long = False
        self.n_analyses = 0
        kind = system_blas_kind()
        self.info["blas"] = kind
        if kind == "reference":
            _warn_once(
                "refblas",
                "CHOLMOD is running on the reference BLAS (libblas.so.3 from Debian's "
                "'libblas3'); factorisation is ~20x slower than with OpenBLAS. Install "
                "libopenblas0-pthread (or libopenblas-dev).",
            )

    def _same_structure(self, A: sp.csr_matrix) -> bool:
        if self._structure is None:
            return False
        indptr, indices = self._structure
        if A.indptr is indptr and A.indices is indices:
            return True
        return bool(np.array_equal(A.indptr, indptr) and np.array_equal(A.indices, indices))

    def factorize(self, A: sp.spmatrix, near_nullspace: np.ndarray | None = None) -> None:
        A = A.tocsr() if not sp.isspmatrix_csr(A) else A
        long = self.use_long if self.use_long is not None else _needs_long(A)
        csc = _as_csc(A, np.int64 if long else np.int32)
        assert _cholmod is not None
        if self._factor is None or not self._same_structure(A):
            try:
                self._factor = _cholmod.analyze(
                    csc, mode="supernodal", ordering_method=self.ordering, use_long=long
                )
            except _cholmod.CholmodTooLargeError:
                if long:
                    raise
                long = True
                csc = _as_csc(A, np.int64)
                self._factor = _cholmod.analyze(
                    csc, mode="supernodal", ordering_method=self.ordering, use_long=True
                )
            self._structure = (A.indptr, A.indices)
            self._long = long
            self.n_analyses += 1
        elif self._long != long:
            long = self._long
            csc = _as_csc(A, np.int64 if long else np.int32)
        try:
            self._factor.cholesky_inplace(csc)
        except _cholmod.CholmodNotPositiveDefiniteError as exc:
            raise MechanismError(
                f"the stiffness matrix is not positive definite ({exc}); the model has a "
                "mechanism or an unsupported part"
            ) from exc
        self.info.update(ordering=self.ordering, use_long=long, n=A.shape[0], nnz_A=A.nnz)

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self._factor is None:
            raise SolverError("factorize() must be called before solve()")
        return np.asarray(self._factor(b))


class ScipyDirectSolver(LinearSolver):
    """SuperLU fallback (no CHOLMOD): much slower (docs/theory.md §12.4) but always available."""

    name = "superlu"

    def __init__(self) -> None:
        super().__init__()
        self._lu: spla.SuperLU | None = None

    def factorize(self, A: sp.spmatrix, near_nullspace: np.ndarray | None = None) -> None:
        A = A.tocsr() if not sp.isspmatrix_csr(A) else A
        csc = _as_csc(A, A.indices.dtype.type)
        try:
            self._lu = spla.splu(
                csc,
                permc_spec="MMD_AT_PLUS_A",
                diag_pivot_thresh=0.0,
                options={"SymmetricMode": True},
            )
        except RuntimeError as exc:  # "Factor is exactly singular"
            raise MechanismError(f"the stiffness matrix is singular ({exc})") from exc
        self.info.update(n=A.shape[0], nnz_A=A.nnz, nnz_LU=self._lu.L.nnz + self._lu.U.nnz)
        d = self._lu.U.diagonal()
        if np.any(d <= 0):
            raise MechanismError(
                "the stiffness matrix is not positive definite (non-positive pivot); the "
                "model has a mechanism or an unsupported part"
            )

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self._lu is None:
            raise SolverError("factorize() must be called before solve()")
        return np.asarray(self._lu.solve(b))


def direct_solver(backend: str = "auto", **options: object) -> LinearSolver:
    """A direct solver: ``"cholmod"``, ``"superlu"`` or ``"auto"`` (CHOLMOD when installed)."""
    if backend == "auto":
        if HAVE_CHOLMOD:
            return CholmodSolver(**options)  # type: ignore[arg-type]
        _warn_once("nocholmod", NO_CHOLMOD, category=UserWarning)
        return ScipyDirectSolver()
    if backend == "cholmod":
        return CholmodSolver(**options)  # type: ignore[arg-type]
    if backend in ("superlu", "scipy"):
        return ScipyDirectSolver()
    raise InputError(f"unknown direct backend {backend!r}; use one of {BACKENDS}")
