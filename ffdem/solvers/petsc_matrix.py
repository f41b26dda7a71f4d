"""Distributed PETSc matrices from a rank's block rows: BAIJ assembly and the near-null space.

Both the solver back end (:mod:`.petsc`) and ffdem's own distributed hierarchy
(:mod:`.petsc_mg`, whose levels and prolongators are BAIJ matrices) build
matrices here; :mod:`.petsc` configures its preconditioner with
:mod:`.petsc_mg`, so with these builders in :mod:`.petsc` the two modules
imported each other.

Nothing here imports PETSc: the caller passes the ``PETSc`` module it loaded
(:func:`ffdem.solvers.petsc_options.import_petsc`), and :func:`set_near_nullspace`
imports mpi4py when called, so the serial install can import this module.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..geometry.faces import FloatArray, IntArray

__all__ = ["create_baij", "set_near_nullspace"]


def create_baij(
    PETSc: Any,
    comm: Any,
    n_blocks: int,
    indptr: IntArray,
    indices: IntArray,
    values: FloatArray,
    bsize: int = 6,
    cols: tuple[int, int] | None = None,
) -> Any:
    """Distributed BAIJ matrix (block size ``bsize``) from this rank's block rows.

    Parameters
    ----------
    PETSc : module
    comm : petsc4py.PETSc.Comm
    n_blocks : int
        Global number of block rows.
    indptr : (n_local + 1,) int
        Block-row pointers of this rank's rows.
    indices : (nnzb,) int
        Global block column of each stored block, sorted within a row.
    values : (nnzb, bsize, bsize) float
        Row-major blocks (PETSc's default ``MAT_ROW_ORIENTED``).
    bsize : int
        DOFs per block: 6 for rigid blocks, 12 for a model with deformable
        blocks (:mod:`ffdem.assembly.deformable`).
    cols : (local, global) block columns, optional
        For a rectangular matrix (a prolongator); marked symmetric otherwise.
    """
    n_local = len(indptr) - 1
    c_local, c_global = (n_local, n_blocks) if cols is None else cols
    A = PETSc.Mat().createBAIJ(
        size=((bsize * n_local, bsize * n_blocks), (bsize * c_local, bsize * c_global)),
        bsize=bsize,
        csr=(
            np.asarray(indptr, dtype=PETSc.IntType),
            np.asarray(indices, dtype=PETSc.IntType),
            np.ascontiguousarray(values, dtype=PETSc.ScalarType).reshape(-1),
        ),
        comm=comm,
    )
    if cols is None:
        A.setOption(PETSc.Mat.Option.SYMMETRIC, True)
    A.assemble()
    return A


def set_near_nullspace(PETSc: Any, A: Any, modes: FloatArray) -> None:
    """Attach rigid-body modes as the near-null space of A, orthonormalised globally.

    Parameters
    ----------
    modes : (n_local, k) float
        This rank's rows of the k mode vectors, in A's row order.
    """
    from mpi4py import MPI

    comm = A.getComm().tompi4py()
    gram = comm.allreduce(modes.T @ modes, op=MPI.SUM)
    # B R⁻¹ with Gram = Rᵀ R is orthonormal; PETSc requires orthonormal vectors.
    R = np.linalg.cholesky(gram).T
    Q = np.linalg.solve(R.T, modes.T).T
    vecs = []
    for j in range(Q.shape[1]):
        v = A.createVecLeft()
        v.setArray(np.ascontiguousarray(Q[:, j]))
        vecs.append(v)
    A.setNearNullSpace(PETSc.NullSpace().create(vectors=vecs, comm=A.getComm()))
