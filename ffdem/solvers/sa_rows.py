"""A rank's block rows of a distributed 6 × 6 block matrix, their halo exchanges and products.

The data layer of ffdem's distributed smoothed aggregation
(:mod:`ffdem.solvers.sa_levels`, :mod:`ffdem.solvers.petsc_mg`): a rank holds
only its owned block rows, with global block columns (:class:`Rows`); the
rows of other ranks' blocks that a product needs (the halo) come from their
owners in one exchange (:func:`fetch_rows`, :func:`fetch_values`); the
products run on the rows renumbered locally, owned columns first
(:class:`LocalMatrix`), by ffdem's serial block kernels; and coarse rows that
a rank formed for its neighbours' aggregates are summed at their owners
(:func:`distribute`).

The collective functions take an mpi4py communicator, or anything with its
``Get_rank``, ``Get_size``, ``alltoall``, ``allgather`` and ``allreduce``
(the tests use one of one rank); nothing here imports MPI or PETSc.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..geometry.faces import FloatArray, IntArray
from .amg_setup import _kernels


@dataclass
class Rows:
    """A rank's block rows of a distributed matrix with 6 × 6 blocks.

    Attributes
    ----------
    indptr : (k + 1,) int
        Block-row pointers of the k owned rows.
    cols : (nnzb,) int
        Global block column of each block.
    values : (nnzb, 6, 6) float
    offsets : (P + 1,) int
        Rank r owns block rows ``offsets[r] .. offsets[r + 1] - 1``.
    n_cols : int
        Global number of block columns.
    """

    indptr: IntArray
    cols: IntArray
    values: FloatArray
    offsets: IntArray
    n_cols: int

    def n_rows(self) -> int:
        return len(self.indptr) - 1


# ------------------------------------------------------------------ exchange
def _owners(offsets: IntArray, gids: IntArray) -> IntArray:
    return np.searchsorted(offsets, gids, side="right") - 1


def _ask(mpi: Any, offsets: IntArray, want: IntArray) -> list:
    """Ask each owner for the numbers ``want`` (sorted) it owns; what each rank asks of us."""
    owner = _owners(offsets, want)
    bounds = np.searchsorted(owner, np.arange(mpi.Get_size() + 1))
    asked = mpi.alltoall([want[bounds[r] : bounds[r + 1]] for r in range(mpi.Get_size())])
    return [np.asarray(ids, dtype=np.int64) for ids in asked]


def fetch_rows(
    mpi: Any, rows: Rows, lo: int, want: IntArray
) -> tuple[IntArray, IntArray, FloatArray]:
    """The block rows ``want`` (sorted global numbers) of a distributed matrix, from their owners.

    Collective: every rank serves the requests of the others from its own
    ``rows`` (the owned rows of the same matrix, first one ``lo``).

    Returns
    -------
    indptr : (len(want) + 1,) int
    cols : (nnzb,) int
        Global block columns.
    values : (nnzb, a, b) float
    """
    replies = []
    for ids in _ask(mpi, rows.offsets, want):
        loc = ids - lo
        start, count = rows.indptr[loc], np.diff(rows.indptr)[loc]
        take = np.repeat(start - np.r_[0, np.cumsum(count)[:-1]], count) + np.arange(count.sum())
        replies.append((count, rows.cols[take], rows.values[take]))
    got = mpi.alltoall(replies)
    count = np.concatenate([g[0] for g in got]).astype(np.int64)
    indptr = np.zeros(len(want) + 1, dtype=np.int64)
    np.cumsum(count, out=indptr[1:])
    cols = np.concatenate([g[1] for g in got]).astype(np.int64)
    shape = rows.values.shape[1:]
    values = np.concatenate([np.asarray(g[2]).reshape((-1, *shape)) for g in got])
    return indptr, cols, values


def fetch_values(
    mpi: Any, offsets: IntArray, lo: int, x_own: FloatArray, want: IntArray
) -> FloatArray:
    """Rows ``want`` (sorted global numbers) of a distributed (n, c) array, from their owners."""
    got = mpi.alltoall([x_own[ids - lo] for ids in _ask(mpi, offsets, want)])
    return np.concatenate([np.asarray(g).reshape(-1, x_own.shape[1]) for g in got])


def _allsum(mpi: Any, value: Any) -> Any:
    from mpi4py import MPI

    return mpi.allreduce(value, op=MPI.SUM)


# --------------------------------------------------------------- local forms
@dataclass
class LocalMatrix:
    """Owned rows with the columns renumbered: owned first (0 .. k−1), then the halo.

    ``A`` is a (6k, 6(k + h)) BSR matrix; ``halo`` the (h,) sorted global
    numbers of the halo columns.
    """

    A: sp.bsr_matrix
    halo: IntArray

    @classmethod
    def of(cls, rows: Rows, lo: int) -> LocalMatrix:
        k = rows.n_rows()
        own = (rows.cols >= lo) & (rows.cols < lo + k)
        halo = np.unique(rows.cols[~own])
        local = np.where(own, rows.cols - lo, k + np.searchsorted(halo, rows.cols))
        idx = np.int32 if k + len(halo) < 2**31 - 1 else np.int64
        A = sp.bsr_matrix(
            (rows.values, local.astype(idx), rows.indptr.astype(idx)),
            shape=(6 * k, 6 * (k + len(halo))),
            copy=False,
        )
        return cls(A, halo)

    def owned_weights(self) -> sp.csr_matrix:
        """The contact-stiffness graph (k, k) of the owned rows and columns.

        :func:`~ffdem.solvers.amg_setup.contact_weights` of the owned block,
        read from the rows in place (the halo columns are dropped from the
        small graph, not from a copy of the blocks).
        """
        A = self.A
        k = A.shape[0] // 6
        wp, wj, wx = _kernels().contact_weights(A.indptr, A.indices, A.data)
        W = sp.csr_matrix((wx, wj, wp), shape=(k, A.shape[1] // 6))
        return W[:, :k].tocsr()


def _stack(
    indptr: IntArray, data: FloatArray, own_cols: IntArray, halo_rows: tuple
) -> tuple[sp.bsr_matrix, IntArray]:
    """Owned rows (``indptr``, ``data``, global columns ``own_cols``) over the fetched halo rows.

    Returns the (6(k + h), 6m) BSR matrix with its columns compressed, and
    the (m,) sorted global numbers of those columns.
    """
    hp, hj, hx = halo_rows
    gcols = np.concatenate([own_cols, hj])
    used = np.unique(gcols)
    local = np.searchsorted(used, gcols)
    ptr = np.concatenate([indptr, indptr[-1] + hp[1:]])
    values = np.concatenate([data, hx.reshape((-1, *data.shape[1:]))])
    shape = ((len(ptr) - 1) * data.shape[1], data.shape[2] * len(used))
    return sp.bsr_matrix((values, local, ptr), shape=shape), used


def local_galerkin(A: sp.bsr_matrix, P: sp.bsr_matrix, R: sp.bsr_matrix) -> sp.bsr_matrix:
    """``Rᵀ A P`` on 6 × 6 blocks, by the fused kernel (no stored ``A P`` nor ``Rᵀ``).

    ``A`` (6k, 6n): a rank's rows with its halo columns; ``P`` (6n, 6m): the
    prolongator's rows at A's columns; ``R`` (6k, 6m): its rows at A's rows.
    The scipy product ``R.T @ (A @ P)`` is the reference (``tests/solvers/test_petsc_mg.py``).
    """
    k = _kernels()
    nc = P.shape[1] // 6
    qp, qj = k.bsr_spgemm_pattern(A.indptr, A.indices, P.indptr, P.indices, nc)
    tp, ti = k.transpose_pattern(R.indptr, R.indices, nc)
    cp, cj = k.bsr_spgemm_pattern(tp, ti, qp, qj, nc)
    del qp, qj, tp, ti
    cx = np.zeros((cj.shape[0], 6, 6))
    k.galerkin_values(A.indptr, A.indices, A.data, P.indptr, P.indices, P.data,
                      R.indptr, R.indices, R.data, cp, cj, nc, cx)  # fmt: skip
    return sp.bsr_matrix((cx, cj, cp), shape=(6 * nc, 6 * nc), copy=False)


def distribute(mpi: Any, C: sp.bsr_matrix, gids: IntArray, offsets: IntArray, n_cols: int) -> Rows:
    """Sum the coarse rows ``C`` (rows and columns numbered ``gids``) on the ranks that own them.

    The rows of this rank's own aggregates stay where they are; only the
    rows of the neighbours' aggregates (the boundary's share) travel, and
    they are added to the owner's rows as one small sparse sum.
    """
    size, rank = mpi.Get_size(), mpi.Get_rank()
    owner = _owners(offsets, gids)
    first = np.searchsorted(owner, np.arange(size + 1))  # gids sorted: owners contiguous
    send = []
    for r in range(size):
        a, b = first[r], first[r + 1]
        s, e = C.indptr[a], C.indptr[b]
        rows = np.repeat(gids[a:b], np.diff(C.indptr[a : b + 1]))
        send.append((rows, gids[C.indices[s:e]], C.data[s:e]) if r != rank else None)
    got = [g for g in mpi.alltoall(send) if g is not None]
    lo, hi = int(offsets[rank]), int(offsets[rank + 1])
    a, b = first[rank], first[rank + 1]
    if b - a != hi - lo:  # every own aggregate holds a node, so P has its column
        raise RuntimeError("sa_rows.distribute: an aggregate of this rank has no coarse row")
    s, e = C.indptr[a], C.indptr[b]
    shape = (6 * (hi - lo), 6 * n_cols)
    own = sp.bsr_matrix((C.data[s:e], gids[C.indices[s:e]], C.indptr[a : b + 1] - s), shape=shape)
    if got:
        own = own + _summed(got, lo, hi, n_cols)
    indptr, cols = own.indptr.astype(np.int64), own.indices.astype(np.int64)
    return Rows(indptr, cols, own.data, offsets, n_cols)


def _summed(parts: list, lo: int, hi: int, n_cols: int) -> sp.bsr_matrix:
    """The received coarse blocks ``(rows, cols, values)`` summed, as BSR rows ``lo .. hi − 1``."""
    rows = np.concatenate([np.asarray(g[0], dtype=np.int64) for g in parts]) - lo
    order = np.argsort(rows, kind="stable")
    cols = np.concatenate([np.asarray(g[1], dtype=np.int64) for g in parts])[order]
    values = np.concatenate([np.asarray(g[2]).reshape(-1, 6, 6) for g in parts])[order]
    indptr = np.zeros(hi - lo + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=hi - lo), out=indptr[1:])
    M = sp.bsr_matrix((values, cols, indptr), shape=(6 * (hi - lo), 6 * n_cols))
    M.sum_duplicates()  # scipy sorts each row and adds the blocks of equal columns
    return M
