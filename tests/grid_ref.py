"""The box-grid builder as it was before it was built in pieces (gold reference).

``box_grid_ref`` is the whole-array :func:`ffdem.box_grid` of before the
lean build (one ``build_faces`` call on every contact at once, the block
system assembled by copying), kept verbatim with the ``make_block_system``,
``translate_faces`` and quadrilateral rule (``_gauss_quad_rule``, three
einsums) of that time. ``tests/assembly/test_lean_build.py`` checks that
the lean builder gives the same geometry bit for bit.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from typing import Any

import numpy as np

from ffdem.errors import InputError
from ffdem.geometry.blocksystem import BlockSystem, Boundary, Contacts, LocalGeometry
from ffdem.geometry.faces import FaceSet, FloatArray, IntArray, build_faces, check_rule

# Corners of the face of a unit box normal to +axis, counter-clockwise about +axis,
# as offsets (di, dj, dk) from the lower node of the face.
_FACE_CORNERS = {
    0: np.array([[0, 0, 0], [0, 1, 0], [0, 1, 1], [0, 0, 1]]),
    1: np.array([[0, 0, 0], [0, 0, 1], [1, 0, 1], [1, 0, 0]]),
    2: np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]),
}
# VTK hexahedron node order as (di, dj, dk) offsets.
_HEX = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]]
)


def _floats(value: Any, name: str) -> np.ndarray:
    """``value`` as a float array; InputError (not numpy's TypeError) for non-numbers."""
    try:
        with np.errstate(all="ignore"):
            out = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InputError(f"{name} must be numbers, got {value!r}") from exc
    if np.iscomplexobj(value) or isinstance(value, (str, bytes)):
        raise InputError(f"{name} must be real numbers, got {value!r}")
    return out


def _box_grid_ref(
    shape: Sequence[int],
    spacing: float | Sequence[float],
    origin: Sequence[float] = (0.0, 0.0, 0.0),
    *,
    face_points: int | None = None,
    face_rule: str = "lobatto",
) -> BlockSystem:
    """Axis-aligned box blocks on a regular grid.

    Parameters
    ----------
    shape : (nx, ny, nz) ints
        Number of blocks along each axis.
    spacing : float or (hx, hy, hz), m
        Block size.
    origin : (3,) float, m
        Lower corner of the grid.
    face_points : int, optional
        Quadrature points per direction on every contact face (default: the
        fewest that give the elastic stiffness exactly, 3 for ``"lobatto"``,
        2 for ``"gauss"``); more resolve slip and opening of nonlinear joints
        more finely.
    face_rule : {"lobatto", "gauss"}
        ``"lobatto"`` (default) includes the face's corners and edge midpoints,
        so a hinge can form at the edge of a contact; ``"gauss"`` uses interior
        Gauss points only (see :func:`~ffdem.geometry.build_faces`).

    Returns
    -------
    BlockSystem
        Block ``(i, j, k)`` has index ``i + nx * (j + ny * k)`` (x fastest, as
        VTK). Contacts are the faces between neighbours: first those normal to
        x, then y, then z; their normals point along +axis. Each face carries
        ``face_points`` × ``face_points`` points (3 × 3 Gauss–Lobatto by default).
    """
    try:
        dims = [operator.index(s) for s in shape]
    except TypeError as exc:
        raise InputError(f"shape must be three integers, got {shape!r}") from exc
    if len(dims) != 3:
        raise InputError(f"shape must be three integers, got {shape!r}")
    nx, ny, nz = dims
    if min(nx, ny, nz) < 1:
        raise InputError(f"shape must be positive, got {(nx, ny, nz)}")
    h = _floats(spacing, "spacing")
    if h.shape not in ((), (3,)):
        raise InputError(f"spacing must be a number or 3 numbers, got {spacing!r}")
    h = np.broadcast_to(h, (3,)).copy()
    o = _floats(origin, "origin")
    if o.shape != (3,) or not np.all(np.isfinite(o)):
        raise InputError(f"origin must be 3 finite numbers, got {origin!r}")
    if not np.all(np.isfinite(h)) or np.any(h <= 0):
        raise InputError(f"spacing must be positive and finite, got {spacing!r}")
    n = np.array([nx, ny, nz])

    def block_id(i: np.ndarray, j: np.ndarray, k: np.ndarray) -> np.ndarray:
        return i + nx * (j + ny * k)

    def node_xyz(ijk: np.ndarray) -> np.ndarray:
        # Grid-local coordinates: face geometry is formed without the origin, so areas,
        # normals and lever arms are those of the grid at (0, 0, 0) wherever it sits.
        return ijk * h

    ii, jj, kk = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    # Order blocks x fastest.
    lower = np.stack([ii, jj, kk], axis=-1).transpose(2, 1, 0, 3).reshape(-1, 3)
    centroids = node_xyz(lower + 0.5)
    volumes = np.full(len(lower), float(np.prod(h)))

    pairs, verts, bpairs, bverts, blabels = [], [], [], [], []
    for axis in range(3):
        corners = _FACE_CORNERS[axis]
        e = np.zeros(3, dtype=np.int64)
        e[axis] = 1
        # Interior faces: between block at lower (with lower[axis] < n-1) and lower + e.
        inner = lower[lower[:, axis] < n[axis] - 1]
        a = block_id(*inner.T)
        b = block_id(*(inner + e).T)
        pairs.append(np.stack([a, b], axis=1))
        verts.append(node_xyz(inner[:, None, :] + e + corners))
        # Boundary faces on the low side (normal −axis: reversed corner order) and high side.
        lo = lower[lower[:, axis] == 0]
        bpairs.append(block_id(*lo.T))
        bverts.append(node_xyz(lo[:, None, :] + corners[::-1]))
        blabels.append(np.full(len(lo), f"-{'xyz'[axis]}"))
        hi = lower[lower[:, axis] == n[axis] - 1]
        bpairs.append(block_id(*hi.T))
        bverts.append(node_xyz(hi[:, None, :] + e + corners))
        blabels.append(np.full(len(hi), f"+{'xyz'[axis]}"))

    cverts = np.concatenate(verts).reshape(-1, 3)
    try:
        order = check_rule(face_rule, face_points)
    except InputError as exc:
        raise InputError(f"face_points/face_rule: {exc}") from None
    cfaces = build_faces(np.arange(0, len(cverts) + 1, 4), cverts, quad_order=order, rule=face_rule)
    bv = np.concatenate(bverts).reshape(-1, 3)
    # Boundary faces carry only traction loads: interior Gauss points, as before.
    bfaces = build_faces(np.arange(0, len(bv) + 1, 4), bv, rule="gauss")

    node_index = np.arange((nx + 1) * (ny + 1) * (nz + 1)).reshape(nz + 1, ny + 1, nx + 1)
    nodes = np.stack(
        np.meshgrid(np.arange(nx + 1), np.arange(ny + 1), np.arange(nz + 1), indexing="ij"),
        axis=-1,
    )
    mesh_points = o + node_xyz(nodes.transpose(2, 1, 0, 3).reshape(-1, 3))
    hex_nodes = lower[:, None, :] + _HEX
    hexes = node_index[hex_nodes[..., 2], hex_nodes[..., 1], hex_nodes[..., 0]]
    side = np.concatenate(blabels)
    cell_sets = {}
    for s in ("-x", "+x", "-y", "+y", "-z", "+z"):
        cell_sets[f"boundary{s}"] = np.unique(np.concatenate(bpairs)[side == s])
    return make_block_system_ref(
        centroids=centroids,
        volumes=volumes,
        contact_faces=cfaces,
        pairs=np.concatenate(pairs),
        boundary_faces=bfaces,
        boundary_blocks=np.concatenate(bpairs),
        mesh_points=mesh_points,
        mesh_cells=(("hexahedron", hexes.astype(np.int64)),),
        cell_sets=cell_sets,
        origin=o,
    )


def make_block_system_ref(
    centroids: FloatArray,
    volumes: FloatArray,
    contact_faces: FaceSet,
    pairs: IntArray,
    boundary_faces: FaceSet,
    boundary_blocks: IntArray,
    mesh_points: FloatArray,
    mesh_cells: tuple[tuple[str, Any], ...],
    cell_data: dict[str, Any] | None = None,
    cell_sets: dict[str, IntArray] | None = None,
    origin: FloatArray | None = None,
) -> BlockSystem:
    """Assemble a :class:`BlockSystem` from its computed parts.

    With ``origin``, ``centroids`` and the faces are model-local (relative to
    ``origin``); the system stores them as :attr:`BlockSystem.local` and their
    global positions ``origin + local``. ``mesh_points`` are always global.
    """
    local = None
    if origin is not None:
        o = np.array(origin, dtype=np.float64).reshape(3)
        local = LocalGeometry(
            o,
            np.array(centroids, dtype=np.float64),
            np.array(contact_faces.centroids, dtype=np.float64),
            np.array(contact_faces.qp_points, dtype=np.float64),
            np.array(boundary_faces.qp_points, dtype=np.float64),
        )
        centroids = o + local.centroids
        contact_faces = translate_faces_ref(contact_faces, o)
        boundary_faces = translate_faces_ref(boundary_faces, o)
        if not np.any(o):
            # At a zero origin the global positions are the local ones (0 + x = x):
            # BlockSystem.local then views the global arrays instead of a second copy
            # (about a quarter of a box grid's bytes: 0.7 of 2.9 kB per block).
            local = None
    # Everything is copied: the system freezes its arrays, never the caller's.
    contacts = Contacts(**_fields(contact_faces), pairs=np.array(pairs, dtype=np.int64))
    boundary = Boundary(**_fields(boundary_faces), blocks=np.array(boundary_blocks, dtype=np.int64))
    return BlockSystem(
        local_geometry=local,
        centroids=np.array(centroids, dtype=np.float64),
        volumes=np.array(volumes, dtype=np.float64),
        contacts=contacts,
        boundary=boundary,
        mesh_points=np.array(mesh_points, dtype=np.float64),
        mesh_cells=tuple(
            (t, c if t.startswith("polyhedron") else np.array(c, dtype=np.int64))
            for t, c in mesh_cells
        ),
        cell_data={k: np.array(v) for k, v in (cell_data or {}).items()},
        cell_sets={k: np.array(v, dtype=np.int64) for k, v in (cell_sets or {}).items()},
    )


def translate_faces_ref(fs: FaceSet, origin: FloatArray) -> FaceSet:
    """The faces moved by ``origin`` (positions only; areas, normals, weights unchanged)."""
    return FaceSet(
        vertex_offsets=fs.vertex_offsets,
        vertex_coords=fs.vertex_coords + origin,
        areas=fs.areas,
        centroids=fs.centroids + origin,
        normals=fs.normals,
        tangents=fs.tangents,
        bitangents=fs.bitangents,
        qp_offsets=fs.qp_offsets,
        qp_points=fs.qp_points + origin,
        qp_weights=fs.qp_weights,
        qp_face=fs.qp_face,
    )


def _fields(f: FaceSet) -> dict[str, Any]:
    return {k: getattr(f, k) for k in FaceSet.__dataclass_fields__}


def box_grid_ref(*args: Any, **kwargs: Any) -> BlockSystem:
    """The old box_grid, with the old quadrilateral rule of build_faces swapped in."""
    from ffdem.geometry import faces

    saved = faces._gauss_quad_rule
    faces._gauss_quad_rule = _gauss_quad_rule_ref
    try:
        return _box_grid_ref(*args, **kwargs)
    finally:
        faces._gauss_quad_rule = saved


def _gauss_quad_rule_ref(
    P: FloatArray, normal: FloatArray, order: int = 2, rule: str = "gauss"
) -> tuple[FloatArray, FloatArray]:
    """The quadrilateral rule of ``ffdem.geometry.faces`` as it was (three einsums)."""
    from ffdem.geometry.faces import _GAUSS_2x2, _lobatto_1d

    if order == 2 and rule == "gauss":
        xi, eta = _GAUSS_2x2[:, 0], _GAUSS_2x2[:, 1]
        wq = np.ones(4)
    else:
        g, gw = np.polynomial.legendre.leggauss(order) if rule == "gauss" else _lobatto_1d(order)
        eta, xi = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
        wq = np.outer(gw, gw).ravel()
    N = 0.25 * np.stack(
        [(1 - xi) * (1 - eta), (1 + xi) * (1 - eta), (1 + xi) * (1 + eta), (1 - xi) * (1 + eta)],
        axis=1,
    )  # (4 points, 4 nodes)
    dxi = 0.25 * np.stack([-(1 - eta), (1 - eta), (1 + eta), -(1 + eta)], axis=1)
    deta = 0.25 * np.stack([-(1 - xi), -(1 + xi), (1 + xi), (1 - xi)], axis=1)
    pts = np.einsum("qn,fnd->fqd", N, P)
    j_xi = np.einsum("qn,fnd->fqd", dxi, P)
    j_eta = np.einsum("qn,fnd->fqd", deta, P)
    jac = np.einsum("fqd,fd->fq", np.cross(j_xi, j_eta), normal)
    return pts, jac * wq
