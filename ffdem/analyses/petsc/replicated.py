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

import dataclasses
import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...assembly.constraints import apply_to_rows, kind_mean
from ...assembly.nullspace import near_nullspace
from ...errors import AccuracyWarning, InputError, SolverError
from ...geometry import BlockSystem
from ...geometry.faces import FloatArray, IntArray
from ...parallel.partition import make_layout
from ...parallel.rows import layout_block_rows, local_block_rows
from ...solvers.petsc import KrylovSolve, create_baij, import_petsc, parse_options
from ...solvers.petsc_mg import RIGID_ONLY, hierarchy_for
from ...solvers.petsc_options import resolve_solver
from ...solvers.registry import PetscOptions, SolverSpec
from ..common import Setup, elastic_springs, finish
from ..dofs import EngineDofs, engine_dofs, with_kind_fields
from ..result import Result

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


def local_modes(system: BlockSystem, blocks: IntArray, nd: int = 6) -> FloatArray:
    """Rows (nd k, 6) of the six global rigid-body modes for ``blocks``, zero on further DOFs.

    The rigid rows are :func:`local_rigid_modes` (rotations about the centroid
    of all blocks, so that every rank's rows belong to the same six vectors);
    a rigid motion strains nothing, so a kind's further DOFs are 0.
    """
    if nd == 6:
        return local_rigid_modes(system, blocks)
    B = np.zeros((len(blocks), nd, 6))
    B[:, :6, :] = local_rigid_modes(system, blocks).reshape(-1, 6, 6)
    return B.reshape(-1, 6)


def solve_petsc(setup: Setup, spec: SolverSpec, tol: float, t0: float) -> Result:
    """The elastic :func:`ffdem.solve` with ``method="petsc"`` (collective), any layout.

    One distributed CG + GAMG (or MUMPS) solve, block size nd of the model's
    layout (:mod:`ffdem.kinds`). Nonlinear models take the Newton solve
    instead (:func:`ffdem.analyses.newton.solve_nonlinear`, replicated on every
    rank), whose linear solves are PETSc's through the solver registry.
    """
    model = setup.model
    dofs_in = engine_dofs(setup)
    kinds, nd = dofs_in.layout, dofs_in.nd
    opts: PetscOptions = spec.options["petsc"]
    opts = dataclasses.replace(opts, solver=resolve_solver(opts.solver, rigid_elastic=kinds.rigid))
    kind = opts.solver
    if kind == "sa" and not kinds.rigid:  # ffdem's levels take 6 × 6 blocks
        raise InputError(RIGID_ONLY)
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
    D = elastic_springs(model)
    loc = _local_system(setup, dofs_in, layout, rank, D, mpi)
    A = create_baij(PETSc, comm, system.n_blocks, loc.indptr, loc.indices, loc.values, bsize=nd)
    modes = local_modes(system, owned_old, nd) if kind == "gamg" else None
    timings["assemble"] = time.perf_counter() - t
    levels, t = None, time.perf_counter()
    if kind == "sa":  # ffdem's own levels from the same rows (docs/petsc.md)
        rows = (loc.indptr, loc.indices, loc.values)
        near = local_rigid_modes(system, owned_old)
        levels = hierarchy_for(PETSc, comm, rows, layout.offsets, near, opts.petsc_options)
    t_levels = time.perf_counter() - t

    q_new, its, rel_res, info = krylov_solve(
        PETSc, A, loc, lo, hi, opts, tol, modes, timings, hierarchy=levels
    )
    timings["setup"] += t_levels  # ffdem's levels are part of the preconditioner's set-up
    dofs = np.empty_like(q_new)
    dofs[layout.order] = q_new
    if not kinds.rigid:  # exact prescribed values, and the in-situ state's tractions
        cons = dofs_in.constrained
        dofs[cons] = dofs_in.prescribed[cons]
    tau = kinds.elastic_tractions(system, dofs, D)
    if model.initial_stress is not None:
        tau = tau + model.initial_stress.tractions
    describe_run(info, kind, comm, layout, its, rel_res, timings, peak_before)
    if not kinds.rigid:
        info.update(n_dofs=nd * system.n_blocks, n_free=int(dofs_in.free_mask.sum()))
    step = {"step": 1, "load_factor": 1.0, "iterations": its, "residual": rel_res}
    rigid, _ = kinds.split(dofs)
    res = finish(
        setup, rigid, tau, iterations=its, history=[step], timings=timings, info=info, t_start=t0
    )
    return with_kind_fields(model, res, dofs)


