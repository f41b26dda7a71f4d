"""A rank's own block rows of the stiffness, assembled without communication.

Each rank evaluates only the contacts that touch the blocks it owns (in the
numbering of a :class:`~ffdem.parallel.partition.Layout`) and builds its
block rows of K as 6 × 6 blocks (block CSR), ready for a distributed PETSc
BAIJ matrix (:mod:`ffdem.analyses.petsc_solve`). :func:`block_rows` does the
same for a rank's piece of a distributed model (its own blocks plus one halo
layer; :mod:`ffdem.analyses.petsc_distributed`). ``tests/test_parallel_rows.py``
and ``tests/test_distributed.py`` check them against the serial K without MPI.
"""

from __future__ import annotations

import numpy as np

from ..assembly import contact_stiffness
from ..geometry import BlockSystem
from ..geometry.faces import FloatArray, IntArray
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
