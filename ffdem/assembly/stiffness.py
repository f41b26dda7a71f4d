"""Contact stiffness matrices and the global sparse K.

The 12 × 12 stiffness of a contact is ``K_c = ∫_face Bᵀ D B dA``. Two
vectorised evaluations are provided:

- :func:`contact_stiffness_points` sums ``w Bᵀ D_p B`` over the quadrature
  points, with a spring matrix per point (what a nonlinear tangent needs);
- :func:`contact_stiffness` is the fast path for a spring matrix that is
  constant over the face. Because B is affine in p, the quadrature enters only
  through the face's zeroth, first and second moments, which the same
  quadrature computes exactly. Both give the same matrix (a test checks it).

The global K is stored as 6 × 6 blocks in a :class:`~ffdem.assembly.pattern.StiffnessPattern`
computed once per block system; :func:`assemble` only refills the values.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..geometry import BlockSystem
from ..geometry.faces import FloatArray, IntArray, ranges
from .kinematics import point_B, skew
from .pattern import stiffness_pattern

_CHUNK = 1 << 16


def contact_stiffness(
    system: BlockSystem, D: FloatArray, contacts: IntArray | None = None
) -> FloatArray:
    """12 × 12 contact stiffnesses for face-constant spring matrices.

    Parameters
    ----------
    D : (M, 3, 3) float, Pa/m
        Spring matrix of each contact (of each selected contact).
    contacts : (k,) int, optional
        Evaluate only these contacts (a parallel rank needs those touching its
        blocks); D is then (k, 3, 3).

    Returns
    -------
    (M, 12, 12) float
        Rows and columns ordered ``(u_a, θ_a, u_b, θ_b)``; N/m, N and N·m.
    """
    c = system.contacts
    # Lever arms from model-local positions: exact wherever the model sits.
    loc = system.local
    if contacts is None:
        A, cen, pairs = c.areas, loc.contact_centroids, c.pairs
        J = loc.contact_second_moments(c)
    else:
        A, cen, pairs = c.areas[contacts], loc.contact_centroids[contacts], c.pairs[contacts]
        q = ranges(c.qp_offsets, contacts)
        d = loc.contact_qp[q] - np.repeat(cen, np.diff(c.qp_offsets)[contacts], axis=0)
        prod = c.qp_weights[q, None, None] * d[:, :, None] * d[:, None, :]
        starts = np.r_[0, np.cumsum(np.diff(c.qp_offsets)[contacts])[:-1]]
        J = np.add.reduceat(prod, starts, axis=0) if len(q) else np.zeros((0, 3, 3))
    da = cen - loc.centroids[pairs[:, 0]]
    db = cen - loc.centroids[pairs[:, 1]]
    Sa, Sb = skew(da), skew(db)
    DA = D * A[:, None, None]
    # Σ_p w [ρ]×ᵀ D [ρ]× with ρ = p − c, from the second moments J:
    # Σ_mn J_mn E_mᵀ D E_n with E_m = [e_m]×, as Pᵀ (J ⊗ D) P with P_(mk),i = (E_m)_ki.
    P = skew(np.eye(3)).reshape(9, 3)
    JD = (J[:, :, None, :, None] * D[:, None, :, None, :]).reshape(-1, 9, 9)
    inertia = P.T @ JD @ P

    def rot(Si: FloatArray, Sj: FloatArray) -> FloatArray:
        return np.swapaxes(Si, 1, 2) @ DA @ Sj + inertia

    K = np.empty((len(A), 12, 12))
    K[:, 0:3, 0:3] = DA
    K[:, 0:3, 6:9] = -DA
    K[:, 6:9, 0:3] = -DA
    K[:, 6:9, 6:9] = DA
    K[:, 0:3, 3:6] = -DA @ Sa
    K[:, 0:3, 9:12] = DA @ Sb
    K[:, 6:9, 3:6] = DA @ Sa
    K[:, 6:9, 9:12] = -DA @ Sb
    K[:, 3:6, 3:6] = rot(Sa, Sa)
    K[:, 3:6, 9:12] = -rot(Sa, Sb)
    K[:, 9:12, 9:12] = rot(Sb, Sb)
    K[:, 3:6, 0:3] = np.swapaxes(K[:, 0:3, 3:6], 1, 2)
    K[:, 9:12, 0:3] = np.swapaxes(K[:, 0:3, 9:12], 1, 2)
    K[:, 3:6, 6:9] = np.swapaxes(K[:, 6:9, 3:6], 1, 2)
    K[:, 9:12, 6:9] = np.swapaxes(K[:, 6:9, 9:12], 1, 2)
    K[:, 9:12, 3:6] = np.swapaxes(K[:, 3:6, 9:12], 1, 2)
    return K


def contact_stiffness_points(
    system: BlockSystem,
    D_points: FloatArray,
    contacts: IntArray | None = None,
    compact: bool = False,
) -> FloatArray:
    """12 × 12 contact stiffnesses by quadrature with a spring matrix per point.

    Parameters
    ----------
    D_points : (Q, 3, 3) float, Pa/m
        Spring (tangent) matrix at each contact quadrature point; need not be symmetric.
    contacts : (k,) int, optional
        Only these contacts (ascending); default all.
    compact : bool
        ``D_points`` holds only the points of ``contacts``, contact after
        contact (no (Q, 3, 3) array for a few contacts).

    Returns
    -------
    (M, 12, 12) or (k, 12, 12) float
    """
    c = system.contacts
    faces = np.arange(c.n_contacts) if contacts is None else np.asarray(contacts)
    out = np.empty((len(faces), 12, 12))
    counts = np.diff(c.qp_offsets)
    per_face = int(counts.max(initial=1))
    step = max(1, _CHUNK // per_face)
    done = 0  # points of the faces before this chunk (the compact rows)
    for f0 in range(0, len(faces), step):
        sel = faces[f0 : f0 + step]
        n_pts = counts[sel]
        local_start = np.zeros(len(sel), dtype=np.int64)
        np.cumsum(n_pts[:-1], out=local_start[1:])
        pts = np.repeat(c.qp_offsets[sel] - local_start, n_pts) + np.arange(n_pts.sum())
        B = point_B(system, points=pts)
        D = D_points[done : done + len(pts)] if compact else D_points[pts]
        done += len(pts)
        wDB = c.qp_weights[pts, None, None] * (D @ B)
        contrib = np.swapaxes(B, 1, 2) @ wDB
        out[f0 : f0 + len(sel)] = np.add.reduceat(contrib, local_start, axis=0)
    return out


def assemble(system: BlockSystem, K_contacts: FloatArray) -> sp.bsr_matrix:
    """Global stiffness from contact stiffnesses, in the system's fixed pattern.

    Reference implementation: the solves assemble through the fused kernels of
    :meth:`~ffdem.assembly.pattern.StiffnessPattern.assemble_elastic`
    (:mod:`ffdem.assembly.lean`); this per-contact path is kept as their gold
    reference in the tests (and for callers that already hold ``K_contacts``).

    Parameters
    ----------
    K_contacts : (M, 12, 12) float
        From :func:`contact_stiffness` or :func:`contact_stiffness_points`.

    Returns
    -------
    scipy.sparse.bsr_matrix, shape (6N, 6N), blocksize (6, 6)
        Its structure (indices, indptr) is shared by every call for this
        system, including explicit zeros, so factorisations can be reused.
    """
    pattern = stiffness_pattern(system)
    return pattern.fill(K_contacts)
