"""A rank's own block rows of the stiffness, assembled without communication.

Each rank evaluates only the contacts that touch the blocks it owns (in the
numbering of a :class:`~ffdem.parallel.partition.Layout`) and builds its
block rows of K as 6 × 6 blocks (block CSR), ready for a distributed PETSc
BAIJ matrix (:mod:`ffdem.analyses.petsc.replicated`). :func:`block_rows` does the
same for a rank's piece of a distributed model (its own blocks plus one halo
layer; :mod:`ffdem.analyses.petsc.distributed`). It takes one of two routes:
:func:`touching_block_rows` forms every touching contact's 12 × 12 matrix and
sorts all of their sub-blocks (about 4–5 times the memory of the rows it
returns; the gold reference), :func:`lean_block_rows` assembles the whole
system with the lean serial assembly (:mod:`ffdem.assembly.lean`) and keeps
the rows, the smaller route where the rows are most of the system.
``tests/parallel/test_parallel_rows.py`` and ``tests/parallel/test_distributed.py``
check them against the serial K without MPI.
"""

from __future__ import annotations

import numpy as np

from ..assembly import contact_stiffness
from ..assembly.pattern import StiffnessPattern, index_dtype
from ..geometry import BlockSystem
from ..geometry.faces import FloatArray, IntArray
from ..kinds import DofLayout
from .partition import Layout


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
    return block_rows(system, D, layout.new_of_old, lo, hi, system.n_blocks)


def block_rows(
    system: BlockSystem, D: FloatArray, numbers: IntArray, lo: int, hi: int, n_cols: int
) -> tuple[IntArray, IntArray, FloatArray]:
    """Block rows ``lo .. hi - 1`` of K, in the numbering ``numbers``, as block CSR.

    Where the rows are at least half of ``system``'s blocks (a rank's piece of
    a distributed model, or a whole model on one or two ranks), the lean
    assembly of the whole system is the smaller route
    (:func:`lean_block_rows`, about 2 × the rows' bytes at its peak);
    otherwise only the contacts touching the rows are evaluated
    (:func:`touching_block_rows`, the gold reference, about 4–5 × the rows'
    bytes). Both give the same structure and the same values to rounding;
    the parameters and returns are :func:`touching_block_rows`'.
    """
    if 2 * (hi - lo) >= system.n_blocks:
        return lean_block_rows(system, D, numbers, lo, hi)
    return touching_block_rows(system, D, numbers, lo, hi, n_cols)


def touching_block_rows(
    system: BlockSystem, D: FloatArray, numbers: IntArray, lo: int, hi: int, n_cols: int
) -> tuple[IntArray, IntArray, FloatArray]:
    """Block rows ``lo .. hi - 1`` of K from the 12 × 12 matrices of the touching contacts.

    ``system`` may be the whole model (``numbers`` a permutation, as for
    :func:`local_block_rows`) or a rank's piece of a distributed model
    (:class:`~ffdem.parallel.distributed.DistributedBlockSystem`: ``numbers``
    its ``global_ids``). Every block numbered ``lo .. hi - 1`` must be in
    ``system`` with all its contacts, which one halo layer ensures.

    Parameters
    ----------
    system : BlockSystem
    D : (M, 3, 3) float, Pa/m
        Spring matrices of the contacts of ``system``.
    numbers : (n,) int
        Global number of each block of ``system``.
    lo, hi : int
        The rows to build (global numbers).
    n_cols : int
        Global number of blocks (an upper bound of ``numbers``).
    """
    n = max(int(n_cols), system.n_blocks)
    new = numbers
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


