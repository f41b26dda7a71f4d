"""Lean assembly: contact stiffness values written straight into the fixed BSR pattern.

The 12 × 12 matrix of a contact is never formed for all contacts at once.
For a spring matrix D constant over the face (symmetric, Pa/m), write
``G = A D``, ``d_x = c − x_x`` (face centroid minus the centroid of block
x ∈ {a, b}), ``S_x = [d_x]×`` and ``H = Σ_mn J_mn [e_m]×ᵀ D [e_n]×`` with the
central second moments J of the face. The contact's four 6 × 6 sub-blocks are
(docs/theory.md §1 and §3)::

    K_xy = s_x s_y [[G, −G S_y], [S_x G, H − S_x G S_y]],    s_a = −1, s_b = +1

and, because D and J are symmetric,
``H = (tr D tr J − tr DJ) I − tr D J − tr J D + DJ + (DJ)ᵀ``.

Two interchangeable back ends compute these sub-blocks and add them into the
BSR data of a :class:`~ffdem.assembly.pattern.StiffnessPattern`:

- numpy (always available): contacts in chunks of at most :data:`_CHUNK`, so
  the temporaries stay a small fraction of the matrix;
- numba (optional, ``pip install ffdem[fast]``): one fused loop over the BSR
  rows that builds each row from the contacts of its block (face quadrature
  read in place) and writes it once, with no temporary at all. Set
  ``FFDEM_NO_NUMBA=1`` (or pass ``use_numba=False``) to force the numpy path.

Both give the same matrix to rounding (``tests/assembly/test_assembly.py``).
"""

from __future__ import annotations

import numpy as np

from ..geometry import BlockSystem
from ..geometry.faces import FloatArray, IntArray

# The back-end choice lives in ._backend, below both this module and .kinematics, so
# that .kinematics need not import this module back. numba_available and
# resolve_backend stay importable from here (pattern.py, the solvers, the tests).
from ._backend import numba_available as numba_available
from ._backend import numba_kernels
from ._backend import resolve_backend as resolve_backend
from .kinematics import skew

#: Contacts per numpy chunk; the temporaries are about 2 kB per contact.
_CHUNK = 4096


