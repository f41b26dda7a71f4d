"""PETSc back end: distributed block (BAIJ, 6 × 6) matrices solved by CG + GAMG or MUMPS.

Nothing here is imported by the serial install: :func:`import_petsc` loads
``petsc4py`` on first use, so a machine without PETSc runs every other method.
Install with ``make petsc`` (Debian's PETSc 3.18 plus ``petsc4py==3.18.5`` and
``mpi4py``; see docs/petsc.md).

Two entry points use this module:

- ``ffdem.solve(model, method="petsc")`` (:mod:`ffdem.analyses.petsc.replicated`),
  where every rank assembles only the block rows it owns;
- :class:`PetscSolver`, a :class:`~ffdem.solvers.base.LinearSolver` for an
  already assembled SciPy matrix (the Newton loop's tangent), which keeps its
  GAMG hierarchy between :meth:`~PetscSolver.factorize` calls with the same
  pattern (``-pc_gamg_reuse_interpolation``).

Solver choices (docs/theory.md §12.3 and §12.7):

- ``"gamg"`` (default): KSPCG with PCGAMG (smoothed aggregation), the 6 rigid
  body modes as near-null space (``MatSetNearNullSpace``), Chebyshev/Jacobi
  smoothing. CG monitors the *unpreconditioned* residual, so
  ``tol`` means the same ``‖b − A x‖ / ‖b‖`` as for the direct solvers.
- ``"mumps"``: a parallel sparse Cholesky (MUMPS, in Debian's PETSc build) for
  small or ill-conditioned systems.

PETSc options pass through: anything on the command line (``-ksp_monitor``,
``-pc_gamg_threshold 0.02``, ...) or in ``PETSC_OPTIONS`` overrides ffdem's
defaults, and so does the ``petsc_options`` argument (a dict or an option
string), which is active only during the solve that gets it. Loading PETSc,
ffdem's default options and their parsing are in
:mod:`ffdem.solvers.petsc_options`; their names are re-exported here.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..assembly.constraints import embed, kind_mean, kind_sums
from ..assembly.nullspace import near_nullspace as rigid_rows
from ..errors import InputError, MechanismError, SolverError
from ..geometry.faces import FloatArray, IntArray
from ..parallel.partition import PARTITIONERS, make_layout
from .base import LinearSolver

# create_baij and set_near_nullspace are in .petsc_matrix, which .petsc_mg uses too;
# re-exported here (the analyses and the tests import them from this module).
from .petsc_matrix import create_baij, set_near_nullspace
from .petsc_mg import configure_pc
from .petsc_options import (
    DEFAULT_OPTIONS,
    PETSC_SOLVERS,
    check_solver_type,
    import_petsc,
    options_scope,
    parse_options,
    petsc_available,
    reason_name,
)

__all__ = [
    "DEFAULT_OPTIONS",
    "PETSC_SOLVERS",
    "KrylovSolve",
    "PetscSolver",
    "check_solver_type",
    "create_baij",
    "import_petsc",
    "options_scope",
    "parse_options",
    "petsc_available",
    "reason_name",
    "set_near_nullspace",
]


class KrylovSolve:
    """One configured KSP on a distributed matrix; reusable for new values.

    Parameters
    ----------
    A : petsc4py.PETSc.Mat
    kind : {"gamg", "mumps"}
    petsc_options : dict or str, optional
        Extra options for this solver (see :func:`parse_options`).
    tol : float
        Relative residual ``‖b − A x‖ / ‖b‖`` (sets ``-ksp_rtol`` unless given).
    max_it : int
        Iteration limit of the Krylov method.
    extra_defaults : dict, optional
        More ffdem defaults (lower priority than ``petsc_options``).
    near_null : (n_local, 6) float, optional
        This rank's rows of the rigid-body modes, for GAMG.
    hierarchy : ffdem.solvers.petsc_mg.Hierarchy, optional
        ffdem's own levels below ``A`` (required by ``kind="sa"``): the KSP's
        preconditioner is PCMG over them.
    """

    def __init__(
        self,
        A: Any,
        kind: str = "gamg",
        petsc_options: Mapping[str, Any] | str | None = None,
        tol: float = 1e-8,
        max_it: int = 1000,
        extra_defaults: Mapping[str, str] | None = None,
        near_null: FloatArray | None = None,
        hierarchy: Any = None,
    ) -> None:
        check_solver_type(kind)
        if kind == "auto":
            raise InputError(
                "KrylovSolve needs a resolved solver type (resolve_solver), not 'auto'"
            )
        if (kind == "sa") != (hierarchy is not None):
            raise InputError("KrylovSolve: kind='sa' takes a hierarchy, and only it does")
        self.near_null = near_null
        self.hierarchy = hierarchy
        self.PETSc = import_petsc()
        self.kind = kind
        self.given = parse_options(petsc_options)
        self.defaults = dict(DEFAULT_OPTIONS[kind])
        self.defaults.update(extra_defaults or {})
        self.tol = tol
        self.max_it = max_it
        self.A = A
        self.ksp = self._make(A)

    def _operators(self, A: Any) -> tuple[Any, Any]:
        """(Amat, Pmat) for the KSP: one AIJ matrix for both.

        PETSc 3.18's GAMG cannot build its graph from BAIJ (``MatCreateGraph``
        is AIJ-only) and MUMPS' Cholesky takes AIJ, so a BAIJ matrix is
        converted to AIJ (block size kept) **in place**: petsc4py's
        ``convert`` without ``out`` replaces the matrix itself, so the
        caller's ``A`` is AIJ from here on and no second copy is held (a BAIJ
        copy for CG's products would cost 2 kB per owned block more, during
        GAMG's set-up too). CG multiplies with the same AIJ matrix that GAMG
        preconditions from. An AIJ matrix is used as is.
        """
        P = A
        if self.hierarchy is not None:
            return P, P  # PCMG's Chebyshev/Jacobi smoothers work on BAIJ itself
        if "baij" in A.getType():
            A.convert("aij")  # in place (out=None means A itself): A is P
        if self.near_null is not None:
            # GAMG reads the near-null space from the matrix it preconditions from.
            set_near_nullspace(self.PETSc, P, self.near_null)
        return P, P

    def _make(self, A: Any) -> Any:
        PETSc = self.PETSc
        amat, pmat = self._operators(A)
        ksp = PETSc.KSP().create(comm=A.getComm())
        ksp.setOperators(amat, pmat)
        ksp.setTolerances(rtol=self.tol, atol=0.0, max_it=self.max_it)
        self._amat, self._pmat = amat, pmat
        if self.hierarchy is not None:
            configure_pc(PETSc, ksp.getPC(), self.hierarchy)
        with options_scope(PETSc, self.defaults, self.given):
            try:
                ksp.setFromOptions()
            except PETSc.Error as exc:  # a bad value among the user's options
                lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
                why = lines[0] + (f" ({lines[-1]})" if len(lines) > 1 else "")
                msg = f"petsc_options {self.given} were refused by PETSc: {why}"
                raise InputError(msg) from exc
            # CG on the true residual, so tol means ‖b − A x‖ / ‖b‖ as for the direct
            # solvers (other KSP types keep their own default norm).
            if ksp.getType() == "cg" and not PETSc.Options().hasName("ksp_norm_type"):
                ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
            try:
                ksp.setUp()
            except PETSc.Error as exc:
                raise SolverError(f"PETSc setup of the {self.kind} solver failed: {exc}") from exc
        return ksp

    def refresh(self) -> None:
        """The AIJ matrix given at construction got new values in place: set up again.

        The matrix object must stay the same: GAMG's reused Galerkin products
        (``-pc_gamg_reuse_interpolation``) keep a reference to it.
        """
        PETSc = self.PETSc
        if self._pmat is not self.A:
            raise SolverError("refresh() needs the AIJ matrix the solver was built on")
        self.ksp.setOperators(self.A, self.A)
        with options_scope(PETSc, self.defaults, self.given):
            try:
                self.ksp.setUp()
            except PETSc.Error as exc:
                raise SolverError(f"PETSc setup of the {self.kind} solver failed: {exc}") from exc

    def solve(self, b: Any, x: Any) -> int:
        """Solve into x (its content is the initial guess); returns the iterations.

        Raises
        ------
        SolverError
            The KSP diverged; the message names PETSc's reason code.
        """
        PETSc = self.PETSc
        # A direct solve (preonly) takes no initial guess.
        self.ksp.setInitialGuessNonzero(self.ksp.getType() != "preonly")
        try:
            self.ksp.solve(b, x)
        except PETSc.Error as exc:
            raise SolverError(f"PETSc {self.kind} solve failed: {exc}") from exc
        reason = int(self.ksp.getConvergedReason())
        its = int(self.ksp.getIterationNumber())
        if reason < 0:
            name = reason_name(PETSc, reason)
            hint = ""
            if name in ("DIVERGED_INDEFINITE_PC", "DIVERGED_INDEFINITE_MAT", "DIVERGED_PC_FAILED"):
                hint = "; the stiffness may not be positive definite (a mechanism?)"
            elif name == "DIVERGED_PCSETUP_FAILED":
                hint = "; the factorisation failed (singular stiffness: a mechanism?)"
            raise SolverError(
                f"PETSc {self.kind} solve did not converge: KSP reason {name} after {its} "
                f"iterations (residual {self.ksp.getResidualNorm():.3e}){hint}"
            )
        return its

    def describe(self) -> dict[str, Any]:
        """KSP and PC types actually used (after the options were applied)."""
        pc = self.ksp.getPC()
        out: dict[str, Any] = {"ksp_type": self.ksp.getType(), "pc_type": pc.getType()}
        if self.hierarchy is not None:
            out["hierarchy"] = dict(self.hierarchy.info)
        if pc.getType() in ("lu", "cholesky"):
            out["factor_solver"] = pc.getFactorSolverType()
        return out

    def destroy(self) -> None:
        """Free the PETSc objects."""
        self.ksp.destroy()
        if self.hierarchy is not None:
            self.hierarchy.destroy()
        if self._pmat is not self.A:
            self._pmat.destroy()


class PetscSolver(LinearSolver):
    """PETSc CG + GAMG (or MUMPS) for an assembled SciPy matrix, in parallel under MPI.

    For the Newton loop: every rank calls :meth:`factorize` with the same
    (condensed) tangent and :meth:`solve` with the same right-hand side, and
    gets the whole solution back. The matrix is embedded in the full 6N-DOF
    block system (identity-scaled rows on the condensed-out DOFs) so that it
    keeps its 6 × 6 block structure and the rigid-body modes of ``system`` are
    its near-null space; rank r owns the block rows of the blocks a partition
    of ``system`` gives it.

    Between :meth:`factorize` calls with the same sparsity pattern (same
    ``free`` and same ``indptr``/``indices``), the PETSc matrix, the KSP and
    GAMG's interpolation operators are kept (``-pc_gamg_reuse_interpolation``):
    only the values and the Galerkin coarse operators are recomputed, which
    is what a modified/full Newton iteration needs.

    Parameters
    ----------
    system : BlockSystem
        The block system the matrix belongs to (for the layout and the modes).
    free : (n,) int, optional
        Global DOF numbers (0 .. 6N − 1) of the rows of the matrices given to
        :meth:`factorize`; default all DOFs.
    solver : {"auto", "gamg", "mumps"}
        ``"auto"`` is ``"gamg"`` here. (``"sa"``, ffdem's own hierarchy, is
        refused: it is for elastic solves.)
    tol : float
        Relative residual of each solve.
    petsc_options : dict or str, optional
        Extra PETSc options (see :func:`parse_options`).
    partitioner : {"auto", "ptscotch", "rcb"}
    symmetric : bool
        False for a nonsymmetric tangent: GMRES instead of CG.
    """

    name = "petsc"

    def __init__(
        self,
        system: Any,
        free: IntArray | None = None,
        solver: str = "auto",
        tol: float = 1e-8,
        petsc_options: Mapping[str, Any] | str | None = None,
        partitioner: str = "auto",
        symmetric: bool = True,
    ) -> None:
        super().__init__()
        check_solver_type(solver)
        if solver == "sa":
            raise InputError(
                "petsc_solver='sa' (ffdem's distributed hierarchy) is for elastic solves; "
                "the Newton tangents of a nonlinear model take petsc_solver='gamg' or 'mumps'"
            )
        if partitioner not in PARTITIONERS:
            raise InputError(f"unknown partitioner {partitioner!r}; use one of {PARTITIONERS}")
        self.system = system
        self.free = np.arange(system.n_dofs) if free is None else np.asarray(free)
        self.kind = "gamg" if solver == "auto" else solver
        self.tol = tol
        self.petsc_options = petsc_options
        self.symmetric = symmetric
        self.PETSc = import_petsc()
        self.comm = self.PETSc.COMM_WORLD
        self.layout = make_layout(system, self.comm, partitioner)
        lo, hi = self.layout.owned(self.comm.getRank())
        self._lo, self._hi = lo, hi
        # Old DOF numbers of this rank's rows, in the new (partitioned) order.
        self._rows_old = (6 * self.layout.order[lo:hi, None] + np.arange(6)).ravel()
        self._new_dof = (6 * self.layout.new_of_old[:, None] + np.arange(6)).ravel()
        self._ksp: KrylovSolve | None = None
        self._pattern: tuple[np.ndarray, np.ndarray] | None = None
        self._mat: Any = None
        self._diag = np.ones(6)
        self.n_setups = 0

    def _local_csr(self, A: sp.csr_matrix) -> tuple[IntArray, IntArray, FloatArray]:
        """This rank's block rows of the embedded, renumbered matrix."""
        n_full = self.system.n_dofs
        if len(self.free) == n_full:
            M = A
        else:
            M = embed(A, self.free, n_full, self._diag)
        loc = M[self._rows_old]
        loc = sp.csr_matrix((loc.data, self._new_dof[loc.indices], loc.indptr), shape=loc.shape)
        loc.sort_indices()
        return loc.indptr, loc.indices, loc.data

    def factorize(self, A: sp.spmatrix, near_nullspace: np.ndarray | None = None) -> None:
        """Set up (or, same pattern, refresh) the distributed matrix and the KSP.

        Parameters
        ----------
        A : (n, n) sparse
            Rows and columns are the DOFs ``free`` given at construction (CSR,
            or BSR such as the block-reduced K whose constrained DOFs carry an
            identity row: those DOFs are then part of ``free``).
        near_nullspace : ignored
            The rigid-body modes of the whole ``system`` are used instead: the
            matrix is embedded in the full 6N-DOF system.
        """
        PETSc = self.PETSc
        if not sp.isspmatrix_csr(A):
            A = sp.csr_matrix(A)
        if A.shape != (len(self.free), len(self.free)):
            raise InputError(
                f"PetscSolver: matrix shape {A.shape} does not match the {len(self.free)} free DOFs"
            )
        d = A.diagonal()
        if len(d) and np.any(d <= 0):
            raise MechanismError(
                "the stiffness matrix has a non-positive diagonal entry (DOF "
                f"{int(self.free[np.flatnonzero(d <= 0)[0]])}); the model has a mechanism"
            )
        # Scale of the rows of condensed-out DOFs: the mean diagonal per DOF kind,
        # so that they do not spoil the conditioning (constraints.kind_mean).
        self._diag = kind_mean(*kind_sums(d, self.free % 6))
        same = self._pattern is not None and (
            (A.indptr is self._pattern[0] and A.indices is self._pattern[1])
            or (
                np.array_equal(A.indptr, self._pattern[0])
                and np.array_equal(A.indices, self._pattern[1])
            )
        )
        indptr, indices, values = self._local_csr(A)
        csr = (
            indptr.astype(PETSc.IntType),
            indices.astype(PETSc.IntType),
            np.ascontiguousarray(values, dtype=PETSc.ScalarType),
        )
        if same and self._mat is not None and self._ksp is not None:
            # Same pattern: new values into the same AIJ object, KSP and GAMG kept.
            self._mat.zeroEntries()
            self._mat.setValuesCSR(*csr, addv=PETSc.InsertMode.INSERT_VALUES)
            self._mat.assemble()
            self._ksp.refresh()
        else:
            if self._ksp is not None:
                self._ksp.destroy()
            if self._mat is not None:
                self._mat.destroy()
            n_loc, n_all = len(indptr) - 1, self.system.n_dofs
            # AIJ with block size 6 (not BAIJ): GAMG builds from AIJ, and reusing
            # its interpolation needs the very matrix it was set up on.
            self._mat = PETSc.Mat().createAIJ(
                size=((n_loc, n_all), (n_loc, n_all)), bsize=6, csr=csr, comm=self.comm
            )
            self._mat.setOption(PETSc.Mat.Option.SYMMETRIC, self.symmetric)
            self._mat.assemble()
            modes = None
            if self.kind == "gamg":
                # Rows of the six global modes (rotations about the centroid of all blocks).
                modes = rigid_rows(
                    self.system,
                    self.layout.order[self._lo : self._hi],
                    center=self.system.centroids.mean(axis=0),
                )
            extra = {"pc_gamg_reuse_interpolation": "true"}
            if not self.symmetric:
                extra["ksp_type"] = "gmres"
            self._ksp = KrylovSolve(
                self._mat,
                self.kind,
                self.petsc_options,
                self.tol,
                extra_defaults=extra,
                near_null=modes,
            )
            self._pattern = (A.indptr, A.indices)
            self.n_setups += 1
        self.info.update(
            n=A.shape[0],
            nnz_A=A.nnz,
            solver=self.kind,
            ranks=self.comm.getSize(),
            partitioner=self.layout.partitioner,
            setups=self.n_setups,
            **self._ksp.describe(),
        )

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self._ksp is None or self._mat is None:
            raise SolverError("factorize() must be called before solve()")
        b = np.asarray(b, dtype=float)
        if b.ndim == 2:
            return np.column_stack([self.solve(b[:, j]) for j in range(b.shape[1])])
        PETSc = self.PETSc
        full = np.zeros(self.system.n_dofs)
        full[self.free] = b
        bl = self._mat.createVecLeft()
        bl.setArray(full[self._rows_old])
        x = self._mat.createVecRight()
        x.set(0.0)
        its = self._ksp.solve(bl, x)
        scatter, xall = PETSc.Scatter.toAll(x)
        scatter.scatter(x, xall, PETSc.InsertMode.INSERT_VALUES, PETSc.ScatterMode.FORWARD)
        x_new = xall.getArray().copy()
        for obj in (scatter, xall, x, bl):
            obj.destroy()
        out = x_new[self._new_dof]
        self.info["iterations"] = its
        return out[self.free]
