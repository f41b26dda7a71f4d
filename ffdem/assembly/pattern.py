"""The sparsity pattern of the global stiffness, built once per block system.

Contacts never change, so the block structure of K is fixed: a 6 × 6 block on
the diagonal of every block and one pair of off-diagonal blocks per contact.
:class:`StiffnessPattern` computes that structure once with a slot table
(the slot of each of the four 6 × 6 sub-blocks of every contact); refilling
K for new stiffness values adds the sub-blocks into those slots, chunk by
chunk or in one numba loop (:mod:`ffdem.assembly.lean`). Every K of a
system shares the same index arrays (explicit zeros included), which is what
lets a CHOLMOD symbolic analysis be reused safely (docs/theory.md §12.4).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ..geometry import BlockSystem
from ..geometry.faces import FloatArray, IntArray
from . import lean
from .constraints import identity_rows

#: Reduced patterns kept per system (each holds an nnz-sized index array).
_MAX_REDUCED = 4
#: Blocks moved per step when a reduced K is compacted in place (about 19 MB).
_COMPACT_CHUNK = 1 << 16


def index_dtype(largest: int) -> type[np.signedinteger]:
    """int32 when every index up to ``largest`` fits in it, else int64.

    Index arrays of the size of the matrix (slots, ``take``, CSR indices) are
    half as large in int32; scipy and the numba kernels take either.
    """
    return np.int32 if largest < 2**31 - 1 else np.int64


_CACHE: weakref.WeakKeyDictionary[BlockSystem, StiffnessPattern] = weakref.WeakKeyDictionary()


def _is_prefix(take: np.ndarray) -> bool:
    """Whether the ascending positions ``take`` are ``0, 1, …, len(take) − 1``."""
    return len(take) == 0 or int(take[-1]) == len(take) - 1


def _bsr_with_structure(
    data: np.ndarray, indices: np.ndarray, indptr: np.ndarray, n: int
) -> sp.bsr_matrix:
    """An n × n BSR matrix on ``data`` (nnzb, b, b) that shares the given index arrays.

    scipy's constructor copies (and may recast) the indices; every K of a
    pattern shares one pair instead, and ``data`` is not copied either. The
    block size b is the data's (6 for rigid blocks, 12 for constant-strain ones).
    """
    b = data.shape[1] if data.ndim == 3 else 6
    K = sp.bsr_matrix((n, n), blocksize=(b, b))
    K.data, K.indices, K.indptr = data, indices, indptr
    return K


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
    """Block pattern of K restricted to the blocks that have a free DOF.

    The block size b is that of the free mask it was built from (6 DOFs a
    block for rigid blocks, more for other kinds, :mod:`ffdem.kinds`); the
    block graph is the system's either way.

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
    keep : (k, b) bool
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
    def block_size(self) -> int:
        """DOFs per block row, b."""
        return int(self.keep.shape[1])

    @property
    def dofs(self) -> IntArray:
        """Global DOF numbers of the rows, (b k,)."""
        b = self.block_size
        return (b * self.blocks[:, None] + np.arange(b)).ravel()

    def graph(self) -> sp.csr_matrix:
        """The block graph (k, k) of the active blocks: ones where K has a block."""
        k = len(self.blocks)
        ones = np.ones(len(self.indices))
        return sp.csr_matrix((ones, self.indices, self.indptr), shape=(k, k))

    def matrix(self, K_bsr: sp.bsr_matrix, *, overwrite: bool = False) -> sp.bsr_matrix:
        """The reduced block matrix, from the full BSR K of the same system.

        Parameters
        ----------
        K_bsr : scipy.sparse.bsr_matrix, (6N, 6N)
            A K of this system's pattern.
        overwrite : bool
            Build the result in K_bsr's own data instead of a copy: the kept
            blocks are moved to its front (``take`` ascends, so a forward
            copy in chunks never overwrites a block still to be read) and the
            result views that storage. K_bsr is garbage afterwards; this
            keeps one matrix alive instead of two (the full K is no longer
            needed once the right-hand side ``F − K_fc u_c`` is formed).

        Returns
        -------
        scipy.sparse.bsr_matrix, (6k, 6k)
            Shares this pattern's index arrays.
        """
        k = len(self.blocks)
        if overwrite:
            data = K_bsr.data
            if not _is_prefix(self.take):
                for i0 in range(0, len(self.take), _COMPACT_CHUNK):
                    i1 = min(len(self.take), i0 + _COMPACT_CHUNK)
                    data[i0:i1] = data[self.take[i0:i1]]  # gathers into a temporary first
            data = data[: len(self.take)]
        else:
            data = K_bsr.data[self.take]
        if not self.keep.all():  # constrained DOFs as identity rows (constraints.py)
            data = identity_rows(
                data, self.indptr, self.indices, self.diag, self.keep, overwrite=True
            )
        return _bsr_with_structure(data, self.indices, self.indptr, self.block_size * k)

    def with_data(self, data: np.ndarray) -> sp.bsr_matrix:
        """The reduced matrix on the blocks ``data`` (len(take), b, b), not copied."""
        return _bsr_with_structure(
            data, self.indices, self.indptr, self.block_size * len(self.blocks)
        )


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
        # key = row · n + col of every block entry (diagonal, then ab, then ba), formed
        # in place so that only it is alive when np.unique sorts (3 fewer (N + 2M) arrays).
        key = np.concatenate([np.arange(n), pairs[:, 0], pairs[:, 1]])
        key *= n
        key[:n] += np.arange(n)
        key[n : n + m] += pairs[:, 1]
        key[n + m :] += pairs[:, 0]
        uniq, inv = np.unique(key, return_inverse=True)
        del key
        self.n_blocks = n
        self.nnzb = len(uniq)
        itype = index_dtype(max(n, self.nnzb))
        self.indices = (uniq % n).astype(itype)
        self.indptr = np.zeros(n + 1, dtype=itype)
        np.cumsum(np.bincount(uniq // n, minlength=n), out=self.indptr[1:])
        del uniq
        # Slots of the sub-blocks aa, ab, ba, bb of every contact, (M, 4): values are
        # added straight into the BSR data, never through a 144-triplet COO per contact.
        self.slots = np.empty((m, 4), dtype=itype)
        self.slots[:, 0] = inv[pairs[:, 0]]
        self.slots[:, 1] = inv[n : n + m]
        self.slots[:, 2] = inv[n + m :]
        self.slots[:, 3] = inv[pairs[:, 1]]
        self.slots.setflags(write=False)
        del inv
        #: True when no two contacts share a block pair, so each off-diagonal slot
        #: receives exactly one contact (checked once here).
        self.offdiag_unique = self.nnzb == n + 2 * m
        self.n_contacts = m
        # Contacts of every block as 2 c + side, grouped by block: the numba kernel
        # builds K row by row from them (lean.add_elastic_numba).
        ends = pairs.T.ravel()  # [a of every contact, then b of every contact]
        by_block = np.argsort(ends, kind="stable")
        etype = index_dtype(2 * m)
        self.incidence = (
            np.concatenate([[0], np.cumsum(np.bincount(ends, minlength=n))]).astype(etype),
            (2 * (by_block % max(m, 1)) + by_block // max(m, 1)).astype(etype),
        )
        self._reduced: dict[bytes, ReducedPattern] = {}
        self._reduced_blocks: dict[bytes, BlockReducedPattern] = {}
        #: Scalar CSR structure (indptr, indices) of K by block size (6 for rigid blocks).
        self._csr_structure: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def _bsr(self, data: FloatArray) -> sp.bsr_matrix:
        """BSR matrix on ``data`` that shares (does not copy) the pattern's index arrays."""
        return _bsr_with_structure(data, self.indices, self.indptr, 6 * self.n_blocks)

    def _check(self, system: BlockSystem) -> None:
        if system.n_blocks != self.n_blocks or system.contacts.n_contacts != self.n_contacts:
            raise ValueError("this StiffnessPattern belongs to another block system")

    def fill(self, K_contacts: FloatArray, *, use_numba: bool | None = None) -> sp.bsr_matrix:
        """Global K (6N × 6N, BSR with 6 × 6 blocks) from contact matrices (M, 12, 12).

        Parameters
        ----------
        K_contacts : (M, 12, 12) float
            Rows and columns ``(u_a, θ_a, u_b, θ_b)`` of every contact; need not be symmetric.
        use_numba : bool, optional
            Back end (see :mod:`ffdem.assembly.lean`); default numba when available.
        """
        if K_contacts.shape != (self.n_contacts, 12, 12):
            raise ValueError(
                f"K_contacts must be ({self.n_contacts}, 12, 12), got {K_contacts.shape}"
            )
        data = np.zeros((self.nnzb, 6, 6))
        if lean.resolve_backend(use_numba):
            lean.add_contact_matrices_numba(data, self.slots, K_contacts)
        else:
            lean.add_contact_matrices_numpy(data, self.slots, K_contacts)
        return self._bsr(data)

    def assemble_elastic(
        self,
        system: BlockSystem,
        D: FloatArray,
        override: tuple[IntArray, FloatArray] | None = None,
        *,
        use_numba: bool | None = None,
        out: sp.bsr_matrix | None = None,
    ) -> sp.bsr_matrix:
        """Global K for face-constant spring matrices, without any (M, 12, 12) array.

        The four 6 × 6 sub-blocks of every contact are computed from the face
        area, centroid and second moments and added straight into the BSR
        data, in chunks (numpy) or in one fused loop (numba); see
        :mod:`ffdem.assembly.lean`. The result equals
        ``fill(contact_stiffness(system, D))`` to rounding.

        Parameters
        ----------
        system : BlockSystem
            The system this pattern was built for.
        D : (M, 3, 3) float, Pa/m
            Symmetric spring matrix of every contact (:func:`~ffdem.assembly.face_frame_D`).
        override : (idx, K_idx), optional
            Contacts ``idx`` (k,) whose 12 × 12 matrices ``K_idx`` (k, 12, 12) replace
            the elastic ones, e.g. point-integrated tangents of slipping or open
            contacts (:func:`~ffdem.assembly.contact_stiffness_points`); ``idx`` unique.
        use_numba : bool, optional
            Back end; default numba when installed and ``FFDEM_NO_NUMBA`` is unset.
        out : scipy.sparse.bsr_matrix, optional
            A K of this pattern whose values are overwritten in place and returned,
            e.g. the previous Newton tangent once it is no longer needed. This
            skips allocating (and the OS zeroing) a new matrix, which on a VM can
            cost more than the assembly itself (measured: 4.6 CPU s to first-touch
            the 2 GB of a 10⁶-block K). Do not pass a matrix a solver still uses.

        Returns
        -------
        scipy.sparse.bsr_matrix, shape (6N, 6N), blocksize (6, 6)
            Same index arrays as every other K of this pattern (explicit zeros kept).
        """
        self._check(system)
        if D.shape != (self.n_contacts, 3, 3):
            raise ValueError(f"D must be ({self.n_contacts}, 3, 3), got {D.shape}")
        fast = lean.resolve_backend(use_numba)
        skip = None
        if override is not None:
            idx = np.asarray(override[0], dtype=np.int64)
            K_idx = np.asarray(override[1], dtype=np.float64)
            if K_idx.shape != (len(idx), 12, 12):
                raise ValueError(f"override matrices must be ({len(idx)}, 12, 12)")
            skip = np.zeros(self.n_contacts, dtype=bool)
            skip[idx] = True
            if int(skip.sum()) != len(idx):
                raise ValueError("override contact indices must be unique")
        if out is None:
            data = np.zeros((self.nnzb, 6, 6))
        else:
            if out.indices is not self.indices or out.data.shape != (self.nnzb, 6, 6):
                raise ValueError("out must be a K of this pattern (from fill or assemble_elastic)")
            data = out.data
            data.fill(0.0)
        if fast:
            lean.add_elastic_numba(data, self.slots, self.incidence, system, D, skip)
        else:
            lean.add_elastic_numpy(data, self.slots, self.offdiag_unique, system, D, skip)
        if override is not None:
            if fast:
                lean.add_contact_matrices_numba(data, self.slots, K_idx, idx)
            else:
                lean.add_contact_matrices_numpy(data, self.slots, K_idx, idx)
        return self._bsr(data) if out is None else out

    def to_csr(self, K: sp.bsr_matrix) -> sp.csr_matrix:
        """Scalar CSR of a K from :meth:`fill`, keeping every stored entry.

        All results share one pair of index arrays, so a factorisation's
        analysis can be reused across refills.
        """
        csr = K.tocsr()
        b = K.blocksize[0]
        if b not in self._csr_structure:
            self._csr_structure[b] = (csr.indptr, csr.indices)
        indptr, indices = self._csr_structure[b]
        if csr.indices.shape != indices.shape:
            raise RuntimeError("BSR to CSR conversion dropped entries; the pattern would change")
        return csr_with_structure(csr.data, indices, indptr, csr.shape[0])

    def reduced_blocks(self, free_mask: NDArray[np.bool_]) -> BlockReducedPattern:
        """Block pattern of the blocks with a free DOF in ``free_mask`` (b N,) (cached).

        The block size b is ``len(free_mask) / N``: 6 for rigid blocks.
        """
        key = np.packbits(free_mask).tobytes() + bytes([len(free_mask) // max(self.n_blocks, 1)])
        hit = self._reduced_blocks.pop(key, None)
        if hit is None:
            hit = _reduced_blocks(self, free_mask)
        self._reduced_blocks[key] = hit
        while len(self._reduced_blocks) > _MAX_REDUCED:
            self._reduced_blocks.pop(next(iter(self._reduced_blocks)))
        return hit

    def reduced(self, free_mask: NDArray[np.bool_]) -> ReducedPattern:
        """Pattern of K restricted to the DOFs where ``free_mask`` (b N,) is True (cached).

        The block size b is ``len(free_mask) / N``: 6 for rigid blocks.
        """
        b = len(free_mask) // max(self.n_blocks, 1)
        key = np.packbits(free_mask).tobytes() + bytes([b])
        hit = self._reduced.pop(key, None)
        if hit is not None:
            self._reduced[key] = hit  # most recently used last
            return hit
        nb = b * self.n_blocks
        if b not in self._csr_structure:
            dummy = sp.bsr_matrix(
                (np.zeros((self.nnzb, b, b)), self.indices, self.indptr), shape=(nb, nb)
            )
            self.to_csr(dummy)
        indptr, indices = self._csr_structure[b]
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
        itype = index_dtype(len(take))
        red = ReducedPattern(
            free=free,
            take=take.astype(index_dtype(len(keep))),
            indptr=r_indptr.astype(itype),
            indices=r_indices.astype(itype),
        )
        self._reduced[key] = red
        while len(self._reduced) > _MAX_REDUCED:
            self._reduced.pop(next(iter(self._reduced)))
        return red


def _reduced_blocks(pat: StiffnessPattern, free_mask: NDArray[np.bool_]) -> BlockReducedPattern:
    keep = free_mask.reshape(pat.n_blocks, -1)
    active: NDArray[np.bool_] = np.asarray(keep.any(axis=1))
    blocks = np.flatnonzero(active)
    new_id = np.cumsum(active) - 1
    rows = np.repeat(np.arange(pat.n_blocks, dtype=pat.indices.dtype), np.diff(pat.indptr))
    sel = active[rows] & active[pat.indices]
    take = np.flatnonzero(sel)
    r_rows = new_id[rows[take]]
    del rows, sel
    r_cols = new_id[pat.indices[take]]
    indptr = np.zeros(len(blocks) + 1, dtype=np.int64)
    np.cumsum(np.bincount(r_rows, minlength=len(blocks)), out=indptr[1:])
    itype = index_dtype(max(len(take), len(blocks)))
    return BlockReducedPattern(
        blocks=blocks,
        take=take.astype(index_dtype(pat.nnzb)),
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