def describe_run(
    info: dict[str, Any], kind: str, comm: Any, layout: Any, its: int, rel_res: float,
    timings: dict[str, float], peak_before: float | None,
) -> None:  # fmt: skip
    """Add the run's method, ranks, partition and memory to ``info``, and log them."""
    info.update(method="petsc", backend=f"petsc-{kind}", solver=kind, residual=rel_res)
    info.update(iterations=its, ranks=comm.getSize(), partitioner=layout.partitioner)
    info.update(rank=comm.getRank(), owned_blocks=np.diff(layout.offsets).tolist())
    info.update(peak_rss_before_gb=peak_before)
    log.info("PETSc %s on %d ranks (%s): %d iterations, residual %.2e, setup %.3fs, solve %.3fs",
             kind, comm.getSize(), layout.partitioner, its, rel_res, timings["setup"],
             timings["solve"])  # fmt: skip


def krylov_solve(
    PETSc: Any, A: Any, loc: _Local, lo: int, hi: int, opts: PetscOptions, tol: float,
    modes: FloatArray | None, timings: dict[str, float], hierarchy: Any = None,
) -> tuple[FloatArray, int, float, dict[str, Any]]:  # fmt: skip
    """Solve the distributed ``A x = b`` of :func:`_local_system`'s rows (collective).

    ``hierarchy``: ffdem's levels for ``petsc_solver="sa"``
    (:func:`ffdem.solvers.petsc_mg.hierarchy_for`), or None.

    The block size d (6, or 12 with deformable blocks) is that of ``loc.rhs``
    (k, d). ``tol`` is relative to the free part of the right-hand side, as in
    the serial path; ``A`` is destroyed on the way out.

    Returns
    -------
    q_new : (N, d) float
        The whole solution on every rank, in the layout's (new) numbering.
    its : int
    rel_res : float
        ``‖b − A x‖ / ‖b‖`` over the free DOFs of all ranks.
    info : dict
        KSP and PC types (:meth:`KrylovSolve.describe`) and ``peak_rss_solve_gb``.

    Raises
    ------
    SolverError
        Non-finite values, or a residual above ``tol`` (or the user's ``-ksp_rtol``).
    """
    kind = opts.solver
    mpi = A.getComm().tompi4py()
    rhs, free_loc, nd = loc.rhs, loc.free, loc.rhs.shape[1]
    b = A.createVecLeft()
    b.setArray(rhs.ravel())
    x = A.createVecRight()
    x.setArray(np.where(loc.cons[lo:hi], loc.pres[lo:hi], 0.0).ravel())
    # tol is relative to the free part of the rhs (as in the serial path); the
    # constrained rows add diag·u_c to ‖b‖, so the KSP's rtol is scaled down.
    b_free = float(np.sqrt(_allsum(mpi, float(np.sum(rhs[free_loc] ** 2)))))
    b_all = b.norm()
    rtol = tol * b_free / b_all if b_all > 0 and b_free > 0 else tol

    t = time.perf_counter()
    ksp = KrylovSolve(A, kind, opts.petsc_options, rtol, max_it=opts.maxiter, near_null=modes,
                      hierarchy=hierarchy)  # fmt: skip
    timings["setup"] = time.perf_counter() - t
    # A -ksp_rtol from the user replaces tol; PETSc measures it against the whole
    # rhs (constrained rows included), so that is what the check holds it to.
    user_rtol = PETSc.Options().getReal("ksp_rtol", 0.0) or float(
        parse_options(opts.petsc_options).get("ksp_rtol", 0.0)
    )
    check_tol = user_rtol * b_all / b_free if user_rtol and b_free > 0 else tol
    t = time.perf_counter()
    its, rel_res, restarts, floor = solve_checked(
        ksp, A, b, x, rhs, free_loc, b_free, mpi, check_tol
    )
    timings["solve"] = time.perf_counter() - t
    # Peak memory of this rank up to the end of the Krylov solve (before the
    # gather and the replicated post-processing), for docs/scaling.md.
    info: dict[str, Any] = {"peak_rss_solve_gb": _peak_rss_gb(), "restarts": restarts}
    info["residual_floor"] = floor
    check_tol = accepted_tol(check_tol, floor)
    info.update(ksp.describe())
    q_new = _gather(PETSc, x, nd)
    for obj in (x, b, ksp, A):
        obj.destroy()
    if not np.all(np.isfinite(q_new)):
        raise SolverError(f"the PETSc {kind} solve returned non-finite values")
    if b_free > 0 and rel_res > check_tol:
        raise SolverError(
            f"PETSc {kind} solve residual {rel_res:.2e} exceeds tol {check_tol:g} "
            f"(residual floor {floor:.1e}) after {its} iterations"
        )
    return q_new, its, rel_res, info


