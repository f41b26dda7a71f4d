"""``solve(model, method="petsc")`` of a model with deformable blocks: 12 DOFs per block.

The rigid path (:mod:`ffdem.analyses.petsc_solve`) with the 12-DOF layout of
:mod:`ffdem.assembly.deformable`; every rank holds the whole model, as there
(docs/petsc.md):

1. The blocks are partitioned and renumbered in the same way
   (:func:`ffdem.parallel.partition.make_layout`).
2. Each rank builds the block rows of the blocks it owns as 12 × 12 blocks:
   the 24 × 24 stiffness ``Σ_p w Bᵀ D B`` of every contact that touches one of
   them (:func:`ffdem.assembly.deformable.contact_matrices`) and ``V C`` on the
   strain DOFs of its deformable blocks. They go into a BAIJ matrix of block
   size 12.
3. The constraints are the serial deformable path's
   (:func:`ffdem.analyses.deformable._constrained`: the supports, the strain
   DOFs of rigid blocks and the fixed strains), kept as identity rows scaled
   per DOF kind over the 12 kinds
   (:func:`ffdem.assembly.constraints.apply_to_rows`), with ``K_fc u_c`` on the
   right-hand side. The loads carry the strain loads of the tractions and,
   for an in-situ state, ``−F₀`` (:func:`~ffdem.analyses.deformable._load_vector`).
4. CG + GAMG, whose near-null space is the six rigid-body modes of the whole
   model with zero strain components (a rigid motion strains nothing), or
   MUMPS. The solution is gathered to every rank, which builds the
   :class:`~ffdem.analyses.result.Result` with its strains
   (:func:`~ffdem.analyses.deformable.with_strain`).

Nonlinear joints on a deformable model with ``method="petsc"`` are refused
(the serial Newton driver takes ``"direct"``, ``"amg"`` or ``"auto"``). A distributed
model (:func:`ffdem.parallel.distributed_box_grid`) with deformable blocks
uses :func:`deformable_block_rows` from its piece
(:mod:`ffdem.analyses.petsc_distributed`).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from ..assembly import deformable as dfm
from ..assembly import face_frame_D
from ..errors import InputError
from ..geometry import BlockSystem
from ..geometry.faces import FloatArray, IntArray
from ..parallel.partition import make_layout
from ..solvers.petsc import create_baij, import_petsc
from ..solvers.petsc_mg import RIGID_ONLY
from ..solvers.petsc_options import resolve_solver
from ..solvers.registry import PetscOptions, SolverSpec
from .common import Setup, finish
from .deformable import NDOF, _constrained, _load_vector, block_elasticity, with_strain
from .petsc_solve import (
    _peak_rss_gb,
    constrained_rows,
    describe_run,
    krylov_solve,
    local_rigid_modes,
)
from .result import Result


def deformable_block_rows(
    system: BlockSystem,
    D: FloatArray,
    block_C: FloatArray,
    numbers: IntArray,
    lo: int,
    hi: int,
    n_cols: int | None = None,
) -> tuple[IntArray, IntArray, FloatArray]:
    """Block rows ``lo .. hi - 1`` of the 12-DOF stiffness, in the numbering ``numbers``.

    As :func:`ffdem.parallel.rows.block_rows` does for 6 DOFs: ``system`` is the
    whole model (``numbers`` a permutation) or a rank's piece of a distributed
    model (``numbers`` its ``global_ids``; one halo layer gives every owned
    block all its contacts).

    Parameters
    ----------
    system : BlockSystem
    D : (M, 3, 3) float, Pa/m
        Spring matrices of all contacts of ``system``.
    block_C : (N, 6, 6) float, Pa
        Elasticity of every block of ``system`` (zero for rigid blocks).
    numbers : (N,) int
        Global number of each block (``Layout.new_of_old``, or ``global_ids``).
    lo, hi : int
        The rows to build (global numbers); each must be the number of a block of ``system``.
    n_cols : int, optional
        Global number of blocks (default: the blocks of ``system``).

    Returns
    -------
    indptr : (hi − lo + 1,) int
    indices : (nnzb,) int
        New block column numbers, sorted within each row.
    values : (nnzb, 12, 12) float
        The same blocks as :func:`ffdem.assembly.deformable.assemble` renumbered.
    """
    n = max(system.n_blocks, system.n_blocks if n_cols is None else int(n_cols))
    pairs = system.contacts.pairs
    na, nb = numbers[pairs[:, 0]], numbers[pairs[:, 1]]
    own_a = (na >= lo) & (na < hi)
    own_b = (nb >= lo) & (nb < hi)
    touch = np.flatnonzero(own_a | own_b)
    Kc = dfm.contact_matrices(system, D, touch)
    sa, sb = own_a[touch], own_b[touch]
    a, b = na[touch], nb[touch]
    diag = np.arange(lo, hi)
    mine = np.flatnonzero((numbers >= lo) & (numbers < hi))
    local = np.empty(hi - lo, dtype=np.int64)  # the block of system numbered lo + i
    local[numbers[mine] - lo] = mine
    own_C = np.zeros((hi - lo, NDOF, NDOF))
    own_C[:, 6:, 6:] = system.volumes[local, None, None] * block_C[local]
    p, q = slice(0, NDOF), slice(NDOF, 2 * NDOF)
    rows = np.concatenate([diag, a[sa], a[sa], b[sb], b[sb]])
    cols = np.concatenate([diag, a[sa], b[sa], a[sb], b[sb]])
    vals = np.concatenate(
        [own_C, Kc[sa][:, p, p], Kc[sa][:, p, q], Kc[sb][:, q, p], Kc[sb][:, q, q]]
    ).reshape(-1, NDOF * NDOF)
    key = (rows - lo).astype(np.int64) * n + cols
    srt = np.argsort(key, kind="stable")
    key = key[srt]
    start = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    summed = np.add.reduceat(vals[srt], start, axis=0).reshape(-1, NDOF, NDOF)
    uniq = key[start]
    indptr = np.zeros(hi - lo + 1, dtype=np.int64)
    np.cumsum(np.bincount(uniq // n, minlength=hi - lo), out=indptr[1:])
    return indptr, uniq % n, summed


def deformable_modes(system: BlockSystem, blocks: IntArray) -> FloatArray:
    """Rows (12k, 6) of the six global rigid-body modes for ``blocks``, zero strains.

    The rigid rows are :func:`~ffdem.analyses.petsc_solve.local_rigid_modes`
    (rotations about the centroid of all blocks, so that every rank's rows
    belong to the same six vectors); a rigid motion strains nothing.
    """
    B = np.zeros((len(blocks), NDOF, 6))
    B[:, :6, :] = local_rigid_modes(system, blocks).reshape(-1, 6, 6)
    return B.reshape(-1, 6)


def solve_petsc_deformable(setup: Setup, spec: SolverSpec, tol: float, t0: float) -> Result:
    """The elastic :func:`ffdem.solve` of a deformable model with ``method="petsc"`` (collective).

    Returns
    -------
    Result
        As :func:`ffdem.analyses.deformable.solve_deformable` gives, with the
        PETSc run's ``info`` (``ranks``, ``partitioner``, ``pc_type``, ...).
    """
    opts: PetscOptions = spec.options["petsc"]
    opts = dataclasses.replace(opts, solver=resolve_solver(opts.solver, rigid_elastic=False))
    model = setup.model
    system = model.system
    n = system.n_blocks
    PETSc = import_petsc()
    comm = PETSc.COMM_WORLD
    timings: dict[str, float] = {}
    peak_before = _peak_rss_gb()

    if opts.solver == "sa":  # ffdem's levels take 6 × 6 blocks
        raise InputError(RIGID_ONLY)
    t = time.perf_counter()
    layout = make_layout(system, comm, opts.partitioner)
    lo, hi = layout.owned(comm.getRank())
    timings["partition"] = time.perf_counter() - t

    t = time.perf_counter()
    kn, ks = model.spring_stiffness()
    D = face_frame_D(system.contacts.normals, kn, ks)
    cons_old = _constrained(setup)
    q_old, loads_old = _load_vector(setup, cons_old)
    order = layout.order
    indptr, indices, values = deformable_block_rows(
        system, D, block_elasticity(model), layout.new_of_old, lo, hi
    )
    loc = constrained_rows(
        indptr, indices, values, lo, hi, cons_old[order], q_old.reshape(n, NDOF)[order],
        loads_old.reshape(n, NDOF)[order[lo:hi]], comm.tompi4py(),
    )  # fmt: skip
    A = create_baij(PETSc, comm, n, loc.indptr, loc.indices, loc.values, bsize=NDOF)
    modes = deformable_modes(system, order[lo:hi]) if opts.solver == "gamg" else None
    timings["assemble"] = time.perf_counter() - t

    q_new, its, rel_res, info = krylov_solve(PETSc, A, loc, lo, hi, opts, tol, modes, timings)
    dofs = np.empty_like(q_new)
    dofs[order] = q_new
    dofs[cons_old] = q_old.reshape(n, NDOF)[cons_old]  # exact prescribed values
    tau = dfm.elastic_tractions(system, dofs, D)
    if model.initial_stress is not None:
        tau = tau + model.initial_stress.tractions
    describe_run(info, opts.solver, comm, layout, its, rel_res, timings, peak_before)
    info.update(n_dofs=NDOF * n, n_free=int((~cons_old).sum()))
    step: dict[str, Any] = {"step": 1, "load_factor": 1.0, "iterations": its}
    step["residual"] = rel_res
    res = finish(
        setup, dofs[:, :6], tau, iterations=its, history=[step], timings=timings, info=info,
        t_start=t0,
    )  # fmt: skip
    return with_strain(model, res, dofs[:, 6:])
