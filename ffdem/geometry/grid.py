"""Regular grids of axis-aligned box blocks."""

from __future__ import annotations

import operator
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..errors import InputError
from .blocksystem import BlockSystem, make_block_system
from .faces import FaceSet, FloatArray, IntArray, build_faces, check_rule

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


def box_grid(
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
    try:
        order = check_rule(face_rule, face_points)
    except InputError as exc:
        raise InputError(f"face_points/face_rule: {exc}") from None

    lower = _block_lowers(n)
    # Grid-local coordinates: face geometry is formed without the origin, so areas,
    # normals and lever arms are those of the grid at (0, 0, 0) wherever it sits.
    centroids = (lower + 0.5) * h
    volumes = np.full(len(lower), float(np.prod(h)))
    cfaces, pairs = _contact_faces(n, h, order, face_rule)
    bfaces, bblocks, cell_sets = _boundary_faces(n, h, lower)
    del lower
    return make_block_system(
        centroids=centroids,
        volumes=volumes,
        contact_faces=cfaces,
        pairs=pairs,
        boundary_faces=bfaces,
        boundary_blocks=bblocks,
        mesh_points=o + _node_lowers(n) * h,
        mesh_cells=(("hexahedron", _hexahedra(n)),),
        cell_sets=cell_sets,
        origin=o,
        copy=False,
    )


def _block_lowers(n: IntArray) -> IntArray:
    """(N, 3) int (i, j, k) of every block, x fastest (the block order)."""
    ii, jj, kk = np.meshgrid(np.arange(n[0]), np.arange(n[1]), np.arange(n[2]), indexing="ij")
    return np.stack([ii, jj, kk], axis=-1).transpose(2, 1, 0, 3).reshape(-1, 3)


def _node_lowers(n: IntArray) -> IntArray:
    """(P, 3) int (i, j, k) of every grid node, x fastest (the mesh point order)."""
    return _block_lowers(n + 1)


def _hexahedra(n: IntArray) -> IntArray:
    """(N, 8) int mesh-point numbers of every block's hexahedron (VTK node order).

    Node ``(i, j, k)`` is point ``i + (nx + 1) (j + (ny + 1) k)``, so a corner
    is its block's lower node plus a fixed offset per corner; no (N, 8, 3)
    array of corner positions is formed.
    """
    px, py = int(n[0]) + 1, int(n[1]) + 1
    i = np.arange(int(n[0]), dtype=np.int64)
    j = np.arange(int(n[1]), dtype=np.int64)
    k = np.arange(int(n[2]), dtype=np.int64)
    base = (i[None, None, :] + px * (j[None, :, None] + py * k[:, None, None])).reshape(-1)
    off = _HEX[:, 0] + px * (_HEX[:, 1] + py * _HEX[:, 2])
    return base[:, None] + off


#: Contact faces built per step: their temporaries (a few hundred bytes per face)
#: stay a few MB instead of several times the face arrays.
_FACE_CHUNK = 1 << 14


def _face_counts(n: IntArray) -> list[int]:
    """Interior faces normal to x, y and z."""
    total = int(np.prod(n))
    return [total // int(n[a]) * (int(n[a]) - 1) for a in range(3)]


def _face_lowers(n: IntArray, lo: int, hi: int) -> tuple[IntArray, IntArray]:
    """Faces ``lo:hi`` of the contact order: (k, 3) lower block (i, j, k) and (k,) axis.

    The faces normal to ``axis`` are those above the blocks with index
    ``< n[axis] − 1`` along it, in block order (x fastest), x faces first.
    """
    counts = _face_counts(n)
    start = np.cumsum([0, *counts])
    lows, axes = [], []
    for a in range(3):
        a0, a1 = max(lo, int(start[a])), min(hi, int(start[a + 1]))
        if a0 >= a1:
            continue
        d = n.copy()
        d[a] -= 1
        t = np.arange(a0 - int(start[a]), a1 - int(start[a]), dtype=np.int64)
        lows.append(np.stack([t % d[0], (t // d[0]) % d[1], t // (d[0] * d[1])], axis=1))
        axes.append(np.full(a1 - a0, a, dtype=np.int64))
    if not lows:
        return np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int64)
    return np.concatenate(lows), np.concatenate(axes)


def _chunks(total: int, step: int) -> list[tuple[int, int]]:
    """``[lo, hi)`` pieces of ``range(total)``, each of ``step`` to ``2 step`` items.

    No piece of one face unless there is one face in all: numpy may take
    another loop for a length-1 axis, and every piece must give the bits of
    the whole-array computation.
    """
    k = max(1, total // step)
    return [(total * c // k, total * (c + 1) // k) for c in range(k)]


def _contact_faces(n: IntArray, h: FloatArray, order: int, rule: str) -> tuple[FaceSet, IntArray]:
    """The contact faces (grid-local, writable arrays) and their block pairs, built in pieces.

    Each piece goes through :func:`~ffdem.geometry.build_faces` (which treats
    every face on its own, relative to its first vertex) and is copied into
    arrays sized for all faces, so the temporaries are those of one piece.
    Every face is a rectangle, so it carries ``order²`` points.
    """
    m = sum(_face_counts(n))
    q = order * order
    out = FaceSet(
        vertex_offsets=np.arange(0, 4 * m + 1, 4, dtype=np.int64),
        vertex_coords=np.empty((4 * m, 3)),
        areas=np.empty(m),
        centroids=np.empty((m, 3)),
        normals=np.empty((m, 3)),
        tangents=np.empty((m, 3)),
        bitangents=np.empty((m, 3)),
        qp_offsets=np.arange(0, q * m + 1, q, dtype=np.int64),
        qp_points=np.empty((q * m, 3)),
        qp_weights=np.empty(q * m),
        # int32 while face numbers fit: 4 bytes a point (0.1 GB at 10⁶ blocks).
        qp_face=np.repeat(np.arange(m, dtype=np.int32 if m < 2**31 else np.int64), q),
    )
    pairs = np.empty((m, 2), dtype=np.int64)
    corners = np.stack([_FACE_CORNERS[a] + np.eye(3, dtype=np.int64)[a] for a in range(3)])
    stride = np.array([1, n[0], n[0] * n[1]], dtype=np.int64)
    for lo, hi in _chunks(m, _FACE_CHUNK):
        low, axis = _face_lowers(n, lo, hi)
        pairs[lo:hi, 0] = low @ stride
        pairs[lo:hi, 1] = pairs[lo:hi, 0] + stride[axis]
        verts = ((low[:, None, :] + corners[axis]) * h).reshape(-1, 3)
        fs = build_faces(
            np.arange(0, len(verts) + 1, 4),
            verts,
            quad_order=order,
            rule=rule,
            labels=_label_from(lo),
        )
        if len(fs.qp_weights) != q * (hi - lo):  # a rectangle is convex: never
            raise RuntimeError("box_grid: a grid face got a non-rectangle quadrature")
        out.vertex_coords[4 * lo : 4 * hi] = fs.vertex_coords
        out.qp_points[q * lo : q * hi] = fs.qp_points
        out.qp_weights[q * lo : q * hi] = fs.qp_weights
        for name in ("areas", "centroids", "normals", "tangents", "bitangents"):
            getattr(out, name)[lo:hi] = getattr(fs, name)
    return out, pairs


def _label_from(first: int) -> Callable[[int], str]:
    """Names face ``f`` of a piece as face ``first + f`` of the grid (the old messages)."""
    return lambda f: f"face {first + f}"


def _boundary_faces(
    n: IntArray, h: FloatArray, lower: IntArray
) -> tuple[FaceSet, IntArray, dict[str, IntArray]]:
    """Boundary faces (interior Gauss points: they carry only traction loads), owners, sets."""
    nx, ny = int(n[0]), int(n[1])
    bid = lower[:, 0] + nx * (lower[:, 1] + ny * lower[:, 2])
    bblocks, bverts, cell_sets = [], [], {}
    for axis in range(3):
        corners = _FACE_CORNERS[axis]
        e = np.zeros(3, dtype=np.int64)
        e[axis] = 1
        # Low side (normal −axis: reversed corner order), then high side.
        lo = lower[:, axis] == 0
        hi = lower[:, axis] == n[axis] - 1
        bblocks += [bid[lo], bid[hi]]
        bverts += [(lower[lo][:, None, :] + corners[::-1]) * h]
        bverts += [(lower[hi][:, None, :] + e + corners) * h]
        cell_sets[f"boundary-{'xyz'[axis]}"] = bid[lo]
        cell_sets[f"boundary+{'xyz'[axis]}"] = bid[hi]
    bv = np.concatenate(bverts).reshape(-1, 3)
    bfaces = build_faces(np.arange(0, len(bv) + 1, 4), bv, rule="gauss")
    cell_sets = {s: cell_sets[s] for s in _SIDES}
    return bfaces, np.concatenate(bblocks), cell_sets


_SIDES = ("boundary-x", "boundary+x", "boundary-y", "boundary+y", "boundary-z", "boundary+z")