def _allsum(mpi: Any, value: Any) -> Any:
    """Sum of ``value`` over the ranks."""
    from mpi4py import MPI

    return mpi.allreduce(value, op=MPI.SUM)


@dataclass(frozen=True)
class _Local:
    """This rank's block rows with the constraints applied, and its right-hand side."""

    indptr: IntArray
    indices: IntArray
    values: FloatArray
    rhs: FloatArray  # (k, d): d = 6, or 12 with deformable blocks
    cons: np.ndarray  # (N, d) bool, new numbering
    pres: FloatArray  # (N, d), new numbering
    free: np.ndarray  # (k, d) bool: free DOFs of the owned blocks


def _local_system(
    setup: Setup, dofs: EngineDofs, layout: Any, rank: int, D: FloatArray, mpi: Any
) -> _Local:
    """Local rows of K, constrained DOFs kept as identity rows (:func:`constrained_rows`)."""
    system = setup.model.system
    lo, hi = layout.owned(rank)
    if dofs.layout.rigid:
        indptr, indices, values = local_block_rows(system, D, layout, rank)
    else:
        indptr, indices, values = layout_block_rows(system, D, dofs.layout, layout.new_of_old,
                                                    lo, hi)  # fmt: skip
    cons = dofs.constrained[layout.order]
    pres = dofs.prescribed[layout.order]
    loads = dofs.loads[layout.order[lo:hi]]
    return constrained_rows(indptr, indices, values, lo, hi, cons, pres, loads, mpi)


def constrained_rows(
    indptr: IntArray, indices: IntArray, values: FloatArray, lo: int, hi: int,
    cons: np.ndarray, pres: FloatArray, loads: FloatArray, mpi: Any,
) -> _Local:  # fmt: skip
    """This rank's block rows (nnzb, d, d) with the constraints kept as identity rows.

    The identity rows are scaled by the rule of
    :func:`ffdem.assembly.constraints.kind_mean` over the free DOFs of all
    ranks (one value per DOF kind, d kinds); ``cons`` and ``pres`` (N, d) are
    in the layout's numbering, ``loads`` (k, d) those of the owned blocks.
    ``values`` is modified in place.
    """
    row = np.repeat(np.arange(hi - lo), np.diff(indptr))
    on_diag = np.flatnonzero(indices == lo + row)
    dg = np.diagonal(values[on_diag], axis1=1, axis2=2)  # (k, d)
    free_loc = ~cons[lo:hi]
    sums = _allsum(mpi, np.where(free_loc, dg, 0.0).sum(axis=0))
    counts = _allsum(mpi, free_loc.sum(axis=0))
    rhs = apply_to_rows(indptr, indices, values, lo, cons, pres, loads, kind_mean(sums, counts))
    return _Local(indptr, indices, values, rhs, cons, pres, free_loc)


#: How many times the Krylov solve starts again from its last iterate when the
#: true residual on the free DOFs misses ``tol``: CG stops on its recursively
#: updated residual, which can drift from the true one (as in the serial AMG's
#: CG, ``ffdem.solvers.amg``).
RESTARTS = 3


