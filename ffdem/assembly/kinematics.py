"""Face-to-face kinematics and the matrix-free internal force.

Block b has centroid x_b and DOFs q_b = (u_b, θ_b). At a point p of the
contact face between a = pairs[:, 0] and b = pairs[:, 1], the relative
displacement (docs/theory.md §1) is

    δ(p) = (u_b + θ_b × (p − x_b)) − (u_a + θ_a × (p − x_a)) = B(p) [q_a; q_b],

    B(p) = [−I, [r_a]×, I, −[r_b]×],   r = p − x,

with ``[r]× θ = r × θ``. The spring traction τ = D δ (tension positive along
n) acts on block a as +τ and on block b as −τ. The internal force is
``F_int = Σ_p w_p Bᵀ τ``, which equals ``K u`` for an elastic law.
"""

from __future__ import annotations

from types import ModuleType

import numpy as np

from ..geometry import BlockSystem
from ..geometry.faces import FloatArray, IntArray
from ..laws.constitutive import to_local
from ..laws.pool import ArrayPool, empty

# The back-end choice is in ._backend, not in .lean: .lean imports this module.
from ._backend import numba_kernels, resolve_backend


def skew(r: FloatArray) -> FloatArray:
    """``[r]×`` for an array of vectors: (..., 3) → (..., 3, 3), with ``[r]× v = r × v``."""
    z = np.zeros(r.shape[:-1])
    return np.stack(
        [
            np.stack([z, -r[..., 2], r[..., 1]], axis=-1),
            np.stack([r[..., 2], z, -r[..., 0]], axis=-1),
            np.stack([-r[..., 1], r[..., 0], z], axis=-1),
        ],
        axis=-2,
    )


def point_B(
    system: BlockSystem, start: int = 0, stop: int | None = None, points: IntArray | None = None
) -> FloatArray:
    """B(p) at the contact quadrature points ``start:stop`` (or ``points``), (q, 3, 12)."""
    c = system.contacts
    sel: slice | IntArray = slice(start, stop) if points is None else points
    pair = c.pairs[c.qp_face[sel]]
    # Lever arms from model-local positions: exact wherever the model sits.
    loc = system.local
    p = loc.contact_qp[sel]
    ra = p - loc.centroids[pair[:, 0]]
    rb = p - loc.centroids[pair[:, 1]]
    eye = np.broadcast_to(np.eye(3), (len(ra), 3, 3))
    return np.concatenate([-eye, skew(ra), eye, -skew(rb)], axis=2)


def _kernels(use_numba: bool | None) -> ModuleType | None:
    """The numba point kernels (:mod:`._numba_kernels`) when in use, else None."""
    if not resolve_backend(use_numba):
        return None
    # resolve_backend is True only when numba_kernels() imported the module.
    return numba_kernels()


def relative_displacement(
    system: BlockSystem, q: FloatArray, use_numba: bool | None = None
) -> FloatArray:
    """δ at every contact quadrature point, global frame, shape (Q, 3), m.

    Parameters
    ----------
    q : (N, 6) float
        Block DOFs ``(ux, uy, uz, rx, ry, rz)`` in m and rad.
    use_numba : bool or None
        One fused loop over the points in numba (None: when available; the
        Newton residual calls this at every trial) or the numpy expression
        below, its reference (tests/assembly/test_assembly.py).
    """
    c = system.contacts
    nk = _kernels(use_numba)
    if nk is not None:
        loc = system.local
        return nk.relative_displacement(
            c.pairs, c.qp_face, loc.contact_qp, loc.centroids, np.ascontiguousarray(q, float)
        )
    pair = c.pairs[c.qp_face]
    a, b = pair[:, 0], pair[:, 1]
    loc = system.local
    p = loc.contact_qp
    ua = q[a, :3] + np.cross(q[a, 3:], p - loc.centroids[a])
    ub = q[b, :3] + np.cross(q[b, 3:], p - loc.centroids[b])
    return ub - ua


