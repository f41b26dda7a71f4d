"""``solve(model, method="petsc")``: the elastic solve distributed over MPI ranks.

Every rank runs the same user script, so every rank holds the whole model.
What is distributed is the work and the memory of the linear algebra:

1. The blocks are partitioned (PT-Scotch on the contact graph, or recursive
   coordinate bisection; :mod:`ffdem.parallel.partition`) and renumbered so
   that rank r owns a contiguous range of blocks and of DOFs.
2. Each rank computes the stiffness of the contacts that touch its blocks
   only, and builds its own block rows of K as 6 × 6 blocks; they go straight
   into a distributed PETSc BAIJ matrix (block size 6) without communication.
3. Constraints are applied as in the serial path (:func:`~ffdem.analyses.common.prepare`:
   fixed, prescribed and, on a floating model, the pinned block with balanced
   loads), but kept in the matrix: constrained rows and columns are zeroed,
   their diagonal set to the mean diagonal of that DOF kind, and
   ``K_fc u_c`` moved to the right-hand side. The block size stays 6.
4. CG + GAMG (rigid-body modes as near-null space) or MUMPS solves it; the
   solution is gathered to **every** rank, and every rank builds the complete
   :class:`~ffdem.analyses.result.Result` through :func:`~ffdem.analyses.common.finish`.
   Only rank 0 writes files (:func:`ffdem.write_vtu` does nothing elsewhere).
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from ..assembly import contact_stiffness, elastic_tractions, face_frame_D
from ..assembly.nullspace import near_nullspace
from ..errors import SolverError
from ..geometry import BlockSystem
from ..geometry.faces import FloatArray, IntArray
from ..parallel.partition import Layout, make_layout
from ..solvers.petsc import KrylovSolve, create_baij, import_petsc, parse_options
from ..solvers.registry import PetscOptions, SolverSpec
from .common import Setup, finish
from .result import Result

log = logging.getLogger(__name__)


def _peak_rss_gb() -> float | None:
    """Peak resident memory of this process so far, GB (None where not measurable)."""
    try:
        import resource
    except ImportError:  # pragma: no cover - not on Linux
        return None
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def local_rigid_modes(system: BlockSystem, blocks: IntArray) -> FloatArray:
    """Rows of the 6 global rigid-body modes for ``blocks``, shape (6k, 6).

    Same vectors as :func:`ffdem.assembly.nullspace.rigid_modes` of the whole
    system (rotations about the centroid of *all* blocks), restricted to the
    given blocks, without building the (6N, 6) array on every rank.
    """
    return near_nullspace(system, blocks, center=system.centroids.mean(axis=0))


def local_block_rows(
    system: BlockSystem, D: FloatArray, layout: Layout, rank: int
) -> tuple[IntArray, IntArray, FloatArray]:
    """This rank's block rows of K in the new numbering, as block CSR.

    Only the contacts touching the rank's blocks are evaluated.

    Returns
    -------
    indptr : (k + 1,) int
        k = blocks owned by ``rank``.
    indices : (nnzb,) int
        New global block column numbers, sorted within each row.
    values : (nnzb, 6, 6) float
    """
    lo, hi = layout.owned(rank)
    n = system.n_blocks
    new = layout.new_of_old
    pairs = system.contacts.pairs
    na, nb = new[pairs[:, 0]], new[pairs[:, 1]]
    own_a = (na >= lo) & (na < hi)
    own_b = (nb >= lo) & (nb < hi)
    touch = np.flatnonzero(own_a | own_b)
    Kc = contact_stiffness(system, D[touch], contacts=touch)
    sa, sb = own_a[touch], own_b[touch]
    a, b = na[touch], nb[touch]
    diag = np.arange(lo, hi)
    rows = np.concatenate([diag, a[sa], a[sa], b[sb], b[sb]])
    cols = np.concatenate([diag, a[sa], b[sa], a[sb], b[sb]])
    vals = np.concatenate(
        [
            np.zeros((hi - lo, 6, 6)),
            Kc[sa, :6, :6],
            Kc[sa, :6, 6:],
            Kc[sb, 6:, :6],
            Kc[sb, 6:, 6:],
        ]
    ).reshape(-1, 36)
    key = (rows - lo).astype(np.int64) * n + cols
    srt = np.argsort(key, kind="stable")
    key = key[srt]
    start = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    summed = np.add.reduceat(vals[srt], start, axis=0).reshape(-1, 6, 6)
    uniq = key[start]
    indptr = np.zeros(hi - lo + 1, dtype=np.int64)
    np.cumsum(np.bincount(uniq // n, minlength=hi - lo), out=indptr[1:])
    return indptr, uniq % n, summed


def apply_constraints(
    indptr: IntArray,
    indices: IntArray,
    values: FloatArray,
    lo: int,
    constrained: np.ndarray,
    prescribed: FloatArray,
    loads: FloatArray,
    diag: FloatArray,
) -> FloatArray:
    """Keep constrained DOFs as scaled identity rows/columns; return the local rhs.

    Parameters
    ----------
    indptr, indices, values
        Local block rows (modified in place: ``values``).
    lo : int
        First owned block (new numbering).
    constrained : (N, 6) bool
        In the new numbering.
    prescribed : (N, 6) float
        Prescribed values, new numbering (0 where not prescribed).
    loads : (k, 6) float
        Loads of the owned blocks.
    diag : (6,) float
        Diagonal given to the constrained DOFs of each kind.

    Returns
    -------
    (k, 6) float
        ``F − K_fc u_c`` on free rows and ``diag · u_c`` on constrained rows.
    """
    k = len(indptr) - 1
    row = np.repeat(np.arange(k), np.diff(indptr))
    row_c = constrained[lo + row]  # (nnzb, 6)
    col_c = constrained[indices]
    # K_fc u_c, before the columns are zeroed (the rows are zeroed below anyway).
    uc = np.where(col_c, prescribed[indices], 0.0)
    Ku = np.einsum("kij,kj->ki", values, uc)
    rhs = loads.copy()
    for d in range(6):
        rhs[:, d] -= np.bincount(row, Ku[:, d], minlength=k)
    values *= (~row_c)[:, :, None] & (~col_c)[:, None, :]
    on_diag = np.flatnonzero(indices == lo + row)
    ii = np.arange(6)
    dvals = values[on_diag]
    dvals[:, ii, ii] = np.where(row_c[on_diag], diag, dvals[:, ii, ii])
    values[on_diag] = dvals
    own_c = constrained[lo : lo + k]
    rhs[own_c] = (diag[None, :] * prescribed[lo : lo + k])[own_c]
    return rhs


def solve_petsc(setup: Setup, spec: SolverSpec, tol: float, t0: float) -> Result:
    """The elastic :func:`ffdem.solve` with ``method="petsc"`` (collective).

    One distributed CG + GAMG (or MUMPS) solve. Nonlinear models take the
    Newton solve instead (:func:`ffdem.analyses.newton.solve_nonlinear`,
    replicated on every rank), whose linear solves are PETSc's through the
    solver registry.
    """
    opts: PetscOptions = spec.options["petsc"]
    kind = opts.solver
    model = setup.model
    from mpi4py import MPI

    PETSc = import_petsc()
    comm = PETSc.COMM_WORLD
    mpi = comm.tompi4py()
    rank = comm.getRank()
    system = model.system
    timings: dict[str, float] = {}
    peak_before = _peak_rss_gb()

    t = time.perf_counter()
    layout = make_layout(system, comm, opts.partitioner)
    lo, hi = layout.owned(rank)
    owned_old = layout.order[lo:hi]
    timings["partition"] = time.perf_counter() - t

    t = time.perf_counter()
    kn, ks = model.spring_stiffness()
    D = face_frame_D(system.contacts.normals, kn, ks)
    indptr, indices, values = local_block_rows(system, D, layout, rank)
    order = layout.order
    cons = setup.plan.constrained[order]
    pres = setup.prescribed[order]
    # Mean diagonal per DOF kind over the free DOFs of all ranks.
    k = hi - lo
    row = np.repeat(np.arange(k), np.diff(indptr))
    on_diag = np.flatnonzero(indices == lo + row)
    dg = np.diagonal(values[on_diag], axis1=1, axis2=2)  # (k, 6)
    free_loc = ~cons[lo:hi]
    sums = mpi.allreduce(np.where(free_loc, dg, 0.0).sum(axis=0), op=MPI.SUM)
    counts = mpi.allreduce(free_loc.sum(axis=0), op=MPI.SUM)
    diag = np.where(counts > 0, sums / np.maximum(counts, 1), 1.0)
    diag = np.where(diag > 0, diag, 1.0)
    rhs = apply_constraints(indptr, indices, values, lo, cons, pres, setup.loads[owned_old], diag)
    A = create_baij(PETSc, comm, system.n_blocks, indptr, indices, values)
    modes = local_rigid_modes(system, owned_old) if kind == "gamg" else None
    timings["assemble"] = time.perf_counter() - t

    b = A.createVecLeft()
    b.setArray(rhs.ravel())
    x = A.createVecRight()
    x.setArray(np.where(cons[lo:hi], pres[lo:hi], 0.0).ravel())
    # tol is relative to the free part of the rhs (as in the serial path); the
    # constrained rows add diag·u_c to ‖b‖, so the KSP's rtol is scaled down.
    b_free = float(np.sqrt(mpi.allreduce(float(np.sum(rhs[free_loc] ** 2)), op=MPI.SUM)))
    b_all = b.norm()
    rtol = tol * b_free / b_all if b_all > 0 and b_free > 0 else tol

    t = time.perf_counter()
    ksp = KrylovSolve(A, kind, opts.petsc_options, rtol, max_it=opts.maxiter, near_null=modes)
    timings["setup"] = time.perf_counter() - t
    t = time.perf_counter()
    its = ksp.solve(b, x)
    timings["solve"] = time.perf_counter() - t
    # Peak memory of this rank up to the end of the Krylov solve (before the
    # gather and the replicated post-processing), for docs/scaling.md.
    peak_solve = _peak_rss_gb()

    r = A.createVecLeft()
    A.mult(x, r)
    res_loc = (rhs - r.getArray().reshape(-1, 6))[free_loc]
    res_free = float(np.sqrt(mpi.allreduce(float(np.sum(res_loc**2)), op=MPI.SUM)))
    rel_res = res_free / b_free if b_free > 0 else res_free
    # A -ksp_rtol from the user replaces tol; PETSc measures it against the whole
    # rhs (constrained rows included), so that is what the check holds it to.
    user_rtol = PETSc.Options().getReal("ksp_rtol", 0.0) or float(
        parse_options(opts.petsc_options).get("ksp_rtol", 0.0)
    )
    check_tol = user_rtol * b_all / b_free if user_rtol and b_free > 0 else tol
    info: dict[str, Any] = ksp.describe()

    scatter, xall = PETSc.Scatter.toAll(x)
    scatter.scatter(x, xall, PETSc.InsertMode.INSERT_VALUES, PETSc.ScatterMode.FORWARD)
    q_new = xall.getArray().reshape(-1, 6).copy()
    for obj in (scatter, xall, r, x, b):
        obj.destroy()
    ksp.destroy()
    A.destroy()
    if not np.all(np.isfinite(q_new)):
        raise SolverError(f"the PETSc {kind} solve returned non-finite values")
    if b_free > 0 and rel_res > check_tol:
        raise SolverError(
            f"PETSc {kind} solve residual {rel_res:.2e} exceeds tol {check_tol:g} "
            f"after {its} iterations"
        )
    dofs = np.empty_like(q_new)
    dofs[order] = q_new
    tau = elastic_tractions(system, dofs, D)

    info.update(
        method="petsc",
        backend=f"petsc-{kind}",
        solver=kind,
        residual=rel_res,
        iterations=its,
        ranks=comm.getSize(),
        partitioner=layout.partitioner,
        owned_blocks=np.diff(layout.offsets).tolist(),
        rank=rank,
        peak_rss_before_gb=peak_before,
        peak_rss_solve_gb=peak_solve,
    )
    log.info(
        "PETSc %s on %d ranks (%s): %d iterations, residual %.2e, setup %.3fs, solve %.3fs",
        kind,
        comm.getSize(),
        layout.partitioner,
        its,
        rel_res,
        timings["setup"],
        timings["solve"],
    )
    return finish(
        setup,
        dofs,
        tau,
        iterations=its,
        history=[{"step": 1, "load_factor": 1.0, "iterations": its, "residual": rel_res}],
        timings=timings,
        info=info,
        t_start=t0,
    )