def solve_checked(
    ksp: Any, A: Any, b: Any, x: Any, rhs: FloatArray, free: np.ndarray, b_free: float,
    mpi: Any, tol: float,
) -> tuple[int, float, int, float]:  # fmt: skip
    """``ksp.solve(b, x)`` held to ``tol`` on the free DOFs, or to what double precision allows.

    While the true residual ``‖b − A x‖ / ‖b‖`` over the free DOFs exceeds
    ``tol``, CG starts again from x (at most :data:`RESTARTS` times; never a
    direct solve). If it still does, the residual floor ``ε ‖|A| |x|‖ / ‖b‖``
    (docs/reliability.md, as ``ffdem.solvers.accuracy.residual_floor``) is
    computed: a residual within ``FLOOR_FACTOR`` of it (and within
    ``MAX_RESIDUAL``, :func:`accepted_tol`) is as good as double precision
    certifies, and the caller returns it; this warns
    (:class:`~ffdem.errors.AccuracyWarning`, on rank 0) that ``tol`` was
    missed and by how much. Collective.

    Returns
    -------
    its : int
        Iterations of all the runs.
    rel_res : float
    restarts : int
    floor : float
        The residual floor, or 0 where ``tol`` was met (not computed).
    """
    its = ksp.solve(b, x)
    rel_res = _free_residual(A, x, rhs, free, b_free, mpi)
    restarts = 0
    if b_free == 0:
        return its, rel_res, restarts, 0.0
    while rel_res > tol and restarts < RESTARTS and ksp.ksp.getType() != "preonly":
        its += ksp.solve(b, x)  # x is the initial guess: CG starts from b − A x
        rel_res = _free_residual(A, x, rhs, free, b_free, mpi)
        restarts += 1
    floor = _residual_floor(A, x, rhs.shape, free, b_free, mpi) if rel_res > tol else 0.0
    if tol < rel_res <= accepted_tol(tol, floor) and mpi.Get_rank() == 0:
        # Returned by the caller, short of tol: say what was achieved (the serial rule,
        # ffdem.solvers.accuracy.judge; no error estimate here).
        from ...solvers.accuracy import accuracy_message, warn_user

        what = f"the PETSc {ksp.ksp.getType()} solve"
        warn_user(accuracy_message(rel_res, floor, tol, what, in_info=False), AccuracyWarning)
    return its, rel_res, restarts, floor


def accepted_tol(tol: float, floor: float) -> float:
    """The residual a PETSc solve is returned at: ``tol``, or up to ``FLOOR_FACTOR`` × the floor.

    The serial rule (:func:`ffdem.solvers.accuracy.accepted`): the floor
    excuses a residual only up to ``MAX_RESIDUAL`` (1 % of the loads out of
    balance); past it the caller's check raises a :class:`SolverError`. A
    residual above ``tol`` within it comes with an ``AccuracyWarning``
    (:func:`solve_checked`).
    """
    from ...solvers.accuracy import accepted

    return accepted(tol, floor)


def _residual_floor(
    A: Any, x: Any, shape: tuple[int, ...], free: np.ndarray, b_free: float, mpi: Any
) -> float:
    """``ε ‖(|A| |x|)_free‖ / ‖b_free‖`` of the distributed matrix (a copy of A, transient)."""
    absA = A.duplicate(copy=True)
    ai, aj, av = absA.getValuesCSR()
    absA.zeroEntries()
    absA.setValuesCSR(ai, aj, np.abs(av))
    absA.assemble()
    ax, y = x.duplicate(), A.createVecLeft()
    x.copy(ax)
    ax.abs()
    absA.mult(ax, y)
    local = np.asarray(y.getArray()).reshape(shape)[free]
    for obj in (absA, ax, y):
        obj.destroy()
    norm = float(np.sqrt(_allsum(mpi, float(np.sum(local**2)))))
    return float(np.finfo(float).eps) * norm / b_free


def _free_residual(
    A: Any, x: Any, rhs: FloatArray, free: np.ndarray, b_free: float, mpi: Any
) -> float:
    """``‖b − A x‖ / ‖b‖`` over the free DOFs of all ranks."""
    r = A.createVecLeft()
    A.mult(x, r)
    res_loc = (rhs - r.getArray().reshape(rhs.shape))[free]
    r.destroy()
    res_free = float(np.sqrt(_allsum(mpi, float(np.sum(res_loc**2)))))
    return res_free / b_free if b_free > 0 else res_free


def _gather(PETSc: Any, x: Any, nd: int = 6) -> FloatArray:
    """The whole distributed vector ``x`` on every rank, as (N, nd) in the new numbering."""
    scatter, xall = PETSc.Scatter.toAll(x)
    scatter.scatter(x, xall, PETSc.InsertMode.INSERT_VALUES, PETSc.ScatterMode.FORWARD)
    q_new = np.asarray(xall.getArray()).reshape(-1, nd).copy()
    scatter.destroy()
    xall.destroy()
    return q_new