def chunk_size(n_contacts: int) -> int:
    """Contacts per numpy chunk: at most :data:`_CHUNK` and at most 1/16 of the contacts.

    The BSR data holds at least 2 × 288 bytes per contact, and a chunk's
    temporaries about 2 kB per contact, so 1/16 keeps them well under the matrix.
    """
    return max(64, min(_CHUNK, n_contacts // 16))


# ----------------------------------------------------------------------------- numpy path


def face_moments(system: BlockSystem, start: int, stop: int) -> FloatArray:
    """Central second moments ``J = ∫ ρ ρᵀ dA`` of contacts ``start:stop``, (m, 3, 3), m⁴."""
    c = system.contacts
    q0, q1 = int(c.qp_offsets[start]), int(c.qp_offsets[stop])
    loc = system.local  # model-local lever arms
    rho = loc.contact_qp[q0:q1] - loc.contact_centroids[c.qp_face[q0:q1]]
    counts = np.diff(c.qp_offsets[start : stop + 1])
    m = stop - start
    if m and np.all(counts == counts[0]):
        # Same number of points on every face (grids): one batched product.
        k = int(counts[0])
        r = rho.reshape(m, k, 3)
        wr = r * c.qp_weights[q0:q1].reshape(m, k, 1)
        return np.matmul(wr.transpose(0, 2, 1), r)
    prod = c.qp_weights[q0:q1, None, None] * rho[:, :, None] * rho[:, None, :]
    return np.add.reduceat(prod, c.qp_offsets[start:stop] - q0, axis=0)


#: ``[e_i]× = Σ ε_(a_i b_i i) ...``: the two index pairs (a_i, b_i), (b_i, a_i) with
#: ε_(k m i) = +1 and −1 for each i.
_A = np.array([1, 2, 0])
_B = np.array([2, 0, 1])


def rotation_block(D: FloatArray, J: FloatArray) -> FloatArray:
    """``H = ∫ [ρ]×ᵀ D [ρ]× dA = Σ_mn J_mn [e_m]×ᵀ D [e_n]×``, (m, 3, 3), N·m.

    Each entry is the four products ``D_kl J_mn`` that the Levi-Civita symbols
    leave, so H of a face-frame ``D = k_n n nᵀ + k_s (I − n nᵀ)`` keeps its
    k_s part whatever k_s / k_n: the identity through traces
    (``DJ + JDᵀ − tr D·J − tr J·D + (tr D tr J − tr DJ) I``) subtracts
    k_n-sized terms and lost torsion with k_s < ε k_n (issue: a supported
    column with k_s / k_n = 1e-16 factored as singular).

    Parameters
    ----------
    D : (m, 3, 3) float, Pa/m
    J : (m, 3, 3) float, m⁴
        Central second moments of the faces.
    """
    a, b = _A, _B
    ai, aj, bi, bj = a[:, None], a[None, :], b[:, None], b[None, :]
    return (
        D[:, ai, aj] * J[:, bi, bj]
        - D[:, ai, bj] * J[:, bi, aj]
        - D[:, bi, aj] * J[:, ai, bj]
        + D[:, bi, bj] * J[:, ai, aj]
    )


def elastic_subblocks(
    system: BlockSystem, D: FloatArray, start: int, stop: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Sub-blocks ``K_aa, K_ab, K_bb`` of contacts ``start:stop`` (``K_ba = K_abᵀ``).

    Parameters
    ----------
    D : (M, 3, 3) float, Pa/m
        Symmetric spring matrix of every contact (only ``start:stop`` is read).

    Returns
    -------
    three (m, 6, 6) float arrays
        Rows and columns ``(u, θ)`` of the blocks; N/m, N and N·m.
    """
    c = system.contacts
    sl = slice(start, stop)
    Dc = D[sl]
    J = face_moments(system, start, stop)
    pairs = c.pairs[sl]
    loc = system.local  # model-local lever arms
    fc = loc.contact_centroids[sl]
    G = Dc * c.areas[sl, None, None]
    Sa = skew(fc - loc.centroids[pairs[:, 0]])
    Sb = skew(fc - loc.centroids[pairs[:, 1]])
    GSa = G @ Sa
    GSb = G @ Sb
    H = rotation_block(Dc, J)
    m = stop - start
    Kaa = np.empty((m, 6, 6))
    Kbb = np.empty((m, 6, 6))
    Kab = np.empty((m, 6, 6))
    # S_x G = −(G S_x)ᵀ because G is symmetric and S_x skew.
    Kaa[:, :3, :3] = G
    Kaa[:, :3, 3:] = -GSa
    Kaa[:, 3:, :3] = -GSa.transpose(0, 2, 1)
    Kaa[:, 3:, 3:] = H - Sa @ GSa
    Kbb[:, :3, :3] = G
    Kbb[:, :3, 3:] = -GSb
    Kbb[:, 3:, :3] = -GSb.transpose(0, 2, 1)
    Kbb[:, 3:, 3:] = H - Sb @ GSb
    Kab[:, :3, :3] = -G
    Kab[:, :3, 3:] = GSb
    Kab[:, 3:, :3] = GSa.transpose(0, 2, 1)
    Kab[:, 3:, 3:] = Sa @ GSb - H
    return Kaa, Kab, Kbb


def add_elastic_numpy(
    data: FloatArray,
    slots: IntArray,
    offdiag_unique: bool,
    system: BlockSystem,
    D: FloatArray,
    skip: np.ndarray | None = None,
) -> None:
    """Add the elastic sub-blocks of every contact (but ``skip``) into ``data`` in place.

    Parameters
    ----------
    data : (nnzb, 6, 6) float
        BSR data of the pattern; off-diagonal slots must be zero on entry
        when ``offdiag_unique`` (they are then assigned, not added).
    slots : (M, 4) int
        Slots of the sub-blocks ``aa, ab, ba, bb`` of every contact.
    skip : (M,) bool, optional
        Contacts left out (their values come from elsewhere).
    """
    m_total = len(slots)
    step = chunk_size(m_total)
    for f0 in range(0, m_total, step):
        f1 = min(m_total, f0 + step)
        Kaa, Kab, Kbb = elastic_subblocks(system, D, f0, f1)
        s = slots[f0:f1]
        if skip is not None:
            keep = ~skip[f0:f1]
            if not keep.all():
                s, Kaa, Kab, Kbb = s[keep], Kaa[keep], Kab[keep], Kbb[keep]
        Kba = Kab.transpose(0, 2, 1)
        if offdiag_unique:
            # One contact per block pair: plain assignment, cheaper than add.at.
            # 6 × 6 blocks as single 288-byte items: numpy's fast 1-d fancy assignment.
            rows = _as_items(data)
            rows[s[:, 1]] = _as_items(Kab)
            rows[s[:, 2]] = _as_items(np.ascontiguousarray(Kba))
        else:
            np.add.at(data, s[:, 1], Kab)
            np.add.at(data, s[:, 2], Kba)
        _add_blocks(data, s[:, 0], Kaa)
        _add_blocks(data, s[:, 3], Kbb)


def _as_items(blocks: FloatArray) -> np.ndarray:
    """View of contiguous (k, 6, 6) float blocks as k items of 288 bytes."""
    return blocks.reshape(len(blocks), 36).view(np.dtype((np.void, 288))).reshape(len(blocks))


def _add_blocks(data: FloatArray, slots: IntArray, K: FloatArray) -> None:
    """``data[slots] += K`` for 6 × 6 blocks, correct for repeated slots too."""
    srt = np.sort(slots)
    if len(srt) < 2 or np.all(srt[1:] != srt[:-1]):
        # Gather, add, scatter: about 4x faster than np.add.at when no slot repeats
        # (the usual case within one chunk of contacts).
        rows = _as_items(data)
        acc = rows[slots].view(np.float64).reshape(K.shape)
        acc += K
        rows[slots] = _as_items(acc)
    else:
        np.add.at(data, slots, K)


def add_contact_matrices_numpy(
    data: FloatArray, slots: IntArray, K: FloatArray, idx: IntArray | None = None
) -> None:
    """Add full 12 × 12 contact matrices ``K`` (k, 12, 12) of contacts ``idx`` into ``data``."""
    s_all = slots if idx is None else slots[idx]
    step = chunk_size(len(slots))
    for f0 in range(0, len(K), step):
        f1 = min(len(K), f0 + step)
        s, Kc = s_all[f0:f1], K[f0:f1]
        np.add.at(data, s[:, 0], Kc[:, :6, :6])
        np.add.at(data, s[:, 1], Kc[:, :6, 6:])
        np.add.at(data, s[:, 2], Kc[:, 6:, :6])
        np.add.at(data, s[:, 3], Kc[:, 6:, 6:])


# ----------------------------------------------------------------------------- numba path


def add_elastic_numba(
    data: FloatArray,
    slots: IntArray,
    incidence: tuple[IntArray, IntArray],
    system: BlockSystem,
    D: FloatArray,
    skip: np.ndarray | None = None,
) -> None:
    """The numba twin of :func:`add_elastic_numpy` (adds into ``data`` in place).

    The loop runs over the BSR rows: ``incidence = (ptr, inc)`` lists, for
    block i, ``inc[ptr[i]:ptr[i + 1]] = 2 c + x`` for every contact c in which
    i is side x (0: a, 1: b). Each row's blocks are then written once, front to
    back; a loop over contacts revisits rows far apart and, at 60³ blocks, was
    2-4× slower (memory latency), although it computes each face only once.
    """
    nk = numba_kernels()
    assert nk is not None
    c = system.contacts
    if skip is None:
        skip = np.zeros(len(slots), dtype=np.bool_)
    nk.add_elastic(
        data,
        slots,
        incidence[0],
        incidence[1],
        skip,
        c.areas,
        np.ascontiguousarray(D, dtype=np.float64),
        system.local.contact_centroids,  # model-local lever arms
        system.local.centroids,
        c.pairs,
        c.qp_offsets,
        system.local.contact_qp,
        c.qp_weights,
    )


def add_contact_matrices_numba(
    data: FloatArray, slots: IntArray, K: FloatArray, idx: IntArray | None = None
) -> None:
    """The numba twin of :func:`add_contact_matrices_numpy`."""
    nk = numba_kernels()
    assert nk is not None
    ids = np.arange(len(slots)) if idx is None else np.asarray(idx, dtype=np.int64)
    nk.add_matrices(data, slots, np.ascontiguousarray(K, dtype=np.float64), ids)
