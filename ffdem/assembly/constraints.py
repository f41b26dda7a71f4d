"""Constraints on a block stiffness: condensation, identity rows, and their diagonal.

A constrained DOF (fixed, prescribed, or pinned on a floating model) is
handled in one of two ways (docs/theory.md §7, §10):

- **condensed out**: the scalar matrix keeps the free rows and columns only
  (:meth:`~ffdem.assembly.pattern.StiffnessPattern.reduced`), the right-hand
  side is ``F_f − K_fc u_c`` (:func:`condensed_rhs`) and the solution is put
  back with the prescribed values (:func:`expand`); direct solvers use this;
- **kept as an identity row**: the row and column are zeroed and the diagonal
  gets a positive scale, so that 6 × 6 blocks (and the rigid-body near-null
  space) survive; AMG, the Newton loop and PETSc use this.

The scale of an identity row does not change the solution (the row is
decoupled), only what a preconditioner sees. One rule gives it everywhere
(:func:`kind_mean`): per DOF kind (ux … rz), the mean diagonal of the free
DOFs, so that the identity rows sit inside the spectrum of the free part. It
is the rule PETSc needs (one value per kind, agreed by all ranks), and the
serial block-reduced matrix uses it too; for the serial solves the change from
the former per-block maximum moved results by at most 2e-15 relative.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..geometry.faces import FloatArray, IntArray


def condensed_rhs(K: Any, loads: FloatArray, prescribed: FloatArray, rows: IntArray) -> FloatArray:
    """``F − K u_c`` on ``rows`` (the free rows), for K (6N × 6N) and u_c in ``prescribed``.

    Parameters
    ----------
    K : (6N, 6N) sparse
    loads, prescribed : (6N,) float
        External loads; prescribed values (0 on free DOFs).
    rows : (n,) int
        Global DOF numbers of the rows of the solved system.
    """
    if not np.any(prescribed):  # nothing prescribed: K u_c = 0 (skips a product with K)
        return np.array(loads[rows], dtype=float)
    return np.asarray(loads[rows] - (K @ prescribed)[rows])


def expand(x: FloatArray, rows: IntArray, prescribed: FloatArray) -> FloatArray:
    """The full DOF vector (6N,): ``x`` on ``rows``, the prescribed values elsewhere."""
    q = prescribed.copy()
    q[rows] = x
    return q


def identity_rows(
    data: FloatArray,
    indptr: IntArray,
    indices: IntArray,
    diag: IntArray,
    keep: NDArray[np.bool_],
    *,
    overwrite: bool = False,
) -> FloatArray:
    """Block rows with the DOFs not in ``keep`` turned into scaled identity rows.

    Only the blocks in a row or column of a block with a constrained DOF
    change, so only those are touched: no temporary of the size of ``data``.

    Parameters
    ----------
    data : (nnzb, b, b) float
        Blocks of a block CSR matrix (not modified unless ``overwrite``).
    indptr, indices : block CSR structure, k block rows
    diag : (k,) int
        Position in ``data`` of each row's diagonal block.
    keep : (k, b) bool
        False on constrained DOFs.
    overwrite : bool
        Change ``data`` in place and return it (else a copy is changed).

    Returns
    -------
    (nnzb, b, b) float
        Constrained rows and columns zeroed, their diagonal :func:`kind_mean` of
        the free DOFs' diagonal.
    """
    k = len(indptr) - 1
    out = data if overwrite else data.copy()
    partial: NDArray[np.bool_] = ~np.asarray(keep.all(axis=1))
    if partial.any():
        rows = np.repeat(np.arange(k, dtype=indices.dtype), np.diff(indptr))
        hit = np.flatnonzero(partial[rows] | partial[indices])
        w = keep.astype(float)
        out[hit] *= w[rows[hit]][:, :, None] * w[indices[hit]][:, None, :]
        del rows
    # The diagonals of the diagonal blocks, (k, b), gathered without a (k, b, b) copy.
    b = out.shape[1]
    dg = out.reshape(len(out), b * b)[diag[:, None], np.arange(0, b * b, b + 1)]
    sums = np.where(keep, dg, 0.0).sum(axis=0)
    scale6 = kind_mean(sums, keep.sum(axis=0))
    i_blk, i_dof = np.nonzero(~keep)
    out[diag[i_blk], i_dof, i_dof] = scale6[i_dof]
    return out


def kind_mean(sums: FloatArray, counts: NDArray[np.integer]) -> FloatArray:
    """Identity-row scale per DOF kind: the mean free diagonal, 1 where there is none.

    Parameters
    ----------
    sums : (6,) float
        Sum of the diagonal entries of the free DOFs of each kind.
    counts : (6,) int
        Number of free DOFs of each kind.
    """
    diag = np.where(counts > 0, sums / np.maximum(counts, 1), 1.0)
    return np.where(diag > 0, diag, 1.0)


def kind_sums(d: FloatArray, kinds: IntArray) -> tuple[FloatArray, NDArray[np.integer]]:
    """Per-kind sums and counts of the diagonal ``d`` (n,) whose DOF kinds are ``kinds``."""
    sums = np.array([d[kinds == k].sum() for k in range(6)])
    counts = np.array([int(np.sum(kinds == k)) for k in range(6)])
    return sums, counts


def embed(A: Any, free: IntArray, n_full: int, diag: FloatArray) -> Any:
    """A (on the DOFs ``free``) inside an ``n_full`` square matrix, ``diag[dof % 6]`` elsewhere.

    Returns a sorted scalar CSR matrix.
    """
    import scipy.sparse as sp

    coo = sp.coo_matrix(A)
    fixed = np.setdiff1d(np.arange(n_full), free)
    rows = np.concatenate([free[coo.row], fixed])
    cols = np.concatenate([free[coo.col], fixed])
    vals = np.concatenate([coo.data, diag[fixed % 6]])
    M = sp.csr_matrix((vals, (rows, cols)), shape=(n_full, n_full))
    M.sort_indices()
    return M


def apply_to_rows(
    indptr: IntArray,
    indices: IntArray,
    values: FloatArray,
    lo: int,
    constrained: NDArray[np.bool_],
    prescribed: FloatArray,
    loads: FloatArray,
    diag: FloatArray,
) -> FloatArray:
    """Keep constrained DOFs as scaled identity rows/columns of local rows; return the rhs.

    For the block rows a rank owns (PETSc): the same identity rows as
    :func:`identity_rows`, scaled by ``diag`` per DOF kind (:func:`kind_mean`
    over the free DOFs of all ranks),
    and ``K_fc u_c`` moved to the right-hand side.

    Parameters
    ----------
    indptr, indices, values
        Local block rows (modified in place: ``values``, (nnzb, d, d) with
        d = 6 DOFs per block, or 12 with the strains of deformable blocks).
    lo : int
        First owned block (global numbering of the columns).
    constrained : (N, d) bool
    prescribed : (N, d) float
        Prescribed values (0 where not prescribed).
    loads : (k, d) float
        Loads of the owned blocks.
    diag : (d,) float
        Diagonal given to the constrained DOFs of each kind.

    Returns
    -------
    (k, d) float
        ``F − K_fc u_c`` on free rows and ``diag · u_c`` on constrained rows.
    """
    k = len(indptr) - 1
    nd = values.shape[-1]
    row = np.repeat(np.arange(k), np.diff(indptr))
    row_c = constrained[lo + row]  # (nnzb, d)
    col_c = constrained[indices]
    # K_fc u_c, before the columns are zeroed (the rows are zeroed below anyway).
    uc = np.where(col_c, prescribed[indices], 0.0)
    Ku = np.einsum("kij,kj->ki", values, uc)
    rhs = loads.copy()
    for d in range(nd):
        rhs[:, d] -= np.bincount(row, Ku[:, d], minlength=k)
    values *= (~row_c)[:, :, None] & (~col_c)[:, None, :]
    on_diag = np.flatnonzero(indices == lo + row)
    ii = np.arange(nd)
    dvals = values[on_diag]
    dvals[:, ii, ii] = np.where(row_c[on_diag], diag, dvals[:, ii, ii])
    values[on_diag] = dvals
    own_c = constrained[lo : lo + k]
    rhs[own_c] = (diag[None, :] * prescribed[lo : lo + k])[own_c]
    return rhs
