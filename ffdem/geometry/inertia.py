"""Mass properties of polyhedral blocks from their faces (divergence theorem).

The explicit solver needs the mass and the full rotational inertia tensor of
every block. A block of a :class:`~ffdem.geometry.BlockSystem` is bounded by
its contact faces (as the first block of a contact it sees the face with its
stored orientation, as the second block reversed) and its boundary faces. Each
face polygon is split into a fan of triangles from its first vertex; joining
every triangle to a reference point ``o`` gives signed tetrahedra whose sum is
the block exactly, for convex and non-convex blocks alike (the divergence
theorem applied to the polynomial integrands ``1``, ``x`` and ``x xᵀ``).

For a tetrahedron ``(o, o + a, o + b, o + c)`` with ``J = a · (b × c)`` (six
times its signed volume):

    ∫ 1 dV     = J / 6
    ∫ ρ dV     = J / 24 · (a + b + c)                               ρ = x − o
    ∫ ρ ρᵀ dV  = J / 120 · (a aᵀ + b bᵀ + c cᵀ + s sᵀ),   s = a + b + c

The inertia tensor about the centroid x̄ for unit density is
``I = tr(C) 1 − C`` with ``C = ∫ (x − x̄)(x − x̄)ᵀ dV``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .blocksystem import BlockSystem
from .faces import FaceSet, FloatArray, IntArray


@dataclass(frozen=True)
class MassProperties:
    """Unit-density mass properties of every block.

    Attributes
    ----------
    volumes : (N,) float, m³
    centroids : (N, 3) float, m
    second_moments : (N, 3, 3) float, m⁵
        ``C = ∫ (x − x̄)(x − x̄)ᵀ dV`` about the block's own centroid.
    inertia : (N, 3, 3) float, m⁵
        Inertia tensor about the centroid for unit density,
        ``tr(C) 1 − C``; multiply by the density (kg/m³) for kg·m².
    """

    volumes: FloatArray
    centroids: FloatArray
    second_moments: FloatArray
    inertia: FloatArray


def _fan_tets(faces: FaceSet) -> tuple[IntArray, FloatArray, FloatArray, FloatArray]:
    """Fan triangles of every face: (owner face, v0, v1, v2), each (T,) or (T, 3)."""
    off = faces.vertex_offsets
    counts = np.diff(off)
    n_tri = counts - 2
    face = np.repeat(np.arange(faces.n_faces, dtype=np.int64), n_tri)
    # Triangle k of face f is (v_0, v_{k+1}, v_{k+2}).
    first = np.repeat(off[:-1], n_tri)
    k = np.arange(int(n_tri.sum())) - np.repeat(np.cumsum(n_tri) - n_tri, n_tri)
    v = faces.vertex_coords
    return face, v[first], v[first + k + 1], v[first + k + 2]


def _accumulate(
    n: int,
    owner: IntArray,
    sign: FloatArray,
    p0: FloatArray,
    p1: FloatArray,
    p2: FloatArray,
    origin: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Σ over signed tetrahedra (origin[owner], p0, p1, p2) of ∫1, ∫ρ, ∫ρρᵀ per block."""
    o = origin[owner]
    a, b, c = p0 - o, p1 - o, p2 - o
    J = sign * np.einsum("ti,ti->t", a, np.cross(b, c))
    s = a + b + c
    vol = np.bincount(owner, J / 6.0, n)
    first = np.stack([np.bincount(owner, J * s[:, d] / 24.0, n) for d in range(3)], axis=1)
    outer = (
        a[:, :, None] * a[:, None, :]
        + b[:, :, None] * b[:, None, :]
        + c[:, :, None] * c[:, None, :]
        + s[:, :, None] * s[:, None, :]
    ).reshape(-1, 9) * (J / 120.0)[:, None]
    second = np.stack([np.bincount(owner, outer[:, k], n) for k in range(9)], axis=1)
    return (
        vol.astype(np.float64),
        first.astype(np.float64),
        second.reshape(n, 3, 3).astype(np.float64),
    )


def mass_properties(system: BlockSystem, blocks: np.ndarray | None = None) -> MassProperties:
    """Volume, centroid and inertia tensor of every block, from its faces.

    The surface of block b is the union of the contact faces it takes part in
    and its boundary faces; the integrals are exact for any polyhedron with
    planar faces.

    Parameters
    ----------
    system : BlockSystem
    blocks : (N,) bool, optional
        The blocks whose properties are wanted (default all); only their
        surfaces are checked. A rank's piece of a distributed model asks for
        its owned blocks: a halo block lacks the faces it shares with blocks
        beyond the halo, so its entries are those of an open surface.

    Returns
    -------
    MassProperties
        For unit density (m³, m, m⁵).

    Raises
    ------
    InputError
        When the faces of a (wanted) block do not enclose its volume (a block
        whose surface is incomplete or wrongly oriented).
    """
    n = system.n_blocks
    c, bnd = system.contacts, system.boundary
    cf, c0, c1, c2 = _fan_tets(c)
    bf, b0, b1, b2 = _fan_tets(bnd)
    # A contact face is outward for pairs[:, 0] as stored, and reversed for pairs[:, 1].
    owner = np.concatenate([c.pairs[cf, 0], c.pairs[cf, 1], bnd.blocks[bf]])
    sign = np.concatenate([np.ones(len(cf)), -np.ones(len(cf)), np.ones(len(bf))])
    p0 = np.concatenate([c0, c0, b0])
    p1 = np.concatenate([c1, c1, b1])
    p2 = np.concatenate([c2, c2, b2])
    # Tetrahedra from the stored centroid keep the moments small and well conditioned.
    origin = np.asarray(system.centroids)
    vol, first, second = _accumulate(n, owner, sign, p0, p1, p2, origin)
    given = np.asarray(system.volumes)
    bad = ~(vol > 0) | (np.abs(vol - given) > 1e-9 * np.maximum(np.abs(given), 1e-300))
    if blocks is not None:
        bad &= blocks
        vol = np.where(blocks, vol, given)  # an open surface's volume may be 0
    if np.any(bad):
        b = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"the faces of block {b} enclose a volume of {vol[b]:.6g} m³ but the block has "
            f"{given[b]:.6g} m³; its surface is incomplete or wrongly oriented, so its "
            "inertia cannot be computed"
        )
    shift = first / vol[:, None]  # centroid offset from the reference point
    centroids = origin + shift
    C = second - vol[:, None, None] * shift[:, :, None] * shift[:, None, :]
    C = 0.5 * (C + np.swapaxes(C, 1, 2))
    inertia = np.trace(C, axis1=1, axis2=2)[:, None, None] * np.eye(3) - C
    return MassProperties(volumes=vol, centroids=centroids, second_moments=C, inertia=inertia)
