"""``solve(model, method="petsc")`` on a distributed model: every rank holds only its piece.

The model is built on a :class:`~ffdem.parallel.distributed.DistributedBlockSystem`
(:func:`ffdem.parallel.distributed_box_grid`, or
:func:`ffdem.parallel.distribute_system` of a serial geometry): rank r has its
own blocks plus one halo layer, and nothing else of the whole model. The solve (docs/petsc.md,
"A distributed model"):

1. **Supports and loads** are read from the owned blocks only (what the user
   gave halo blocks is ignored; their owners apply it). The checks that need
   the whole model are reductions: the rank of the rigid-body modes on the
   constrained DOFs (a mechanism is refused), and for a floating model the
   balance of the loads, the rigid-mode projection of the loads and the
   pinned block.
2. **Rows**: each rank builds its own block rows from the contacts of its
   piece (:func:`ffdem.parallel.rows.block_rows`), the constraints kept as
   identity rows (:func:`ffdem.assembly.constraints.apply_to_rows`, the halo's
   constraint flags and prescribed values taken from their owners), into a
   BAIJ (block size 6) matrix; CG + GAMG with the rigid-body modes of the
   whole model as near-null space, or MUMPS, as for the replicated model.
3. **Post-processing** per rank: the DOFs of the owned and halo blocks (one
   ghost scatter), the tractions of every local contact, the stress and the
   reactions of the owned blocks. The :class:`~ffdem.analyses.result.Result`
   covers the local blocks and contacts of ``model.system``; stress and
   reactions of halo blocks are NaN (their contacts are not all local).

With deformable blocks on any rank's piece, every rank takes the 12-DOF
layout of :mod:`ffdem.analyses.petsc_deformable` (rows of 12 × 12 blocks,
strain constraints and loads, near-null space with zero strains, a 12-DOF
ghost scatter) and the result carries the strains. An in-situ stress is
refused on every rank.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from ...assembly import (
    block_stress,
    contact_mean_tractions,
    face_traction_stress,
    gather_point_forces,
)
from ...assembly.constraints import apply_to_rows, kind_mean
from ...assembly.nullspace import near_nullspace
from ...errors import InputError, MechanismError, SolverError
from ...geometry.faces import FloatArray, IntArray
from ...kinds import DofLayout
from ...model import Model
from ...parallel.distributed import DistributedBlockSystem
from ...parallel.rows import block_rows, layout_block_rows
from ...solvers.petsc import KrylovSolve, create_baij, import_petsc
from ...solvers.petsc_mg import hierarchy_for
from ...solvers.petsc_options import resolve_solver
from ...solvers.registry import PetscOptions, SolverSpec
from ..common import elastic_springs
from ..dofs import with_kind_fields
from ..result import Result
from .replicated import _allsum, _peak_rss_gb, accepted_tol, solve_checked


def check_distributed(model: Model, spec: SolverSpec) -> bool:
    """True when ``model`` is distributed and goes to :func:`solve_distributed`.

    Raises
    ------
    InputError
        A distributed model cut for several ranks with a method other than
        ``"petsc"`` (a serial solver would solve one rank's piece alone), or
        (nonlinear joints go to :mod:`.newton_distributed`).
    """
    system = model.system
    if not isinstance(system, DistributedBlockSystem):
        return False
    if not spec.distributed:
        if system.size == 1:
            return False  # the piece of one rank is the whole model: any solver will do
        raise InputError(
            f"this model is distributed over {system.size} ranks; solve it with "
            "method='petsc' (a serial method would solve this rank's piece alone)"
        )
    return True


def modes(system: DistributedBlockSystem, blocks: IntArray) -> FloatArray:
    """Rows (6k, 6) of the whole model's rigid-body modes for the local ``blocks``.

    :func:`~ffdem.assembly.nullspace.near_nullspace` scales rotations by the
    piece's own length; every rank's rows must belong to the same six global
    vectors, so they are rescaled to the whole model's length scale.
    """
    B = near_nullspace(system, blocks, center=system.global_center)
    B[:, 3:] *= system.length_scale / system.global_length_scale
    return B


class _Comm:
    """The PETSc and mpi4py views of ``COMM_WORLD``, and the ghost scatter of a piece.

    ``nd`` is the DOFs per block of the scattered rows: 6, or 12 with deformable blocks.
    """

    def __init__(self, system: DistributedBlockSystem, nd: int = 6) -> None:
        self.nd = nd
        self.PETSc = PETSc = import_petsc()
        self.comm = PETSc.COMM_WORLD
        self.mpi = self.comm.tompi4py()
        if (self.comm.getRank(), self.comm.getSize()) != (system.rank, system.size):
            raise InputError(
                f"the model was cut for rank {system.rank} of {system.size}, but this process "
                f"is rank {self.comm.getRank()} of {self.comm.getSize()}"
            )
        lo, hi = system.owned_range
        self.n_owned = hi - lo
        self.x = PETSc.Vec().createMPI((nd * self.n_owned, nd * system.n_global), comm=self.comm)
        self.local = PETSc.Vec().createSeq(nd * system.n_blocks, comm=PETSc.COMM_SELF)
        ids = np.asarray(system.global_ids, dtype=PETSc.IntType)
        iset = PETSc.IS().createBlock(nd, ids, comm=PETSc.COMM_SELF)
        self.scatter = PETSc.Scatter().create(self.x, iset, self.local, None)
        iset.destroy()

    def ghost(self, owned_rows: FloatArray) -> FloatArray:
        """(n_local, nd) values of every local block from the owners' rows (k, nd)."""
        self.x.setArray(np.ascontiguousarray(owned_rows, dtype=float).ravel())
        return self.from_vec(self.x)

    def from_vec(self, x: Any) -> FloatArray:
        """(n_local, nd) values of a distributed vector (owned layout) at the local blocks."""
        P = self.PETSc
        self.scatter.scatter(x, self.local, P.InsertMode.INSERT_VALUES, P.ScatterMode.FORWARD)
        return np.asarray(self.local.getArray()).reshape(-1, self.nd).copy()

    def sum(self, value: Any) -> Any:
        return _allsum(self.mpi, value)

    def destroy(self) -> None:
        for obj in (self.scatter, self.local, self.x):
            obj.destroy()


def _supports(system: DistributedBlockSystem, own: IntArray, cons: np.ndarray, c: _Comm) -> bool:
    """Check the supports of the whole model by reductions; True when it floats.

    A connected component is supported exactly when the rigid-body modes
    restricted to its constrained DOFs have rank 6 (as
    :func:`ffdem.analyses.supports.plan_supports` checks); here the 6 × 6 Gram
    matrix of those rows is summed per component over the ranks. A model with
    no constraint at all and one component floats.
    """
    rows = cons[own]  # (k, 6)
    n_cons = int(c.sum(int(rows.sum())))
    if n_cons == 0 and system.n_components == 1:
        return system.n_global > 1
    B = modes(system, own).reshape(-1, 6, 6)
    B[:, 3:, :] *= system.global_length_scale  # rotation rows as dimensionless as translations
    B = B * rows[:, :, None]
    G = np.zeros((system.n_components, 6, 6))
    np.add.at(G, system.component[own], np.einsum("kij,kil->kjl", B, B))
    counts = np.bincount(system.component[own], rows.sum(axis=1), system.n_components)
    G, counts = c.sum(G), c.sum(counts)
    for comp in range(system.n_components):
        s = np.sqrt(np.clip(np.linalg.eigvalsh(G[comp]), 0.0, None))
        if int(np.sum(s > 1e-9 * max(1.0, np.sqrt(counts[comp])))) < 6:
            where = "the model" if system.n_components == 1 else f"connected component {comp}"
            raise MechanismError(
                f"{where} has too few supports ({int(counts[comp])} constrained DOFs leave "
                "a rigid-body mode free); fix or prescribe more DOFs"
            )
    return False


def _floating(
    system: DistributedBlockSystem, own: IntArray, loads: FloatArray, tol: float, c: _Comm
) -> tuple[FloatArray, int]:
    """Balanced loads of the owned blocks and the pinned block's distributed number.

    The reductions of :func:`~ffdem.analyses.supports.check_equilibrium` and
    :func:`~ffdem.analyses.supports.project_out_rigid` over all ranks; the pin
    is the block nearest to the centroid of all blocks (lowest serial index on ties).
    """
    x, L, xbar = system.centroids[own], system.global_length_scale, system.global_center
    F, M = loads[:, :3], loads[:, 3:]
    net_f = c.sum(F.sum(axis=0))
    net_m = c.sum((M + np.cross(x - xbar, F)).sum(axis=0))
    scale = c.sum(np.linalg.norm(F, axis=1).sum() + np.linalg.norm(M, axis=1).sum() / L)
    err = max(np.linalg.norm(net_f), np.linalg.norm(net_m) / L) / scale if scale > 0 else 0.0
    if err > tol:
        raise InputError(
            "the model has no supports (floating) but its loads are not self-equilibrated: "
            f"net force {np.array2string(net_f, precision=4)} N, net moment "
            f"{np.array2string(net_m, precision=4)} N·m (relative {err:.2e} > {tol:g}); "
            "add supports or balance the loads"
        )
    B = modes(system, own)
    f = loads.ravel()
    coef = np.linalg.solve(c.sum(B.T @ B), c.sum(B.T @ f))
    balanced = (f - B @ coef).reshape(loads.shape)
    d = np.linalg.norm(x - xbar, axis=1)
    i = int(np.lexsort((system.serial_ids[own], d))[0]) if len(own) else 0
    cand = (float(d[i]), int(system.serial_ids[own][i]), int(system.global_ids[own][i]))
    best = min(c.mpi.allgather(cand if len(own) else (np.inf, 0, -1)))
    return balanced, best[2]


def _remove_mean_rigid_motion(
    system: DistributedBlockSystem, own: IntArray, q: FloatArray, c: _Comm
) -> FloatArray:
    """:func:`~ffdem.analyses.supports.remove_mean_rigid_motion` with sums over all ranks.

    ``q`` (n_local, 6) covers the local blocks; the means are over the owned ones.
    """
    v, x = system.volumes, system.centroids
    vol = c.sum(float(v[own].sum()))
    xbar = c.sum(v[own] @ x[own]) / vol
    rot = c.sum(v[own] @ q[own, 3:]) / vol
    u = q[:, :3] - np.cross(rot, x - xbar)
    u = u - c.sum(v[own] @ u[own]) / vol
    return np.hstack([u, q[:, 3:] - rot])


def solve_distributed(
    model: Model, spec: SolverSpec, tol: float, equilibrium_tol: float, t0: float
) -> Result:
    """The elastic :func:`ffdem.solve` of a distributed model, ``method="petsc"`` (collective)."""
    system = model.system
    assert isinstance(system, DistributedBlockSystem)
    opts: PetscOptions = spec.options["petsc"]
    timings: dict[str, float] = {}
    peak_before = _peak_rss_gb()
    # One layout on every rank: a piece without deformable blocks takes the 12-DOF one
    # when another rank's piece has some, or the ranks would build different matrices.
    kinds = DofLayout.build(tuple(model.kinds), model.kind_index, wide=_any_deformable(model))
    opts = dataclasses.replace(opts, solver=resolve_solver(opts.solver, kinds.rigid))
    c = _Comm(system, kinds.n_dofs)
    try:
        result = _solve(model, system, kinds, opts, tol, equilibrium_tol, c, timings)
    finally:
        c.destroy()
    timings["total"] = time.perf_counter() - t0
    result.timings.update(timings)
    result.info.update(peak_rss_before_gb=peak_before)
    return result


def _any_deformable(model: Model) -> bool:
    """True when a block of any rank's piece is deformable (a collective decision).

    A piece without deformable blocks must still take the 12-DOF layout when
    another rank's piece has some, or the ranks would build different matrices.

    Raises
    ------
    InputError
        On every rank, when any rank's model has an initial stress (not distributed yet).
    """
    from mpi4py import MPI

    mpi = import_petsc().COMM_WORLD.tompi4py()
    deformable = bool(mpi.allreduce(bool(model.has_deformable), op=MPI.LOR))
    if mpi.allreduce(bool(model.has_initial_stress), op=MPI.LOR):
        raise InputError(
            "an in-situ stress (set_initial_stress) is not supported on a distributed model "
            "yet: build the model whole (ffdem.box_grid) for it"
        )
    return deformable


def _solve(
    model: Model,
    system: DistributedBlockSystem,
    kinds: DofLayout,
    opts: PetscOptions,
    tol: float,
    equilibrium_tol: float,
    c: _Comm,
    timings: dict[str, float],
) -> Result:
    """Supports, rows, solve and post-processing; every check is decided alike on all ranks."""
    own = system.owned_blocks
    loads = np.asarray(model.loads[own])
    bad_rows = np.flatnonzero(~np.isfinite(loads).all(axis=1))
    # A collective decision: a rank that raised alone would leave the others waiting.
    bad = int(c.mpi.allreduce(int(system.serial_ids[own][bad_rows[0]]) if len(bad_rows) else -1,
                              op=_max()))  # fmt: skip
    if bad >= 0:
        raise InputError(f"the load on block {bad} (serial index) is not finite")
    cons_own = model.constrained[own].astype(float)
    pres_own = np.where(model.prescribed[own], model.prescribed_values[own], 0.0)
    floating = _supports(system, own, model.constrained, c)
    if floating:
        loads, pin = _floating(system, own, loads, equilibrium_tol, c)
        lo = system.owned_range[0]
        if lo <= pin < lo + len(own):
            cons_own[pin - lo] = 1.0
    if not kinds.rigid:  # further DOFs on some rank (docs/petsc.md)
        cons_own, pres_own, loads = _on_layout(model, kinds, own, cons_own, pres_own, loads)
    cons = c.ghost(cons_own) > 0.5  # the owners' flags, halo included
    pres = c.ghost(pres_own)
    D = elastic_springs(model)
    sol = _assemble_and_solve(system, D, kinds, cons, pres, loads, opts, tol, c, timings)
    q = c.ghost(sol["x_owned"])
    t = time.perf_counter()
    tau = kinds.elastic_tractions(system, q, D)
    q_rigid, _ = kinds.split(q)  # a view: the mean rigid motion leaves q itself
    if floating:
        q_rigid[:] = _remove_mean_rigid_motion(system, own, q_rigid.copy(), c)
    cons_r, _ = kinds.split(cons)
    loads_r, _ = kinds.split(loads)
    result = _result(model, q_rigid, tau, cons_r, loads_r, own, sol, floating)
    if not kinds.rigid:  # the kinds' fields (strains, C : ε of the deformable blocks)
        result = with_kind_fields(model, result, q, kinds)
        result.stress[~system.owned] = np.nan
        result.info["n_dofs"] = kinds.n_dofs * system.n_global
    timings["post"] = time.perf_counter() - t
    return result


def _on_layout(
    model: Model, kinds: DofLayout, own: IntArray, cons: FloatArray, pres: FloatArray,
    loads: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:  # fmt: skip
    """The owned rows (k, 6) of constraints, prescribed values and loads on the layout (k, nd).

    As the serial engine (:func:`ffdem.analyses.dofs.engine_dofs`): the DOFs a
    block's kind lacks and the user-fixed further DOFs are constrained at zero,
    and the further loads are the kinds' (the strain loads of the load dyads).
    """
    nd = kinds.n_dofs
    k = len(own)
    cons_nd, pres_nd = np.zeros((k, nd)), np.zeros((k, nd))
    cons_nd[:] = ~kinds.has[own]
    cons_nd[:, :6] = cons
    pres_nd[:, :6] = pres
    for name, mask in model.extra_fixed.items():
        if name in kinds.names:
            cons_nd[mask[own], kinds.names.index(name)] = 1.0
    loads_nd = kinds.load_vector(loads, np.asarray(model.load_dyads)[own])
    return cons_nd, pres_nd, loads_nd


def _assemble_and_solve(
    system: DistributedBlockSystem,
    D: FloatArray,
    kinds: DofLayout,
    cons: np.ndarray,
    pres: FloatArray,
    loads: FloatArray,
    opts: PetscOptions,
    tol: float,
    c: _Comm,
    timings: dict[str, float],
) -> dict[str, Any]:
    """This rank's rows into a BAIJ matrix, the constraints as identity rows, and the KSP.

    The rows are nd × nd blocks of the layout ``kinds`` (:func:`layout_block_rows`
    where it is not the rigid one).
    """
    PETSc = c.PETSc
    t = time.perf_counter()
    lo, hi = system.owned_range
    nd = c.nd
    if kinds.rigid:
        indptr, indices, values = block_rows(system, D, system.global_ids, lo, hi, system.n_global)
    else:
        indptr, indices, values = layout_block_rows(
            system, D, kinds, system.global_ids, lo, hi, system.n_global
        )
    # apply_to_rows indexes constraint arrays by column; in the local blocks sorted by
    # distributed number the owned ones are contiguous from lo_pos.
    srt = np.argsort(system.global_ids, kind="stable")
    gs = system.global_ids[srt]
    cpos, lo_pos = np.searchsorted(gs, indices), int(np.searchsorted(gs, lo))
    free_own = ~cons[srt[lo_pos : lo_pos + hi - lo]]
    row = np.repeat(np.arange(hi - lo), np.diff(indptr))
    dg = np.diagonal(values[np.flatnonzero(indices == lo + row)], axis1=1, axis2=2)
    scale = kind_mean(c.sum(np.where(free_own, dg, 0.0).sum(axis=0)), c.sum(free_own.sum(axis=0)))
    rhs = apply_to_rows(indptr, cpos, values, lo_pos, cons[srt], pres[srt], loads, scale)
    near = _near(system, nd) if opts.solver == "gamg" else None
    hierarchy, t_levels = None, 0.0
    if opts.solver == "sa":  # ffdem's levels from the same rows, before PETSc copies them
        # The rows are the assembly; the levels and PETSc's copy of the rows count as set-up.
        timings["assemble"], peak_assemble = time.perf_counter() - t, _peak_rss_gb()
        t = time.perf_counter()
        hierarchy = hierarchy_for(PETSc, c.comm, (indptr, indices, values), system.offsets,
                                  _near(system, nd), opts.petsc_options)  # fmt: skip
    A = create_baij(PETSc, c.comm, system.n_global, indptr, indices, values, bsize=nd)
    # PETSc holds its own copy now: the NumPy rows would double K during the solve.
    del indptr, indices, values, row, cpos, dg
    if hierarchy is None:
        timings["assemble"], peak_assemble = time.perf_counter() - t, _peak_rss_gb()
    else:
        t_levels = time.perf_counter() - t  # the levels and PETSc's copy of the rows
    b, x = A.createVecLeft(), A.createVecRight()
    b.setArray(rhs.ravel())
    x.setArray(np.where(~free_own, pres[srt[lo_pos : lo_pos + hi - lo]], 0.0).ravel())
    b_free = float(np.sqrt(c.sum(float(np.sum(rhs[free_own] ** 2)))))
    b_all = b.norm()
    rtol = tol * b_free / b_all if b_all > 0 and b_free > 0 else tol
    t = time.perf_counter()
    ksp = KrylovSolve(A, opts.solver, opts.petsc_options, rtol, max_it=opts.maxiter,
                      near_null=near, hierarchy=hierarchy)  # fmt: skip
    timings["setup"] = time.perf_counter() - t + t_levels
    peak_setup = _peak_rss_gb()
    t = time.perf_counter()
    its, rel_res, restarts, floor = solve_checked(ksp, A, b, x, rhs, free_own, b_free, c.mpi, tol)
    timings["solve"] = time.perf_counter() - t
    peak_solve = _peak_rss_gb()
    info: dict[str, Any] = ksp.describe()
    info.update(solver=opts.solver, restarts=restarts, residual_floor=floor)
    tol = accepted_tol(tol, floor)
    x_owned = np.asarray(x.getArray()).reshape(-1, nd).copy()
    for obj in (x, b, ksp, A):
        obj.destroy()
    if not bool(c.mpi.allreduce(bool(np.all(np.isfinite(x_owned))), op=_land())):
        raise SolverError(f"the PETSc {opts.solver} solve returned non-finite values")
    if b_free > 0 and rel_res > tol:
        raise SolverError(
            f"PETSc {opts.solver} solve residual {rel_res:.2e} exceeds tol {tol:g} "
            f"(residual floor {floor:.1e}) after {its} iterations"
        )
    return {"x_owned": x_owned, "iterations": its, "residual": rel_res, "info": info,
            "peak_rss_solve_gb": peak_solve, "peak_rss_assemble_gb": peak_assemble,
            "peak_rss_setup_gb": peak_setup}  # fmt: skip


def _near(system: DistributedBlockSystem, nd: int) -> FloatArray:
    """(k nd, 6) rigid-mode rows of the owned blocks; zero on a kind's further DOFs."""
    rows_of = np.zeros((len(system.owned_blocks), nd, 6))
    rows_of[:, :6] = modes(system, system.owned_blocks).reshape(-1, 6, 6)
    return rows_of.reshape(-1, 6)


def _land() -> Any:
    from mpi4py import MPI

    return MPI.LAND


def _max() -> Any:
    from mpi4py import MPI

    return MPI.MAX


def _result(
    model: Model,
    q: FloatArray,
    tau: FloatArray,
    cons: np.ndarray,
    loads_own: FloatArray,
    own: IntArray,
    sol: dict[str, Any],
    floating: bool,
) -> Result:
    """The :class:`Result` over the local blocks (halo stresses and reactions NaN).

    A halo block lacks the contacts beyond the halo, so its stresses are not
    claimed; an owned block has all its contacts here (one halo layer), so its
    ``stress`` and ``recovered_stress`` are those of the whole model.
    """
    system = model.system
    assert isinstance(system, DistributedBlockSystem)
    halo = ~system.owned
    stress = block_stress(system, tau, model.load_dyads)
    stress[halo] = np.nan
    recovered = face_traction_stress(system, tau, model.load_dyads, model.load_couples)
    recovered[halo] = np.nan
    sn, ss = contact_mean_tractions(system, tau)
    applied = np.asarray(model.loads, dtype=float).copy()
    applied[own] = loads_own
    reactions = gather_point_forces(system, tau) - applied
    reactions[~cons] = 0.0
    reactions[halo] = np.nan
    its = int(sol["iterations"])
    info = dict(sol["info"])
    info.update(
        method="petsc", backend=f"petsc-{info.get('solver', 'gamg')}", residual=sol["residual"]
    )
    info.update(iterations=its, ranks=system.size, rank=system.rank, distributed=True)
    info.update(partitioner=system.partitioner, owned_blocks=np.diff(system.offsets).tolist())
    info.update(local_blocks=system.n_blocks, halo_blocks=int(halo.sum()), floating=floating)
    info.update(n_dofs=6 * system.n_global, reactions=reactions)
    # This rank's peak RSS up to each stage (GiB; ru_maxrss, so never falling).
    for key in ("peak_rss_assemble_gb", "peak_rss_setup_gb", "peak_rss_solve_gb"):
        info[key] = sol[key]
    step = {"step": 1, "load_factor": 1.0, "iterations": its, "residual": sol["residual"]}
    return Result(
        displacement=q[:, :3].copy(),
        rotation=q[:, 3:].copy(),
        stress=stress,
        contact_normal_stress=sn,
        contact_shear_stress=ss,
        contact_state=np.zeros(system.contacts.n_contacts, dtype=np.int64),
        iterations=its,
        history=[step],
        info=info,
        reactions=reactions,
        applied_loads=applied,
        recovered_stress=recovered,
    )
