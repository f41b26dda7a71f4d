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

Every function has two back ends: numpy (always; the reference) and, when
numba is installed, the fused loops of :mod:`._numba_stress` (no (Q, 9)
temporaries, the same sums in the same order; ``use_numba=False`` or
``FFDEM_NO_NUMBA=1`` forces numpy). :func:`read_out` computes everything a
solve reports from one pass over the points.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType

import numpy as np

from ..geometry import BlockSystem
from ..geometry.faces import FloatArray
from ._backend import resolve_backend
from .kinematics import gather_point_forces, point_chunks


def _stress_kernels(use_numba: bool | None) -> ModuleType | None:
    """The numba post-processing kernels (:mod:`._numba_stress`) when in use, else None."""
    if not resolve_backend(use_numba):
        return None
    from . import _numba_stress

    return _numba_stress


def _point_sums_numba(
    system: BlockSystem, tau: FloatArray, nk: ModuleType
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Block dyad sums (N, 9), block forces (N, 6) and face resultants (M, 3), one pass."""
    c = system.contacts
    loc = system.local
    # Chunk ends are face boundaries: as contact ranges for the face-by-face loop.
    ends = [p0 for p0, _ in point_chunks(system)] + [len(c.qp_face)]
    fcuts = np.searchsorted(c.qp_offsets, np.asarray(ends, dtype=np.int64))
    fcuts[-1] = c.n_contacts  # trailing faces without points, if any, are visited too
    S, forces, F = nk.point_sums(
        c.pairs,
        c.qp_offsets,
        loc.contact_qp,
        loc.centroids,
        np.ascontiguousarray(c.qp_weights, float),
        np.ascontiguousarray(tau, float),
        fcuts.astype(np.int64),
        system.n_blocks,
    )
    return S, forces, F


def _block_dyads(system: BlockSystem, tau: FloatArray) -> FloatArray:
    """numpy reference of the pair-dyad sums ``Σ (p − x) ⊗ w τ`` per block, (N, 9)."""
    c = system.contacts
    loc = system.local  # model-local lever arms
    s = np.zeros((system.n_blocks, 9))
    for p0, p1 in point_chunks(system):  # chunk temporaries, not (Q, 9) ones
        pair = c.pairs[c.qp_face[p0:p1]]
        a, b = pair[:, 0], pair[:, 1]
        f = c.qp_weights[p0:p1, None] * tau[p0:p1]
        s += _pair_dyads(a, b, loc.contact_qp[p0:p1], f, loc.centroids)
    return s


def block_stress(
    system: BlockSystem,
    tau: FloatArray,
    load_dyads: FloatArray | None = None,
    *,
    use_numba: bool | None = None,
) -> FloatArray:
    """Love–Weber block stress, shape (N, 3, 3), Pa, tension positive.

    Parameters
    ----------
    tau : (Q, 3) float, Pa
        Spring traction at each contact quadrature point (acting on block a).
    load_dyads : (N, 3, 3) float, N·m, optional
        ``Σ (p − x_b) ⊗ F`` of the external surface loads on each block.
    use_numba : bool or None
        The fused numba loop (None: when available) or the numpy reference.
    """
    nk = _stress_kernels(use_numba)
    if nk is not None:
        s = _point_sums_numba(system, tau, nk)[0]
    else:
        s = _block_dyads(system, tau)
    return _mean_stress(system, s, load_dyads)


def _pair_dyads(
    a: np.ndarray, b: np.ndarray, x: FloatArray, f: FloatArray, centroids: FloatArray
) -> FloatArray:
    """``Σ (x − x_a) ⊗ f`` on block a minus ``Σ (x − x_b) ⊗ f`` on block b, shape (N, 9).

    Forces ``f`` (k, 3) act at ``x`` (k, 3) on ``a`` and, reversed, on ``b``
    (numpy; ``_numba_stress.pair_dyads`` is its twin).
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
    *,
    use_numba: bool | None = None,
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
    use_numba : bool or None
        numba loops (None: when available) or the numpy reference.
    """
    F = face_resultants(system, tau, use_numba=use_numba)
    return _face_stress(system, F, load_dyads, load_couples, _stress_kernels(use_numba))


def _face_stress(
    system: BlockSystem,
    F: FloatArray,
    load_dyads: FloatArray | None,
    load_couples: FloatArray | None,
    nk: ModuleType | None,
) -> FloatArray:
    """:func:`face_traction_stress` from the face resultants ``F`` (M, 3), N."""
    c = system.contacts
    loc = system.local
    if nk is not None:
        s = nk.pair_dyads(c.pairs, loc.contact_centroids, np.ascontiguousarray(F), loc.centroids)
    else:
        s = _pair_dyads(c.pairs[:, 0], c.pairs[:, 1], loc.contact_centroids, F, loc.centroids)
    return _mean_stress(system, s, load_dyads, load_couples)


def contact_mean_tractions(
    system: BlockSystem, tau: FloatArray, *, use_numba: bool | None = None
) -> tuple[FloatArray, FloatArray]:
    """Mean normal traction (tension positive) and magnitude of the mean shear traction.

    Returns
    -------
    normal : (M,) float, Pa
    shear : (M,) float, Pa
    """
    return _mean_tractions(system, face_resultants(system, tau, use_numba=use_numba))


def _mean_tractions(system: BlockSystem, F: FloatArray) -> tuple[FloatArray, FloatArray]:
    """:func:`contact_mean_tractions` from the face resultants ``F`` (M, 3), N."""
    c = system.contacts
    mean = F / c.areas[:, None]
    normal = np.einsum("cd,cd->c", mean, c.normals)
    shear = np.linalg.norm(mean - normal[:, None] * c.normals, axis=1)
    return normal, shear


def face_resultants(
    system: BlockSystem, tau: FloatArray, *, use_numba: bool | None = None
) -> FloatArray:
    """Resultant ``Σ_p w_p τ(p)`` of the traction on every contact face, (M, 3), N.

    numba: one loop over the points. numpy: summed over
    :func:`~ffdem.assembly.kinematics.point_chunks`, so that no (Q, 3)
    temporary is made (one chunk: the sums of one pass exactly). Both add
    each face's points in order: the same sums.
    """
    c = system.contacts
    m = c.n_contacts
    nk = _stress_kernels(use_numba)
    if nk is not None:
        w = np.ascontiguousarray(c.qp_weights, float)
        return nk.face_resultants(c.qp_face, w, np.ascontiguousarray(tau, float), m)
    total = np.zeros((m, 3))
    for p0, p1 in point_chunks(system):
        f = c.qp_weights[p0:p1, None] * tau[p0:p1]
        for d in range(3):
            total[:, d] += np.bincount(c.qp_face[p0:p1], f[:, d], m)
    return total


@dataclass(frozen=True)
class ReadOut:
    """What a solve reports from its point tractions (see :func:`read_out`).

    Attributes
    ----------
    stress : (N, 3, 3) float, Pa
        :func:`block_stress`.
    recovered : (N, 3, 3) float, Pa
        :func:`face_traction_stress`.
    normal, shear : (M,) float, Pa
        :func:`contact_mean_tractions`.
    forces : (N, 6) float, N and N·m
        :func:`~ffdem.assembly.kinematics.gather_point_forces`.
    """

    stress: FloatArray
    recovered: FloatArray
    normal: FloatArray
    shear: FloatArray
    forces: FloatArray


def read_out(
    system: BlockSystem,
    tau: FloatArray,
    load_dyads: FloatArray | None = None,
    load_couples: FloatArray | None = None,
    *,
    use_numba: bool | None = None,
) -> ReadOut:
    """Block stresses, face-traction stresses, mean tractions and block forces of ``tau``.

    The same values as the four functions called one by one; with numba, the
    lever arms and weighted tractions of every point are formed once, in one
    loop that makes the dyad sums, the forces and the face resultants
    together, and the face resultants serve both read-outs that need them.

    Parameters
    ----------
    tau : (Q, 3) float, Pa
        Traction at each contact quadrature point (acting on block a).
    load_dyads, load_couples : (N, 3, 3) float, N·m, optional
        As in :func:`face_traction_stress` (the dyads also enter
        :func:`block_stress`).
    use_numba : bool or None
        The fused numba pass (None: when available) or the numpy references.
    """
    nk = _stress_kernels(use_numba)
    if nk is not None:
        S, forces, F = _point_sums_numba(system, tau, nk)
    else:
        S = _block_dyads(system, tau)
        forces = gather_point_forces(system, tau, use_numba=False)
        F = face_resultants(system, tau, use_numba=False)
    normal, shear = _mean_tractions(system, F)
    return ReadOut(
        stress=_mean_stress(system, S, load_dyads),
        recovered=_face_stress(system, F, load_dyads, load_couples, nk),
        normal=normal,
        shear=shear,
        forces=forces,
    )
