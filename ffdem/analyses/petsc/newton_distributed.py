"""Newton on a distributed model: one rank's rows of the residual and the tangent.

The one Newton driver (:func:`ffdem.analyses.newton.solve_nonlinear`) runs on
a :class:`DistributedProblem` instead of the serial
:class:`~ffdem.analyses.step._Problem`; it never asks which (docs/petsc.md,
"Newton on a distributed model"):

- **States** are arrays over the rank's local blocks (owned plus the halo
  layer); **rows** (the residual, the corrections) are the owned blocks' DOFs
  in the distributed numbering. :meth:`DistributedProblem.respond` first
  fetches the halo DOFs from their owners (one ghost scatter), so every
  contact of an owned block is evaluated with the owners' values. A contact
  that straddles two ranks is evaluated on both, from the same DOFs and the
  same history, so the two copies of its points agree without communication.
- **Reductions** (norms, dot products, the potential's sum over the points,
  any/all) are MPI all-reduces; the potential counts each point once, on the
  rank owning the lower-numbered block of its contact.
- **Tangent**: the rank's rows of the consistent tangent (constrained DOFs as
  scaled identity rows) into a PETSc AIJ matrix of block size 6, solved by
  GMRES + GAMG with the whole model's rigid-body modes as near-null space
  (the elastic K: CG + GAMG), or factored by MUMPS (LU; the elastic K:
  Cholesky) with ``petsc_solver="mumps"``.
- **Collapse**: the limit-analysis bound (an LP) and the mechanism candidate
  (a sparse LU) are serial and are skipped; a failed step is certified by the
  potential's unboundedness along the step's own directions only (as a serial
  solve above ``step.MAX_CANDIDATE_DOFS`` free DOFs does: with that limit at
  0 the two take the same collapse bracket).
- **Checkpoints**: written and read in the serial numbering through rank 0
  (:mod:`.checkpoint_distributed`), so a file moves between rank counts and
  to and from serial solves.

- **Non-associative joints**: the serial scheme (true-law Newton, the
  frozen-bound sequence on failure), its reductions over the ranks
  (:meth:`DistributedProblem.point_lstsq` for the Anderson mixing).

Not yet distributed (each refused with an :class:`~ffdem.errors.InputError`
on every rank): deformable blocks, bolts, floating models and
``collapse_bound="limit"``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ...assembly import stiffness_pattern
from ...assembly.constraints import kind_mean
from ...errors import InputError, SolverError
from ...laws.constitutive import face_rotations
from ...laws.pool import ArrayPool
from ...model import Model
from ...parallel.distributed import DistributedBlockSystem
from ...solvers.base import LinearSolver
from ...solvers.petsc import KrylovSolve
from ...solvers.registry import REGISTRY, Chosen, SolverSpec
from .. import potential
from ..checkpoint import Checkpoint
from ..common import Setup, elastic_springs, point_law
from ..options import NewtonOptions
from ..step import _Problem
from ..supports import SupportPlan
from . import checkpoint_distributed
from .distributed import _Comm, _supports, modes

#: Why the collapse bound is not used on a distributed model (result.info, logs).
NO_BOUND = (
    "the limit-analysis bound is a serial LP: not applicable to a distributed model "
    "(the collapse is certified by the potential along the failed step's directions)"
)


class DistributedProblem(_Problem):
    """The Newton problem of one rank's piece of a distributed model (see module docstring).

    Parameters
    ----------
    model : Model
        Built on a :class:`~ffdem.parallel.distributed.DistributedBlockSystem`.
    c : _Comm
        The communicator and ghost scatter of the piece (6 DOFs per block).
    """

    def __init__(self, model: Model, c: _Comm) -> None:
        system = model.system
        assert isinstance(system, DistributedBlockSystem)
        self.c = c
        self.system = system
        self.layout = model.layout()
        self.nd = 6
        self.law = point_law(model)
        self.R = face_rotations(system)
        self.pattern = stiffness_pattern(system)
        self.bolts = None
        own = system.owned_blocks
        self.own = own
        if _supports(system, own, model.constrained, c):
            raise InputError(
                "Newton on a distributed model with no supports (floating) is not supported "
                "yet: fix or prescribe some DOFs"
            )
        cons = c.ghost(model.constrained[own].astype(float)) > 0.5  # the owners' flags
        pres = c.ghost(np.where(model.prescribed[own], model.prescribed_values[own], 0.0))
        loads = np.zeros((system.n_blocks, 6))
        loads[own] = model.loads[own]  # a halo block's loads are its owner's to apply
        self.free_mask = ~cons.ravel()
        self.setup = Setup(model, SupportPlan(cons, False, -1), loads, pres, self.free_mask)
        # The rows: every owned block's DOFs in the distributed order (constrained
        # DOFs kept as identity rows, as a block-row solver keeps them).
        self.rows = (6 * own[:, None] + np.arange(6)).ravel()
        self.keep = self.free_mask[self.rows]
        # The tangent over every local block (all free): its owned rows are complete.
        self.red = self.pattern.reduced_blocks(np.ones(6 * system.n_blocks, dtype=bool))
        self.K_e = None
        self._D = None
        self._slot_map = None
        self._pool = ArrayPool()  # this rank's point-sized arrays, reused (laws/pool.py)
        self.F = loads.ravel()
        self.q = pres.ravel()
        self.F0 = np.zeros_like(self.F)
        self.q0 = np.zeros_like(self.q)
        self.D = model.load_dyads
        self.C = model.load_couples
        self.D0 = np.zeros_like(self.D)
        self.C0 = np.zeros_like(self.C)
        self.associative = self.all(np.array([potential.is_associative(self.law)]))
        self.shear_restarts = self.law.tension_limited & ~self.law.shear_limited
        self.prefer_frozen = False
        self.bound_why = NO_BOUND
        # Each point counted once: on the rank owning its contact's lower-numbered block.
        self._pt_owned = system.counted_contacts[system.contacts.qp_face]
        self._weights = np.where(self._pt_owned, system.contacts.qp_weights, 0.0)
        self._scale = np.ones(6)
        self._near = modes(system, own)

    # -- reductions over the ranks -------------------------------------------------
    def norm(self, x: np.ndarray) -> float:
        return float(np.sqrt(self.c.sum(float(x @ x))))

    def dot(self, a: np.ndarray, b: np.ndarray) -> float:
        return float(self.c.sum(float(a @ b)))

    def sum(self, value: float) -> float:
        return float(self.c.sum(value))

    def max(self, x: np.ndarray) -> float:
        from mpi4py import MPI

        return float(self.c.mpi.allreduce(float(np.max(x)) if x.size else -np.inf, op=MPI.MAX))

    def any(self, x: np.ndarray) -> bool:
        from mpi4py import MPI

        return bool(self.c.mpi.allreduce(bool(np.any(x)), op=MPI.LOR))

    def all(self, x: np.ndarray) -> bool:
        from mpi4py import MPI

        return bool(self.c.mpi.allreduce(bool(np.all(x)), op=MPI.LAND))

    def count_points(self, mask: np.ndarray) -> int:
        return int(self.c.sum(int(np.sum(mask & self._pt_owned))))

    @property
    def point_weights(self) -> np.ndarray:
        return self._weights

    def point_lstsq(self, A: np.ndarray, b: np.ndarray, subset: np.ndarray) -> np.ndarray:
        """The least-squares γ over the whole model's points by its normal equations,
        summed over the ranks (each point on the rank that counts it), so that every
        rank takes the same γ; a tiny m × m solve, identical on every rank."""
        own = self._pt_owned[subset]
        Ao, bo = A[own], b[own]
        n = A.shape[1]
        M = np.asarray(self.c.sum(Ao.T @ Ao)).reshape(n, n)
        rhs = np.asarray(self.c.sum(Ao.T @ bo)).reshape(n)
        return np.asarray(np.linalg.lstsq(M, rhs, rcond=None)[0])

    # -- checkpoints in the serial numbering (.checkpoint_distributed) ----------------
    def checkpoint_path(self, path: Any) -> Path:
        return checkpoint_distributed.check_path(self.c.mpi, path)

    def fingerprint(self) -> dict[str, str]:
        return checkpoint_distributed.fingerprint(self)

    def save_checkpoint(self, path: Path, cp: Checkpoint, fp: dict[str, str]) -> None:
        checkpoint_distributed.save(self, path, cp, fp)

    def load_checkpoint(self, path: Any, fp: dict[str, str], n_springs: int) -> Checkpoint:
        return checkpoint_distributed.load(self, path, fp)

    # -- the problem -----------------------------------------------------------------
    def respond(self, dofs: np.ndarray, history: Any) -> Any:
        """The joints' response; first sets the halo DOFs of ``dofs`` (in place) from their
        owners, so that the iterate is one state of the whole model."""
        q = dofs.reshape(-1, 6)
        q[:] = self.c.ghost(q[self.own])
        return super().respond(dofs, history)

    def residual(self, lam: float, resp: Any) -> tuple[np.ndarray, float]:
        """The owned rows of the residual, and the force reference over all ranks."""
        f_int = self.layout.internal_force(self.system, resp).ravel()[self.rows]
        f_ext = self.loads(lam)[self.rows]
        r = f_ext - f_int
        r[~self.keep] = 0.0
        return r, max(self.norm(f_ext), self.norm(f_int), 1e-300)

    def tangent(self, resp: Any, mu: float = 0.0, regularise: float = 0.0) -> Any:
        """The owned rows (6k, 6N) of the tangent in the distributed DOF numbering (CSR)."""
        return self._rows_of(super().tangent(resp, mu, regularise))

    def _rows_of(self, K: sp.spmatrix) -> sp.csr_matrix:
        """Owned rows of a local K, constrained rows and columns as scaled identity rows.

        One copy of the owned rows, masked, given their diagonal and renumbered in
        place: a tangent per Newton iteration, so the 4–5 temporaries of sparse
        products (each the size of the rows) would set the solve's peak memory.
        """
        M = K.tocsr()[self.rows]
        M.sum_duplicates()
        row_of = np.repeat(np.arange(M.shape[0]), np.diff(M.indptr))
        M.data *= self.keep[row_of] & self.free_mask[M.indices]
        fixed = np.flatnonzero(~self.keep)
        diag = np.flatnonzero(M.indices == self.rows[row_of])
        if np.array_equal(row_of[diag], np.arange(M.shape[0])):  # every row has its diagonal
            M.data[diag[fixed]] = self._scale[fixed % 6]
            # In place: the masked entries would otherwise stay as explicit zeros, which
            # the smoothed aggregation reads as connections.
            M.eliminate_zeros()
        else:  # a row without a diagonal entry (a block without contacts): add them
            eye = sp.csr_matrix((self._scale[fixed % 6], (fixed, self.rows[fixed])), shape=M.shape)
            M = (M + eye).tocsr()
            M.eliminate_zeros()
        system = self.system
        assert isinstance(system, DistributedBlockSystem)
        cols = 6 * system.global_ids[M.indices // 6] + M.indices % 6
        out = sp.csr_matrix((M.data, cols, M.indptr), shape=(M.shape[0], 6 * system.n_global))
        out.has_sorted_indices = False
        out.sort_indices()
        return out

    def detached(self, resp: Any) -> np.ndarray:
        """Not determined on a distributed model (a serial graph search): no blocks."""
        return np.zeros(0, dtype=np.int64)

    def moving_blocks(self, d: np.ndarray, share: float = 0.1) -> np.ndarray:
        """Owned blocks (local indices) moving along ``d`` by ``share`` of the largest motion."""
        q = d.reshape(-1, 6)
        size = np.cbrt(self.system.volumes[self.own])
        motion = np.linalg.norm(q[:, :3], axis=1) + np.linalg.norm(q[:, 3:6], axis=1) * size
        top = self.max(motion)
        return self.own[motion >= share * top] if top > 0 else np.zeros(0, dtype=np.int64)

    def mechanism_candidate(self, resp: Any, r: np.ndarray) -> np.ndarray | None:
        """None: the regularised tangent's LU is serial (the step's own directions remain)."""
        return None

    def linear_solvers(
        self, spec: SolverSpec, krylov_tol: float
    ) -> tuple[Chosen, LinearSolver, spla.LinearOperator, LinearSolver | None]:
        """CG on the elastic rows (factored once) and GMRES for the tangents, both
        preconditioned by ffdem's smoothed aggregation of K_e (``petsc_solver`` "auto" or
        "sa": one hierarchy, built once) or by GAMG (``"gamg"``: set up per tangent)."""
        opts = spec.options["petsc"]
        kind = newton_solver(opts.solver)
        D = elastic_springs(self.setup.model)
        K = self.pattern.assemble_elastic(self.system, D).tocsr()[self.rows]
        dg = K[np.arange(len(self.rows)), self.rows].A1
        free = self.keep
        sums = self.c.sum(np.bincount(np.arange(len(dg))[free] % 6, dg[free], 6))
        counts = self.c.sum(np.bincount(np.arange(len(dg))[free] % 6, minlength=6))
        self._scale = kind_mean(sums, counts)
        K_e = self._rows_of(self.pattern.assemble_elastic(self.system, D))
        petsc_options = getattr(opts, "petsc_options", None)
        system = self.system
        assert isinstance(system, DistributedBlockSystem)
        elastic = RowsSolver(self.c, self._near, krylov_tol, petsc_options, True, kind,
                             offsets=system.offsets)  # fmt: skip
        elastic.factorize(K_e)
        tangent = RowsSolver(self.c, self._near, krylov_tol, petsc_options, False, kind,
                             levels_of=elastic)  # fmt: skip
        chosen = Chosen(REGISTRY["petsc"], opts)
        n = len(self.rows)
        M = spla.LinearOperator((n, n), matvec=lambda x: x)  # unused: the tangent solver is own
        return chosen, elastic, M, tangent


def newton_solver(kind: str) -> str:
    """The preconditioner of the distributed Newton's solves for ``petsc_solver=kind``.

    ``"auto"`` and ``"sa"``: ffdem's smoothed aggregation of K_e, built once
    and kept for every tangent (a tangent differs from K_e at the inelastic
    contacts only, so K_e's coarse levels serve it; its finest level, smoothed
    on the tangent itself, is the KSP's own matrix). ``"gamg"``: PETSc's GAMG,
    set up on every tangent. ``"mumps"``: MUMPS factors K_e (Cholesky) and each
    tangent (LU): exact solves, for small and mid-sized models and comparisons
    with serial.
    """
    if kind in ("auto", "sa"):
        return "sa"
    if kind in ("gamg", "mumps"):
        return kind
    raise InputError(
        f"Newton on a distributed model takes petsc_solver 'auto', 'sa', 'gamg' or 'mumps', "
        f"not {kind!r}"
    )


class RowsSolver(LinearSolver):
    """PETSc KSP on one rank's rows (6k, 6N) of a distributed matrix (block size 6).

    ``symmetric``: CG (the elastic K) or GMRES (a consistent tangent).
    ``kind``: ``"gamg"`` (a new matrix of the same pattern keeps the KSP and
    GAMG's interpolation), ``"sa"`` (PCMG over ffdem's smoothed aggregation:
    built from the first matrix factored, or borrowed from ``levels_of``, the
    elastic solver whose hierarchy the tangents share) or ``"mumps"`` (MUMPS
    factors the matrix: Cholesky, or LU for a tangent).
    """

    name = "petsc"

    def __init__(
        self,
        c: _Comm,
        near: np.ndarray,
        tol: float,
        petsc_options: Any,
        symmetric: bool,
        kind: str = "gamg",
        levels_of: RowsSolver | None = None,
        offsets: np.ndarray | None = None,
    ) -> None:
        super().__init__()
        self.c, self.near, self.tol = c, near, tol
        self.petsc_options, self.symmetric = petsc_options, symmetric
        self.kind, self.levels_of, self.offsets = kind, levels_of, offsets
        self.hierarchy: Any = None
        self._mat: Any = None
        self._ksp: KrylovSolve | None = None
        self._pattern: tuple[np.ndarray, np.ndarray] | None = None

    def factorize(self, A: sp.spmatrix, near_nullspace: np.ndarray | None = None) -> None:
        PETSc = self.c.PETSc
        A = sp.csr_matrix(A)
        csr = (
            A.indptr.astype(PETSc.IntType),
            A.indices.astype(PETSc.IntType),
            np.ascontiguousarray(A.data, dtype=PETSc.ScalarType),
        )
        same = self._pattern is not None and (
            np.array_equal(A.indptr, self._pattern[0])
            and np.array_equal(A.indices, self._pattern[1])
        )
        # Every rank must take the same branch (the set-up is collective).
        same = bool(self.c.mpi.allreduce(same, op=_land()))
        if same and self._ksp is not None:
            self._mat.zeroEntries()
            self._mat.setValuesCSR(*csr, addv=PETSc.InsertMode.INSERT_VALUES)
            self._mat.assemble()
            self._ksp.refresh()
            return
        self.destroy()
        n_loc, n_all = A.shape
        self._mat = PETSc.Mat().createAIJ(
            size=((n_loc, n_all), (n_loc, n_all)), bsize=6, csr=csr, comm=self.c.comm
        )
        self._mat.setOption(PETSc.Mat.Option.SYMMETRIC, self.symmetric)
        self._mat.assemble()
        extra = {"pc_gamg_reuse_interpolation": "true"} if self.kind == "gamg" else {}
        if not self.symmetric:
            extra.update({"ksp_type": "gmres"} if self.kind != "mumps" else {"pc_type": "lu"})
        near = self.near if self.kind == "gamg" else None
        self._ksp = KrylovSolve(self._mat, self.kind, self.petsc_options, self.tol,
                                extra_defaults=extra, near_null=near,
                                hierarchy=self._levels(A))  # fmt: skip
        self._pattern = (A.indptr.copy(), A.indices.copy())

    def _levels(self, A: sp.csr_matrix) -> Any:
        """ffdem's hierarchy for ``kind="sa"`` (None for GAMG): the elastic solver's, or
        built here from the rows of ``A`` (6 × 6 blocks, global block columns)."""
        if self.kind != "sa":
            return None
        if self.levels_of is not None:
            return self.levels_of.hierarchy
        if self.hierarchy is None:
            from ...solvers.petsc_mg import hierarchy_for

            B = sp.bsr_matrix(A, blocksize=(6, 6))
            B.sort_indices()
            rows = (B.indptr, B.indices, np.ascontiguousarray(B.data))
            if self.offsets is None:
                raise SolverError("RowsSolver(kind='sa') needs the ranks' row offsets")
            self.hierarchy = hierarchy_for(self.c.PETSc, self.c.comm, rows, self.offsets,
                                           self.near, self.petsc_options)  # fmt: skip
        return self.hierarchy

    def solve(self, b: np.ndarray) -> np.ndarray:
        return self.solve_to(b, self.tol)

    def solve_to(self, b: np.ndarray, rtol: float) -> np.ndarray:
        if self._ksp is None:
            raise SolverError("factorize() must be called before solve()")
        self._ksp.ksp.setTolerances(rtol=rtol, atol=0.0)
        bl, x = self._mat.createVecLeft(), self._mat.createVecRight()
        bl.setArray(np.ascontiguousarray(b, dtype=float))
        x.set(0.0)
        try:
            self.info["iterations"] = self._ksp.solve(bl, x)
            out = np.asarray(x.getArray()).copy()
        finally:
            bl.destroy()
            x.destroy()
        return out

    def destroy(self) -> None:
        if self._ksp is not None:
            self._ksp.hierarchy = None  # the levels are freed below, by their owner
            self._ksp.destroy()
        if self._mat is not None:
            self._mat.destroy()
        if self.hierarchy is not None and self.levels_of is None:
            self.hierarchy.destroy()
        self._ksp, self._mat, self._pattern, self.hierarchy = None, None, None, None


def _land() -> Any:
    from mpi4py import MPI

    return MPI.LAND


def check_newton(model: Model, opts: NewtonOptions) -> None:
    """Refuse, on every rank alike, what the distributed Newton does not do yet."""
    from mpi4py import MPI

    from ...solvers.petsc import import_petsc

    mpi = import_petsc().COMM_WORLD.tompi4py()
    flags = [
        (bool(model.has_deformable), "deformable blocks"),
        (bool(getattr(model, "bolts", None)), "rock bolts"),
        (opts.collapse_bound == "limit", "collapse_bound='limit' (a serial LP)"),
    ]
    for flag, what in flags:
        if mpi.allreduce(flag, op=MPI.LOR):
            raise InputError(
                f"Newton on a distributed model does not support {what} yet: build the model "
                "whole (replicated) for it"
            )


def solve_newton_distributed(
    model: Model, spec: SolverSpec, steps: int, tol: float, opts: NewtonOptions, t0: float
) -> Any:
    """The Newton solve of a distributed model (collective); a Result over the local blocks.

    Halo blocks' stresses and reactions are NaN (their contacts are not all local).
    """
    from ...errors import ConvergenceError
    from ..newton import solve_nonlinear

    check_newton(model, opts)
    system = model.system
    assert isinstance(system, DistributedBlockSystem)
    c = _Comm(system, 6)
    try:
        problem = DistributedProblem(model, c)
        try:
            result = solve_nonlinear(problem.setup, spec, steps, tol, opts, t0, problem=problem)
        except ConvergenceError as exc:
            if exc.result is not None:
                _mark(exc.result, system)
            raise
    finally:
        c.destroy()
    return _mark(result, system)


def _mark(result: Any, system: DistributedBlockSystem) -> Any:
    """NaN on the halo's stresses and reactions; the distribution in ``info``."""
    halo = ~system.owned
    for field in (result.stress, result.recovered_stress, result.reactions):
        if field is not None:
            field[halo] = np.nan
    result.info.update(ranks=system.size, rank=system.rank, distributed=True,
                       partitioner=system.partitioner, collapse_bound_note=NO_BOUND)  # fmt: skip
    return result
