"""Kinematics and stiffness of constant-strain (deformable) blocks.

A deformable block carries 12 DOFs ``q = (u, θ, e)``: the translation and
small rotation of its centroid and the symmetric strain ``e`` in Voigt order
``(εxx, εyy, εzz, γyz, γxz, γxy)`` with engineering shears ``γ = 2ε``. Its
displacement field is affine (docs/theory.md, "Deformable blocks"):

    u(x) = u_c + θ × r + ε r,   r = x − x_c,   u(x) = B(r) q,
    B(r) = [I, −[r]×, E(r)],   E(r) e = ε r.

At a contact point p between a = pairs[:, 0] and b = pairs[:, 1] the relative
displacement is ``δ = B(p − x_b) q_b − B(p − x_a) q_a``, the spring traction
``τ = D δ``, and the contact stiffness ``∫ Bᵀ D B dA`` (24 × 24) is
integrated exactly by the face quadrature (the integrand is quadratic in p).
The block's own strain energy ``½ V eᵀ C e`` adds ``V C`` on its strain DOFs.

Every model with a deformable block uses this 12-DOF layout for **all**
blocks; a rigid block's strain DOFs are constrained to zero (condensed out
of a direct solve, zero rows with a unit diagonal in the block-structured AMG
matrix). Rigid-only models never come here: their 6-DOF path is unchanged.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..geometry import BlockSystem
from ..geometry.faces import FloatArray
from .kinematics import skew
from .pattern import stiffness_pattern

#: DOFs per block in a deformable model.
NDOF = 12
_CHUNK = 4096  # contacts per stiffness chunk: ~ 4 points × 24² × 8 B × 4096 = 75 MB


def strain_map(r: FloatArray) -> FloatArray:
    """E(r), (..., 3, 6): ``E(r) e = ε r`` for Voigt strains with engineering shears."""
    z = np.zeros(r.shape[:-1])
    x, y, w = r[..., 0], r[..., 1], r[..., 2]
    return np.stack(
        [
            np.stack([x, z, z, z, 0.5 * w, 0.5 * y], axis=-1),
            np.stack([z, y, z, 0.5 * w, z, 0.5 * x], axis=-1),
            np.stack([z, z, w, 0.5 * y, 0.5 * x, z], axis=-1),
        ],
        axis=-2,
    )


def block_B(r: FloatArray) -> FloatArray:
    """``B(r) = [I, −[r]×, E(r)]``, (..., 3, 12): displacement at offset r from the centroid."""
    eye = np.broadcast_to(np.eye(3), r.shape[:-1] + (3, 3))
    return np.concatenate([eye, -skew(r), strain_map(r)], axis=-1)


def point_displacement(x: FloatArray, points: FloatArray, q: FloatArray) -> FloatArray:
    """Displacement (k, 3) at ``points`` (k, 3) of blocks at ``x`` (k, 3) with DOFs q (k, 12)."""
    r = points - x
    u = q[:, :3] + np.cross(q[:, 3:6], r)
    return u + np.einsum("kij,kj->ki", strain_map(r), q[:, 6:12])


def relative_displacement(system: BlockSystem, q: FloatArray) -> FloatArray:
    """δ at every contact quadrature point, (Q, 3), m, for block DOFs q (N, 12)."""
    c = system.contacts
    pair = c.pairs[c.qp_face]
    a, b = pair[:, 0], pair[:, 1]
    p = c.qp_points
    x = system.centroids
    return point_displacement(x[b], p, q[b]) - point_displacement(x[a], p, q[a])


def elastic_tractions(system: BlockSystem, q: FloatArray, D: FloatArray) -> FloatArray:
    """τ = D δ at every contact point (Q, 3), Pa, for per-contact springs D (M, 3, 3)."""
    c = system.contacts
    return np.einsum("qij,qj->qi", D[c.qp_face], relative_displacement(system, q))


def gather_point_forces(system: BlockSystem, tau: FloatArray) -> FloatArray:
    """Generalised internal forces ``Σ_p w_p Bᵀ τ`` per block, (N, 12).

    Columns: force (N), moment (N·m) and the strain-conjugate forces
    ``V σ_voigt`` (N·m) of the contact tractions.
    """
    c = system.contacts
    n = system.n_blocks
    pair = c.pairs[c.qp_face]
    a, b = pair[:, 0], pair[:, 1]
    f = c.qp_weights[:, None] * tau
    x = system.centroids
    ga = np.einsum("qij,qi->qj", block_B(c.qp_points - x[a]), f)
    gb = np.einsum("qij,qi->qj", block_B(c.qp_points - x[b]), f)
    out = np.empty((n, NDOF))
    for d in range(NDOF):
        out[:, d] = np.bincount(b, gb[:, d], n) - np.bincount(a, ga[:, d], n)
    return out


def strain_loads(load_dyads: FloatArray) -> FloatArray:
    """Strain-conjugate external loads (N, 6) from the dyads ``Σ r ⊗ F`` (N, 3, 3).

    The work of a force F at offset r on the strain is ``F · (ε r) = ε : (F ⊗ r)``,
    so the load on ``e`` is the Voigt form of the dyad's symmetric part.
    """
    s = 0.5 * (load_dyads + np.swapaxes(load_dyads, 1, 2))
    return np.stack(
        [s[:, 0, 0], s[:, 1, 1], s[:, 2, 2], s[:, 1, 2], s[:, 0, 2], s[:, 0, 1]], axis=1
    )


def _contact_matrices(
    system: BlockSystem, D: FloatArray, sel: np.ndarray, per_point: bool = False
) -> FloatArray:
    """24 × 24 contact stiffnesses ``Σ_p w Bᵀ D B`` of contacts ``sel`` (ascending).

    ``D`` is (M, 3, 3) per contact, or (Q, 3, 3) per point with ``per_point``.
    """
    c = system.contacts
    counts = np.diff(c.qp_offsets)[sel]
    starts = np.zeros(len(sel), dtype=np.int64)
    np.cumsum(counts[:-1], out=starts[1:])
    pts = np.repeat(c.qp_offsets[sel] - starts, counts) + np.arange(counts.sum())
    face = c.qp_face[pts]
    x = system.centroids
    p = c.qp_points[pts]
    B = np.concatenate(
        [-block_B(p - x[c.pairs[face, 0]]), block_B(p - x[c.pairs[face, 1]])], axis=2
    )
    wDB = c.qp_weights[pts, None, None] * ((D[pts] if per_point else D[face]) @ B)
    return np.add.reduceat(np.swapaxes(B, 1, 2) @ wDB, starts, axis=0)


def contact_matrices(system: BlockSystem, D: FloatArray, contacts: np.ndarray) -> FloatArray:
    """24 × 24 stiffness ``Σ_p w Bᵀ D B`` of each contact in ``contacts``, (k, 24, 24).

    Rows and columns: the 12 DOFs of ``pairs[:, 0]``, then those of ``pairs[:, 1]``.
    ``contacts`` are ascending contact indices, ``D`` (M, 3, 3) the springs of
    all contacts; worked in chunks of :data:`_CHUNK` contacts (for a rank's own
    rows, :mod:`ffdem.analyses.petsc_deformable`).
    """
    sel = np.asarray(contacts, dtype=np.int64)
    out = np.empty((len(sel), 2 * NDOF, 2 * NDOF))
    for c0 in range(0, len(sel), _CHUNK):
        part = sel[c0 : c0 + _CHUNK]
        out[c0 : c0 + len(part)] = _contact_matrices(system, D, part)
    return out


def assemble(
    system: BlockSystem, D: FloatArray, block_C: FloatArray, per_point: bool = False
) -> sp.bsr_matrix:
    """Global stiffness of a deformable model, BSR (12N × 12N) with 12 × 12 blocks.

    Parameters
    ----------
    D : (M, 3, 3) float, Pa/m
        Spring matrix of every contact; with ``per_point`` a (Q, 3, 3) tangent
        per contact point (need not be symmetric).
    block_C : (N, 6, 6) float, Pa
        Elasticity matrix of every block (zeros for rigid blocks; their strain
        DOFs are constrained).

    Returns
    -------
    scipy.sparse.bsr_matrix
        Same block structure (indices, indptr) as the rigid-block pattern of
        the system.
    """
    pat = stiffness_pattern(system)
    m = system.contacts.n_contacts
    data = np.zeros((pat.nnzb, NDOF, NDOF))
    for c0 in range(0, m, _CHUNK):
        sel = np.arange(c0, min(c0 + _CHUNK, m))
        Kc = _contact_matrices(system, D, sel, per_point)
        s = pat.slots[sel]
        for k, (i, j) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
            np.add.at(data, s[:, k], Kc[:, 12 * i : 12 * i + 12, 12 * j : 12 * j + 12])
    n = system.n_blocks
    rows = np.repeat(np.arange(n), np.diff(pat.indptr))
    diag = np.flatnonzero(rows == pat.indices)
    data[diag, 6:, 6:] += system.volumes[:, None, None] * block_C
    nd = NDOF * n
    K = sp.bsr_matrix((nd, nd), blocksize=(NDOF, NDOF))
    K.data, K.indices, K.indptr = data, pat.indices, pat.indptr
    return K
