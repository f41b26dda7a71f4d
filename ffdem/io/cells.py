"""Block cells for VTK: each block with its own vertices, in VTK node order.

ParaView's **Warp By Vector** moves points, so a rigid block can only show its
rotation when its vertices belong to it alone: a vertex shared by two blocks
would have to move with both. :func:`block_cells` therefore copies every
vertex once per cell that uses it, for any meshio cell type:

- fixed-size cells (``tetra``, ``hexahedron``, ``wedge``, ``pyramid``, …): a
  ``(k, nv)`` connectivity array; each cell gets ``nv`` fresh points;
- ``polyhedron`` cells: a list over cells, each a list of faces (vertex index
  arrays); each cell gets one fresh copy of the vertices its faces use, and
  the faces are renumbered.

VTK fixes an orientation for each fixed-size cell: the right-hand normal of
its first face (the base) points into the cell, towards the opposite nodes.
A cell stored the other way round (ffdem's wedges are: their base normal
points out) shows a negative volume in ParaView, so each cell's orientation
is checked from its coordinates and flipped where needed (:func:`vtk_order`).
Checking the geometry instead of trusting one input convention keeps the
output right whichever convention the cells arrive in.

meshio's VTU writer then permutes wedges once more (its own wedge order is the
mirror of VTK's), so :func:`block_cells` hands meshio the inverse of that
permutation (:data:`MESHIO_TO_VTK`); the test reads the files back with VTK
and checks that every cell volume is positive.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..geometry.faces import FloatArray, IntArray

#: For each fixed-size VTK cell: (base nodes, the nodes opposite the base, the
#: node permutation that mirrors the cell). VTK wants the base's right-hand
#: normal to point towards the opposite nodes.
FLIP: dict[str, tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...]]] = {
    "tetra": ((0, 1, 2), (3,), (0, 2, 1, 3)),
    "pyramid": ((0, 1, 2, 3), (4,), (0, 3, 2, 1, 4)),
    "wedge": ((0, 1, 2), (3, 4, 5), (0, 2, 1, 3, 5, 4)),
    "hexahedron": ((0, 1, 2, 3), (4, 5, 6, 7), (0, 3, 2, 1, 4, 7, 6, 5)),
}


#: Node permutations meshio 5 applies when it writes a VTU cell (self-inverse).
MESHIO_TO_VTK: dict[str, tuple[int, ...]] = {"wedge": (0, 2, 1, 3, 5, 4)}


@dataclass(frozen=True)
class BlockCells:
    """Cells with one private copy of their vertices.

    Attributes
    ----------
    points : (P, 3) float, m
        Vertex coordinates, one row per (cell, vertex) pair.
    point_block : (P,) int
        The block each point belongs to.
    cells : list of (str, cells)
        meshio cell blocks over ``points``, in block order.
    """

    points: FloatArray
    point_block: IntArray
    cells: list[tuple[str, Any]]


def vtk_order(cell_type: str, coords: FloatArray, conn: IntArray) -> IntArray:
    """``conn`` (k, nv) with every cell reordered to VTK's orientation (as VTK reads it).

    Parameters
    ----------
    cell_type : str
        meshio cell type; types without an entry in :data:`FLIP` pass unchanged.
    coords : (P, 3) float
        Vertex coordinates that ``conn`` indexes.
    conn : (k, nv) int
    """
    if cell_type not in FLIP or len(conn) == 0:
        return conn
    base, top, perm = FLIP[cell_type]
    p = coords[conn]
    b = p[:, list(base)]
    normal = np.cross(b[:, 1] - b[:, 0], b[:, 2] - b[:, 0])
    if len(base) == 4:  # a quad base: use both diagonals (robust to a warped base)
        normal = np.cross(b[:, 2] - b[:, 0], b[:, 3] - b[:, 1])
    towards = p[:, list(top)].mean(axis=1) - b.mean(axis=1)
    inside_out = np.einsum("ij,ij->i", normal, towards) < 0
    out = conn.copy()
    out[inside_out] = conn[inside_out][:, list(perm)]
    return out


def _fixed(
    coords: FloatArray, cell_type: str, conn: IntArray, start: int, reorder: bool
) -> tuple[Any, IntArray]:
    """Fresh points for a fixed-size cell block: (new connectivity, source vertex per point)."""
    conn = np.asarray(conn)
    if reorder:
        conn = vtk_order(cell_type, coords, conn)
        if cell_type in MESHIO_TO_VTK:
            conn = conn[:, list(MESHIO_TO_VTK[cell_type])]
    k, nv = conn.shape
    return start + np.arange(k * nv).reshape(k, nv), conn.ravel()


def _polyhedra(cells: Any, start: int) -> tuple[Any, IntArray]:
    """Fresh points for polyhedron cells (a list over cells of lists of faces)."""
    new_cells = []
    sources = []
    n = start
    for faces in cells:
        used, inverse = np.unique(
            np.concatenate([np.asarray(f) for f in faces]), return_inverse=True
        )
        sizes = np.cumsum([len(f) for f in faces])[:-1]
        new_cells.append([n + f for f in np.split(inverse, sizes)])
        sources.append(used)
        n += len(used)
    src = np.concatenate(sources) if sources else np.zeros(0, dtype=np.int64)
    return new_cells, src


def _as_polyhedra(cell_type: str, conn: IntArray) -> list[list[IntArray]]:
    """Fixed-size cells in ffdem's node order as polyhedra (faces outward)."""
    from ..geometry.meshio_import import CELL_FACES

    return [[row[list(f)] for f in CELL_FACES[cell_type]] for row in conn]


def block_cells(
    mesh_points: FloatArray, mesh_cells: tuple[tuple[str, Any], ...] | list[tuple[str, Any]]
) -> BlockCells:
    """Copy the vertices of every cell so that each block owns its points.

    Parameters
    ----------
    mesh_points : (V, 3) float, m
    mesh_cells : sequence of (str, cells)
        meshio cell blocks; concatenated in order they are blocks 0 … N-1.

    Returns
    -------
    BlockCells
    """
    coords = np.asarray(mesh_points, dtype=float)
    out_cells: list[tuple[str, Any]] = []
    sources: list[IntArray] = []
    owners: list[IntArray] = []
    # meshio's VTU writer cannot mix polyhedra with other cells: then all are polyhedra.
    poly = any(t.startswith("polyhedron") for t, _ in mesh_cells)
    start = 0
    block = 0
    for cell_type, cells in mesh_cells:
        if cell_type.startswith("polyhedron"):
            new, src = _polyhedra(cells, start)
            per_cell = np.array([len(np.unique(np.concatenate(c))) for c in new], dtype=np.int64)
        else:
            new, src = _fixed(coords, cell_type, cells, start, reorder=not poly)
            per_cell = np.full(len(new), np.shape(new)[1], dtype=np.int64)
        owners.append(np.repeat(np.arange(block, block + len(new)), per_cell))
        if poly:
            out_cells.append(
                (
                    "polyhedron",
                    new if cell_type.startswith("polyhedron") else _as_polyhedra(cell_type, new),
                )
            )
        else:
            out_cells.append((cell_type, new))
        sources.append(src)
        start += len(src)
        block += len(new)
    src_all = np.concatenate(sources) if sources else np.zeros(0, dtype=np.int64)
    owner = np.concatenate(owners) if owners else np.zeros(0, dtype=np.int64)
    return BlockCells(points=coords[src_all], point_block=owner, cells=out_cells)