def local_relative_displacement(
    system: BlockSystem,
    q: FloatArray,
    R: FloatArray,
    use_numba: bool | None = None,
    pool: ArrayPool | None = None,
) -> FloatArray:
    """δ at every contact point in its face frame, ``to_local(relative_displacement(q))``.

    Parameters
    ----------
    q : (N, 6) float
        Block DOFs, m and rad.
    R : (M, 3, 3) float
        Face rotations (rows n, s, t; :func:`ffdem.laws.constitutive.face_rotations`).
    use_numba : bool or None
        One loop in numba (None: when available), the same bits as the two
        steps, without the (Q, 3) global δ between them (every Newton trial
        takes this); False: the two steps.
    pool : ArrayPool, optional
        Where the numba loop takes its output from (:mod:`ffdem.laws.pool`).

    Returns
    -------
    (Q, 3) float, m
    """
    nk = _kernels(use_numba)
    if nk is not None:
        c = system.contacts
        loc = system.local
        out = empty(pool, (len(c.qp_face), 3))
        nk.local_relative_displacement(
            c.pairs, c.qp_face, loc.contact_qp, loc.centroids, np.ascontiguousarray(q, float),
            np.ascontiguousarray(R, float), out,
        )  # fmt: skip
        return out
    return to_local(system, relative_displacement(system, q, use_numba=False), R, use_numba=False)


#: Contacts per step of :func:`face_frame_D` (its temporaries: 3 × 72 B per contact).
_D_CHUNK = 1 << 16


def face_frame_D(normals: FloatArray, kn: FloatArray, ks: FloatArray) -> FloatArray:
    """Spring matrices ``D = k_n n nᵀ + k_s (I − n nᵀ)``, shape (k, 3, 3), Pa/m.

    Formed in steps of :data:`_D_CHUNK` contacts into the result: the formula
    is elementwise, so the bits are those of one pass, without its three
    (k, 3, 3) temporaries (0.66 GB at 10⁶ blocks).
    """
    normals = np.asarray(normals)
    kn = np.broadcast_to(np.asarray(kn, dtype=np.float64), normals.shape[:1])
    ks = np.broadcast_to(np.asarray(ks, dtype=np.float64), normals.shape[:1])
    out = np.empty((len(normals), 3, 3), dtype=np.result_type(normals, kn, ks, np.float64))
    eye = np.eye(3)
    for a in range(0, len(normals), _D_CHUNK):
        b = min(len(normals), a + _D_CHUNK)
        n = normals[a:b]
        np.add(
            ks[a:b, None, None] * eye,
            (kn[a:b] - ks[a:b])[:, None, None] * (n[:, :, None] * n[:, None, :]),
            out=out[a:b],
        )
    return out


def gather_point_forces(
    system: BlockSystem, tau: FloatArray, use_numba: bool | None = None
) -> FloatArray:
    """Block forces and moments ``Σ_p w_p Bᵀ τ(p)`` from point tractions.

    Parameters
    ----------
    tau : (Q, 3) float, Pa
        Traction of the spring at each contact quadrature point (acting on
        block a; block b receives −τ).
    use_numba : bool or None
        One scatter loop over the points in numba (None: when available) or
        the numpy ``bincount`` reference below.

    Returns
    -------
    (N, 6) float
        Internal force (N) and moment (N·m) per block.
    """
    c = system.contacts
    n = system.n_blocks
    nk = _kernels(use_numba)
    if nk is not None:
        loc = system.local
        return nk.gather_point_forces(
            c.pairs,
            c.qp_face,
            loc.contact_qp,
            loc.centroids,
            np.ascontiguousarray(c.qp_weights, float),
            np.ascontiguousarray(tau, float),
            n,
        )
    loc = system.local
    out = np.zeros((n, 6))
    # Over point_chunks: (chunk, 3) temporaries, not (Q, 3) ones (one chunk: one pass).
    for p0, p1 in point_chunks(system):
        pair = c.pairs[c.qp_face[p0:p1]]
        a, b = pair[:, 0], pair[:, 1]
        f = c.qp_weights[p0:p1, None] * tau[p0:p1]
        p = loc.contact_qp[p0:p1]
        ma = np.cross(p - loc.centroids[a], f)
        mb = np.cross(p - loc.centroids[b], f)
        for d in range(3):
            out[:, d] += np.bincount(b, f[:, d], n) - np.bincount(a, f[:, d], n)
            out[:, 3 + d] += np.bincount(b, mb[:, d], n) - np.bincount(a, ma[:, d], n)
    return out


