"""Block-average stress (Love–Weber), its face-traction read-out, and mean contact tractions.

For block b (docs/theory.md §5),

    σ_b = (1/V_b) Σ_faces Σ_points (p − x_b) ⊗ t(p) w_p,

where t is the traction acting **on** block b: −τ from a contact where b is
the second block, +τ where it is the first, and applied boundary tractions
and point loads (``(p − x_b) ⊗ F``). The symmetric part is returned, tension
positive. For a block in equilibrium under tractions only, this is the exact
volume average of the stress of any continuum filling the block.

:func:`face_traction_stress` is the same average with every face's traction
replaced by its resultant acting at the face centroid (docs/theory.md §13,
"Stress recovery"): it drops the couples that the traction's variation across
each face adds, which for constant-strain blocks are mostly the bonding
springs' penalty on the strain jumps between neighbours, not stress.
"""

from __future__ import annotations

import numpy as np

from ..geometry import BlockSystem
from ..geometry.faces import FloatArray
from .kinematics import point_chunks


def block_stress(
    system: BlockSystem, tau: FloatArray, load_dyads: FloatArray | None = None
) -> FloatArray:
    """Love–Weber block stress, shape (N, 3, 3), Pa, tension positive.

    Parameters
    ----------
    tau : (Q, 3) float, Pa
        Spring traction at each contact quadrature point (acting on block a).
    load_dyads : (N, 3, 3) float, N·m, optional
        ``Σ (p − x_b) ⊗ F`` of the external surface loads on each block.
    """
    c = system.contacts
    n = system.n_blocks
    loc = system.local  # model-local lever arms
    s = np.zeros((n, 9))
    for p0, p1 in point_chunks(system):  # chunk temporaries, not (Q, 9) ones
        pair = c.pairs[c.qp_face[p0:p1]]
        a, b = pair[:, 0], pair[:, 1]
        f = c.qp_weights[p0:p1, None] * tau[p0:p1]
        s += _pair_dyads(a, b, loc.contact_qp[p0:p1], f, loc.centroids)
    return _mean_stress(system, s, load_dyads)


def _pair_dyads(
    a: np.ndarray, b: np.ndarray, x: FloatArray, f: FloatArray, centroids: FloatArray
) -> FloatArray:
    """``Σ (x − x_a) ⊗ f`` on block a minus ``Σ (x − x_b) ⊗ f`` on block b, shape (N, 9).

    Forces ``f`` (k, 3) act at ``x`` (k, 3) on ``a`` and, reversed, on ``b``.
    """
    n = len(centroids)
    da = np.einsum("qi,qj->qij", x - centroids[a], f).reshape(-1, 9)
    db = np.einsum("qi,qj->qij", x - centroids[b], f).reshape(-1, 9)
    s = np.empty((n, 9))
    for k in range(9):
        s[:, k] = np.bincount(a, da[:, k], n) - np.bincount(b, db[:, k], n)
    return s


def _mean_stress(
    system: BlockSystem,
    s: FloatArray,
    load_dyads: FloatArray | None,
    load_couples: FloatArray | None = None,
) -> FloatArray:
    """Symmetric ``(Σ dyads + load dyads − load couples) / V`` per block, (N, 3, 3), Pa."""
    sig = s.reshape(-1, 3, 3)
    if load_dyads is not None:
        sig = sig + load_dyads
    if load_couples is not None:
        sig = sig - load_couples
    sig = 0.5 * (sig + np.swapaxes(sig, 1, 2))
    return sig / system.volumes[:, None, None]


def face_traction_stress(
    system: BlockSystem,
    tau: FloatArray,
    load_dyads: FloatArray | None = None,
    load_couples: FloatArray | None = None,
) -> FloatArray:
    """Face-traction (couple-free) Love–Weber stress, shape (N, 3, 3), Pa, tension positive.

    For block b, with ``F_f = Σ_p w_p t(p)`` the resultant of the traction on
    each of its faces and ``x_f`` the face centroid,

        σ_b = (1/V_b) sym[ Σ_f (x_f − x_b) ⊗ F_f + Σ_loads (x_f − x_b) ⊗ F ],

    the Love–Weber formula of particle mechanics with one force per contact
    at the contact's centroid. Exact for a uniform stress on any block, and
    for a stress field linear in position on blocks whose faces come in
    opposite, parallel, congruent pairs (boxes, parallelepipeds): their face
    second moments cancel pairwise. On other polyhedra it differs from the
    centroid value by O(h |∇σ|).

    Parameters
    ----------
    tau : (Q, 3) float, Pa
        Traction at each contact quadrature point (acting on block a).
    load_dyads : (N, 3, 3) float, N·m, optional
        ``Σ (p − x_b) ⊗ F`` of the external surface loads on each block
        (``Model.load_dyads``).
    load_couples : (N, 3, 3) float, N·m, optional
        ``Σ (p − x_f) ⊗ F`` of the distributed boundary tractions in those
        dyads about their own face centroids (``Model.load_couples``); they
        are subtracted, so that the loads also act at their face centroids.
    """
    c = system.contacts
    loc = system.local
    F = face_resultants(system, tau)
    s = _pair_dyads(c.pairs[:, 0], c.pairs[:, 1], loc.contact_centroids, F, loc.centroids)
    return _mean_stress(system, s, load_dyads, load_couples)


def contact_mean_tractions(system: BlockSystem, tau: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Mean normal traction (tension positive) and magnitude of the mean shear traction.

    Returns
    -------
    normal : (M,) float, Pa
    shear : (M,) float, Pa
    """
    c = system.contacts
    mean = face_resultants(system, tau) / c.areas[:, None]
    normal = np.einsum("cd,cd->c", mean, c.normals)
    shear = np.linalg.norm(mean - normal[:, None] * c.normals, axis=1)
    return normal, shear


def face_resultants(system: BlockSystem, tau: FloatArray) -> FloatArray:
    """Resultant ``Σ_p w_p τ(p)`` of the traction on every contact face, (M, 3), N.

    Summed over :func:`~ffdem.assembly.kinematics.point_chunks`, so that no
    (Q, 3) temporary is made (one chunk: the sums of one pass exactly).
    """
    c = system.contacts
    m = c.n_contacts
    total = np.zeros((m, 3))
    for p0, p1 in point_chunks(system):
        f = c.qp_weights[p0:p1, None] * tau[p0:p1]
        for d in range(3):
            total[:, d] += np.bincount(c.qp_face[p0:p1], f[:, d], m)
    return total
