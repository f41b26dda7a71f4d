"""The sparsity pattern of the global stiffness, built once per block system.

Contacts never change, so the block structure of K is fixed: a 6 × 6 block on
the diagonal of every block and one pair of off-diagonal blocks per contact.
:class:`StiffnessPattern` computes that structure once and a scatter matrix
that sums the four 6 × 6 blocks of every contact into it; refilling K for
new stiffness values is then one sparse-times-dense product. Every K of a
system shares the same index arrays (explicit zeros included), which is what
lets a CHOLMOD symbolic analysis be reused safely (DESIGN §6).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ..geometry import BlockSystem
from ..geometry.faces import FloatArray, IntArray

#: Reduced patterns kept per system (each holds an nnz-sized index array).
_MAX_REDUCED = 4

_CACHE: weakref.WeakKeyDictionary[BlockSystem, StiffnessPattern] = weakref.WeakKeyDictionary()


def csr_with_structure(
    data: np.ndarray, indices: np.ndarray, indptr: np.ndarray, n: int
) -> sp.csr_matrix:
    """An n × n CSR matrix that shares (does not copy or recast) the given index arrays."""
    A = sp.csr_matrix((n, n))
    A.data, A.indices, A.indptr = data, indices, indptr
    return A


@dataclass(frozen=True, eq=False)
class ReducedPattern:
    """Scalar CSR pattern of K restricted to the free DOFs.

    Attributes
    ----------
    free : (n,) int
        Global DOF numbers of the free DOFs, ascending.
    take : (nnz,) int
        Positions in the full scalar CSR data of the reduced entries.
    indptr, indices : int arrays
        The reduced CSR structure (sorted; shared by every refill).
    """

    free: IntArray
    take: IntArray
    indptr: NDArray[np.int32] | IntArray
    indices: NDArray[np.int32] | IntArray

    def matrix(self, K_csr: sp.csr_matrix) -> sp.csr_matrix:
        """K_ff with the fixed structure, from the full CSR K of the same system."""
        return csr_with_structure(K_csr.data[self.take], self.indices, self.indptr, len(self.free))


@dataclass(frozen=True, eq=False)
class BlockReducedPattern:
    """6 × 6 block pattern of K restricted to the blocks that have a free DOF.

    Block structure is kept (AMG aggregates whole blocks, PETSc's BAIJ needs
    it): a constrained DOF of a partly free block keeps its row and column,
    zeroed, with a unit-scaled diagonal, so it solves to 0 and decouples.
    Fully constrained blocks are left out, so they cost nothing.

    Attributes
    ----------
    blocks : (k,) int
        Block numbers of the active blocks, ascending.
    take : (nnzb,) int
        Positions in the full BSR data of the kept 6 × 6 blocks.
    indptr, indices : int arrays
        The reduced block-CSR structure.
    keep : (k, 6) bool
        Free DOFs of the active blocks.
    diag : (k,) int
        Position of each active block's diagonal block in the reduced data.
    """

    blocks: IntArray
    take: IntArray
    indptr: IntArray
    indices: IntArray
    keep: NDArray[np.bool_]
    diag: IntArray

    @property
    def dofs(self) -> IntArray:
        """Global DOF numbers of the rows, (6k,)."""
        return (6 * self.blocks[:, None] + np.arange(6)).ravel()

    def matrix(self, K_bsr: sp.bsr_matrix) -> sp.bsr_matrix:
        """The reduced block matrix, from the full BSR K of the same system."""
        data = K_bsr.data[self.take]
        k = len(self.blocks)
        if not self.keep.all():
            rows = np.repeat(np.arange(k), np.diff(self.indptr))
            w = self.keep.astype(float)
            data = data * (w[rows][:, :, None] * w[self.indices][:, None, :])
            dd = data[self.diag]
            scale = np.abs(np.einsum("kii->ki", dd)).max(axis=1)
            scale = np.where(scale > 0, scale, 1.0)
            i_blk, i_dof = np.nonzero(~self.keep)
            data[self.diag[i_blk], i_dof, i_dof] = scale[i_blk]
        return sp.bsr_matrix((data, self.indices, self.indptr), shape=(6 * k, 6 * k))


class StiffnessPattern:
    """Block (6 × 6) sparsity pattern of the stiffness of one block system.

    Parameters
    ----------
    system : BlockSystem
    """

    def __init__(self, system: BlockSystem) -> None:
        n = system.n_blocks
        pairs = system.contacts.pairs
        m = len(pairs)
        rows = np.concatenate([np.arange(n), pairs[:, 0], pairs[:, 1]])
        cols = np.concatenate([np.arange(n), pairs[:, 1], pairs[:, 0]])
        key = rows * n + cols
        uniq, inv = np.unique(key, return_inverse=True)
        self.n_blocks = n
        self.indices = (uniq % n).astype(np.int32 if n < 2**31 else np.int64)
        self.indptr = np.zeros(n + 1, dtype=self.indices.dtype)
        np.cumsum(np.bincount(uniq // n, minlength=n), out=self.indptr[1:])
        self.nnzb = len(uniq)
        slot_ab = inv[n : n + m]
        slot_ba = inv[n + m :]
        slot_aa = inv[pairs[:, 0]]
        slot_bb = inv[pairs[:, 1]]
        # Scatter matrix: (nnzb × 4M) of ones; column j is contact block j in the
        # order [aa, ab, ba, bb] of every contact.
        slots = np.concatenate([slot_aa, slot_ab, slot_ba, slot_bb])
        self._scatter = sp.csr_matrix(
            (np.ones(4 * m), (slots, np.arange(4 * m))), shape=(self.nnzb, 4 * m)
        )
        self._reduced: dict[bytes, ReducedPattern] = {}
        self._reduced_blocks: dict[bytes, BlockReducedPattern] = {}
        self._csr_structure: tuple[np.ndarray, np.ndarray] | None = None

    def fill(self, K_contacts: FloatArray) -> sp.bsr_matrix:
        """Global K (6N × 6N, BSR with 6 × 6 blocks) from contact matrices (M, 12, 12)."""
        m = K_contacts.shape[0]
        blocks = np.concatenate(
            [
                K_contacts[:, :6, :6],
                K_contacts[:, :6, 6:],
                K_contacts[:, 6:, :6],
                K_contacts[:, 6:, 6:],
            ]
        ).reshape(4 * m, 36)
        data = np.asarray(self._scatter @ blocks).reshape(self.nnzb, 6, 6)
        n6 = 6 * self.n_blocks
        return sp.bsr_matrix((data, self.indices, self.indptr), shape=(n6, n6))

    def to_csr(self, K: sp.bsr_matrix) -> sp.csr_matrix:
        """Scalar CSR of a K from :meth:`fill`, keeping every stored entry.

        All results share one pair of index arrays, so a factorisation's
        analysis can be reused across refills.
        """
        csr = K.tocsr()
        if self._csr_structure is None:
            self._csr_structure = (csr.indptr, csr.indices)
        indptr, indices = self._csr_structure
        if csr.indices.shape != indices.shape:
            raise RuntimeError("BSR to CSR conversion dropped entries; the pattern would change")
        return csr_with_structure(csr.data, indices, indptr, csr.shape[0])

    def reduced_blocks(self, free_mask: NDArray[np.bool_]) -> BlockReducedPattern:
        """Block pattern of the blocks with a free DOF in ``free_mask`` (6N,) (cached)."""
        key = np.packbits(free_mask).tobytes()
        hit = self._reduced_blocks.pop(key, None)
        if hit is None:
            hit = _reduced_blocks(self, free_mask)
        self._reduced_blocks[key] = hit
        while len(self._reduced_blocks) > _MAX_REDUCED:
            self._reduced_blocks.pop(next(iter(self._reduced_blocks)))
        return hit

    def reduced(self, free_mask: NDArray[np.bool_]) -> ReducedPattern:
        """Pattern of K restricted to the DOFs where ``free_mask`` (6N,) is True (cached)."""
        key = np.packbits(free_mask).tobytes()
        hit = self._reduced.pop(key, None)
        if hit is not None:
            self._reduced[key] = hit  # most recently used last
            return hit
        n6 = 6 * self.n_blocks
        if self._csr_structure is None:
            dummy = sp.bsr_matrix(
                (np.zeros((self.nnzb, 6, 6)), self.indices, self.indptr), shape=(n6, n6)
            )
            self.to_csr(dummy)
        assert self._csr_structure is not None
        indptr, indices = self._csr_structure
        keep = np.repeat(free_mask, np.diff(indptr))
        keep &= free_mask[indices]
        take = np.flatnonzero(keep)
        new_id = np.cumsum(free_mask) - 1
        free = np.flatnonzero(free_mask)
        # Entries kept per row from a running count sampled at the row starts.
        kept_before = np.zeros(len(keep) + 1, dtype=np.int64)
        np.cumsum(keep, out=kept_before[1:])
        r_indptr = kept_before[indptr[np.r_[free, free[-1] + 1]]] if len(free) else np.zeros(1)
        r_indptr = r_indptr - r_indptr[0]
        r_indices = new_id[indices[take]]
        itype = np.int32 if len(take) < 2**31 else np.int64
        red = ReducedPattern(
            free=free,
            take=take,
            indptr=r_indptr.astype(itype),
            indices=r_indices.astype(itype),
        )
        self._reduced[key] = red
        while len(self._reduced) > _MAX_REDUCED:
            self._reduced.pop(next(iter(self._reduced)))
        return red


def _reduced_blocks(pat: StiffnessPattern, free_mask: NDArray[np.bool_]) -> BlockReducedPattern:
    keep = free_mask.reshape(-1, 6)
    active: NDArray[np.bool_] = np.asarray(keep.any(axis=1))
    blocks = np.flatnonzero(active)
    new_id = np.cumsum(active) - 1
    rows = np.repeat(np.arange(pat.n_blocks), np.diff(pat.indptr))
    sel = active[rows] & active[pat.indices]
    take = np.flatnonzero(sel)
    r_rows = new_id[rows[take]]
    r_cols = new_id[pat.indices[take]]
    indptr = np.zeros(len(blocks) + 1, dtype=np.int64)
    np.cumsum(np.bincount(r_rows, minlength=len(blocks)), out=indptr[1:])
    itype = np.int32 if len(take) < 2**31 else np.int64
    return BlockReducedPattern(
        blocks=blocks,
        take=take,
        indptr=indptr.astype(itype),
        indices=r_cols.astype(itype),
        keep=keep[blocks].copy(),
        diag=np.flatnonzero(r_rows == r_cols),
    )


def stiffness_pattern(system: BlockSystem) -> StiffnessPattern:
    """The (cached) :class:`StiffnessPattern` of ``system``."""
    pat = _CACHE.get(system)
    if pat is None:
        pat = StiffnessPattern(system)
        _CACHE[system] = pat
    return pat