#: Fewest contact points per post-processing chunk (see :func:`point_chunks`).
POINT_CHUNK = 1 << 18


def point_chunks(system: BlockSystem) -> list[tuple[int, int]]:
    """Ranges of contact points, ``[(start, stop), ...]``, that the post-processing walks.

    A pass over all Q points at once makes several (Q, 3) temporaries (gathered
    positions, lever arms, products): about 0.5 kB per DOF at the end of a
    solve, when K and the preconditioner are still alive. Chunks of
    ``max(2¹⁸, 2 N)`` points bound them by about 0.1 kB per block, and
    contacts are never split (``elastic_tractions`` needs whole faces). A
    model with fewer points is one chunk, computed exactly as in one pass.
    """
    offsets = system.contacts.qp_offsets
    total = int(offsets[-1]) if len(offsets) else 0
    step = max(POINT_CHUNK, 2 * system.n_blocks)
    if total <= step:
        return [(0, total)]
    # Chunk ends at the face boundaries nearest below multiples of ``step``.
    ends = np.searchsorted(offsets, np.arange(step, total, step), side="right") - 1
    cuts = np.unique(np.concatenate([[0], offsets[ends], [total]]))
    return [(int(a), int(b)) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]


def _relative_displacement_range(
    system: BlockSystem, q: FloatArray, start: int, stop: int
) -> FloatArray:
    """:func:`relative_displacement` at the points ``start:stop`` only, (stop − start, 3)."""
    c = system.contacts
    pair = c.pairs[c.qp_face[start:stop]]
    a, b = pair[:, 0], pair[:, 1]
    loc = system.local
    p = loc.contact_qp[start:stop]
    ua = q[a, :3] + np.cross(q[a, 3:], p - loc.centroids[a])
    ub = q[b, :3] + np.cross(q[b, 3:], p - loc.centroids[b])
    return ub - ua


def elastic_tractions(
    system: BlockSystem, q: FloatArray, D: FloatArray, use_numba: bool | None = None
) -> FloatArray:
    """τ = D δ at every contact point for per-contact spring matrices D (M, 3, 3).

    Parameters
    ----------
    q : (N, 6) float
        Block DOFs.
    D : (M, 3, 3) float, Pa/m
        Per-contact spring matrices.
    use_numba : bool or None
        One fused loop over the points in numba (None: when available;
        :mod:`._numba_stress`) or the numpy reference below, computed over
        :func:`point_chunks`, whole faces at a time: the same values as one
        pass, with temporaries of the size of a chunk.
    """
    c = system.contacts
    if resolve_backend(use_numba):
        from . import _numba_stress

        loc = system.local
        return _numba_stress.elastic_tractions(
            c.pairs,
            c.qp_face,
            loc.contact_qp,
            loc.centroids,
            np.ascontiguousarray(q, float),
            np.ascontiguousarray(D, float),
        )
    per_face = np.diff(c.qp_offsets)
    tau = np.empty((len(c.qp_face), 3))
    uniform = bool(len(per_face)) and bool(np.all(per_face == per_face[0]))
    for p0, p1 in point_chunks(system):
        delta = _relative_displacement_range(system, q, p0, p1)
        if uniform:
            # Same number of points on every face: no (Q, 3, 3) copy of D per point.
            k = int(per_face[0])
            d = delta.reshape(-1, k, 3)
            tau[p0:p1] = np.einsum("mij,mpj->mpi", D[p0 // k : p1 // k], d).reshape(-1, 3)
        else:
            tau[p0:p1] = np.einsum("qij,qj->qi", D[c.qp_face[p0:p1]], delta)
    return tau


def internal_force(system: BlockSystem, q: FloatArray, D: FloatArray) -> FloatArray:
    """Matrix-free elastic internal force ``F_int(q) = K q``, shape (N, 6).

    Parameters
    ----------
    q : (N, 6) float
        Block DOFs.
    D : (M, 3, 3) float, Pa/m
        Per-contact spring matrices (see :func:`face_frame_D`).
    """
    return gather_point_forces(system, elastic_tractions(system, q, D))