def lean_block_rows(
    system: BlockSystem, D: FloatArray, numbers: IntArray, lo: int, hi: int
) -> tuple[IntArray, IntArray, FloatArray]:
    """The rows of :func:`block_rows` from the lean assembly of the whole piece.

    The piece's K (owned and halo rows) is assembled into its fixed BSR
    pattern with no per-contact temporaries (peak about the matrix itself);
    the owned rows are then gathered once, with their columns renumbered and
    sorted by global number. The halo rows are computed and dropped: a halo
    layer is a few per cent of a piece. The values equal :func:`block_rows`'
    to rounding (the sums run in another order).

    Parameters
    ----------
    system, D, numbers, lo, hi
        As :func:`block_rows`; the blocks numbered ``lo .. hi - 1`` must all be
        in ``system`` with all their contacts.

    Returns
    -------
    indptr : (hi − lo + 1,) int
    indices : (nnzb,) int
        Global block columns, ascending within each row.
    values : (nnzb, 6, 6) float
    """
    pattern = StiffnessPattern(system)  # not cached: freed with the piece's K
    K = pattern.assemble_elastic(system, D)
    numbers = np.asarray(numbers)
    own = np.flatnonzero((numbers >= lo) & (numbers < hi))
    own = own[np.argsort(numbers[own], kind="stable")]
    if len(own) != hi - lo or not np.array_equal(numbers[own], np.arange(lo, hi)):
        raise ValueError(f"the piece does not hold every block numbered {lo} .. {hi - 1}")
    counts = np.diff(pattern.indptr)[own].astype(np.int64)
    indptr = np.zeros(hi - lo + 1, dtype=np.int64)
    np.cumsum(counts, out=indptr[1:])
    itype = index_dtype(max(int(indptr[-1]), pattern.nnzb))
    # Positions in K.data of the owned rows' blocks, row after row.
    pos = np.repeat(pattern.indptr[own].astype(np.int64) - indptr[:-1], counts)
    pos += np.arange(indptr[-1])
    cols = numbers[pattern.indices[pos]].astype(np.int64)
    # Columns ascending by global number within each row (PETSc's CSR input).
    order = np.argsort(
        np.repeat(np.arange(hi - lo, dtype=np.int64), counts) * (cols.max(initial=0) + 1) + cols,
        kind="stable",
    )
    pos, cols = pos[order].astype(itype), cols[order]
    del order
    values = K.data[pos]
    return indptr, cols, values


def layout_block_rows(
    system: BlockSystem,
    D: FloatArray,
    layout: DofLayout,
    numbers: IntArray,
    lo: int,
    hi: int,
    n_cols: int | None = None,
) -> tuple[IntArray, IntArray, FloatArray]:
    """Block rows ``lo .. hi - 1`` of the stiffness on a DOF layout, in the numbering ``numbers``.

    As :func:`block_rows` does for rigid blocks (6 DOFs), for the block size
    nd of ``layout`` (:mod:`ffdem.kinds`; 12 for constant-strain blocks),
    the blocks' own stiffness on the diagonal: ``system`` is the
    whole model (``numbers`` a permutation) or a rank's piece of a distributed
    model (``numbers`` its ``global_ids``; one halo layer gives every owned
    block all its contacts).

    Parameters
    ----------
    system : BlockSystem
    D : (M, 3, 3) float, Pa/m
        Spring matrices of all contacts of ``system``.
    layout : DofLayout
        The DOF layout of the blocks of ``system``.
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
    values : (nnzb, nd, nd) float
        The same blocks as :meth:`DofLayout.assemble` renumbered.
    """
    n = max(system.n_blocks, system.n_blocks if n_cols is None else int(n_cols))
    pairs = system.contacts.pairs
    na, nb = numbers[pairs[:, 0]], numbers[pairs[:, 1]]
    own_a = (na >= lo) & (na < hi)
    own_b = (nb >= lo) & (nb < hi)
    touch = np.flatnonzero(own_a | own_b)
    Kc = layout.contact_matrices(system, D, touch)
    nd = layout.n_dofs  # DOFs per block row
    sa, sb = own_a[touch], own_b[touch]
    a, b = na[touch], nb[touch]
    diag = np.arange(lo, hi)
    mine = np.flatnonzero((numbers >= lo) & (numbers < hi))
    local = np.empty(hi - lo, dtype=np.int64)  # the block of system numbered lo + i
    local[numbers[mine] - lo] = mine
    own_C = layout.block_stiffness(system)[local]
    p, q = slice(0, nd), slice(nd, 2 * nd)
    rows = np.concatenate([diag, a[sa], a[sa], b[sb], b[sb]])
    cols = np.concatenate([diag, a[sa], b[sa], a[sb], b[sb]])
    vals = np.concatenate(
        [own_C, Kc[sa][:, p, p], Kc[sa][:, p, q], Kc[sb][:, q, p], Kc[sb][:, q, q]]
    ).reshape(-1, nd * nd)
    key = (rows - lo).astype(np.int64) * n + cols
    srt = np.argsort(key, kind="stable")
    key = key[srt]
    start = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    summed = np.add.reduceat(vals[srt], start, axis=0).reshape(-1, nd, nd)
    uniq = key[start]
    indptr = np.zeros(hi - lo + 1, dtype=np.int64)
    np.cumsum(np.bincount(uniq // n, minlength=hi - lo), out=indptr[1:])
    return indptr, uniq % n, summed
