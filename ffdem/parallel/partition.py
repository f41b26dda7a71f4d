"""Partitioning blocks between MPI ranks, and the renumbering that follows.

Two partitioners are offered:

- ``"ptscotch"``: a graph partition of the contact graph (vertices are blocks,
  edges are contacts) by PT-Scotch through PETSc's ``MatPartitioning``. It
  balances the blocks per rank and minimises the number of cut contacts,
  which is what sets the communication of a matrix-vector product. Debian's
  PETSc 3.18 is built with PT-Scotch (ParMETIS is not packaged), so this is the
  default under ``method="petsc"``.
- ``"rcb"``: recursive coordinate bisection on the block centroids, pure
  NumPy. Each cut halves (or splits proportionally, for part counts that are
  not powers of two) the longest extent of the current box, so parts are
  compact and balanced by count. It needs no graph library and is
  deterministic.

Both return one label per block; :func:`contiguous_layout` then numbers the
blocks rank by rank so that each rank owns a contiguous range of block (and
DOF) numbers, as PETSc's distributed matrices require.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError, SolverError
from ..geometry import BlockSystem
from ..geometry.faces import FloatArray, IntArray

#: Partitioner names accepted by ``solve(method="petsc", partitioner=...)``.
PARTITIONERS = ("auto", "ptscotch", "rcb")


def rcb(points: FloatArray, nparts: int) -> IntArray:
    """Recursive coordinate bisection of points into ``nparts`` parts.

    Parameters
    ----------
    points : (N, 3) float, m
        Block centroids.
    nparts : int
        Number of parts (>= 1).

    Returns
    -------
    (N,) int
        Part of every point, in ``0 .. nparts - 1``; part sizes differ by at
        most one point per cut level.
    """
    if nparts < 1:
        raise InputError(f"nparts must be at least 1, got {nparts}")
    labels = np.zeros(len(points), dtype=np.int64)
    # Work list of (point indices, first part, number of parts).
    stack: list[tuple[IntArray, int, int]] = [(np.arange(len(points)), 0, nparts)]
    while stack:
        idx, first, k = stack.pop()
        if k == 1 or len(idx) == 0:
            labels[idx] = first
            continue
        p = points[idx]
        axis = int(np.argmax(p.max(axis=0) - p.min(axis=0)))
        k_left = k // 2
        n_left = (len(idx) * k_left) // k
        # argpartition finds the n_left smallest coordinates in O(n); ties are
        # split arbitrarily, which keeps the counts exact on regular grids.
        part = np.argpartition(p[:, axis], n_left - 1) if n_left > 0 else np.arange(len(idx))
        stack.append((idx[part[:n_left]], first, k_left))
        stack.append((idx[part[n_left:]], first + k_left, k - k_left))
    return labels


@dataclass(frozen=True)
class Layout:
    """Distribution of blocks over ranks, numbered rank by rank.

    Attributes
    ----------
    order : (N,) int
        Original block of each new number (new → old).
    new_of_old : (N,) int
        New number of each original block (old → new).
    offsets : (P + 1,) int
        Rank r owns new block numbers ``offsets[r] .. offsets[r + 1] - 1``.
    partitioner : str
        What produced the labels.
    """

    order: IntArray
    new_of_old: IntArray
    offsets: IntArray
    partitioner: str

    def owned(self, r: int) -> tuple[int, int]:
        """First and one-past-last new block number of rank r."""
        return int(self.offsets[r]), int(self.offsets[r + 1])


def contiguous_layout(labels: IntArray, nparts: int, partitioner: str = "given") -> Layout:
    """Number blocks part by part (original order within a part).

    Parameters
    ----------
    labels : (N,) int
        Part of each block, ``0 .. nparts - 1``.
    nparts : int
    partitioner : str
        Recorded in the layout.
    """
    labels = np.asarray(labels, dtype=np.int64)
    if len(labels) and (labels.min() < 0 or labels.max() >= nparts):
        raise InputError(f"partition labels must lie in 0..{nparts - 1}")
    order = np.argsort(labels, kind="stable")
    new_of_old = np.empty_like(order)
    new_of_old[order] = np.arange(len(order))
    offsets = np.zeros(nparts + 1, dtype=np.int64)
    np.cumsum(np.bincount(labels, minlength=nparts), out=offsets[1:])
    return Layout(order=order, new_of_old=new_of_old, offsets=offsets, partitioner=partitioner)


def ptscotch(pairs: IntArray, n_blocks: int, comm: Any) -> IntArray:
    """Graph partition of the contact graph by PT-Scotch (PETSc ``MatPartitioning``).

    Collective on ``comm`` (a ``petsc4py.PETSc.Comm``): every rank passes the
    same full contact list; rank r hands PT-Scotch the adjacency rows of an
    index range of blocks, and the labels are gathered back to every rank.

    Parameters
    ----------
    pairs : (M, 2) int
        Contact block pairs.
    n_blocks : int
    comm : petsc4py.PETSc.Comm

    Returns
    -------
    (N,) int
        Rank of every block.
    """
    from petsc4py import PETSc

    size, r = comm.getSize(), comm.getRank()
    lo, hi = (n_blocks * r) // size, (n_blocks * (r + 1)) // size
    # Symmetric adjacency rows lo..hi-1, without self loops.
    a = np.concatenate([pairs[:, 0], pairs[:, 1]])
    b = np.concatenate([pairs[:, 1], pairs[:, 0]])
    keep = (a >= lo) & (a < hi) & (a != b)
    a, b = a[keep] - lo, b[keep]
    srt = np.lexsort((b, a))
    a, b = a[srt], b[srt]
    indptr = np.zeros(hi - lo + 1, dtype=PETSc.IntType)
    np.cumsum(np.bincount(a, minlength=hi - lo), out=indptr[1:])
    adj = PETSc.Mat().createAIJ(
        size=((hi - lo, n_blocks), (hi - lo, n_blocks)),
        csr=(indptr, b.astype(PETSc.IntType), np.ones(len(b))),
        comm=comm,
    )
    part = PETSc.MatPartitioning().create(comm=comm)
    part.setAdjacency(adj)
    part.setType(PETSc.MatPartitioning.Type.PARTITIONINGPTSCOTCH)
    iset = PETSc.IS().create(comm=comm)
    part.apply(iset)
    labels = np.asarray(iset.allGather().getIndices(), dtype=np.int64)
    for obj in (iset, part, adj):
        obj.destroy()
    return labels


def make_layout(system: BlockSystem, comm: Any, partitioner: str = "auto") -> Layout:
    """Partition the blocks of ``system`` over the ranks of ``comm`` (collective).

    ``"auto"`` is PT-Scotch on the contact graph when there are several ranks;
    on one rank there is nothing to partition and the original order is kept.
    """
    if partitioner not in PARTITIONERS:
        raise InputError(f"unknown partitioner {partitioner!r}; use one of {PARTITIONERS}")
    size = comm.getSize()
    n = system.n_blocks
    if size == 1:
        return contiguous_layout(np.zeros(n, dtype=np.int64), 1, "none (1 rank)")
    if partitioner in ("auto", "ptscotch"):
        labels = ptscotch(system.contacts.pairs, n, comm)
        name = "ptscotch"
    else:
        labels = rcb(system.centroids, size)
        name = "rcb"
    if np.bincount(labels, minlength=size).min() == 0:
        raise SolverError(
            f"the {name} partition left a rank without blocks ({n} blocks, {size} ranks)"
        )
    return contiguous_layout(labels, size, name)
