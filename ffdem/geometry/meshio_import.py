"""Block systems from meshio meshes: every 3-D cell is a rigid block.

Faces are matched by their vertex sets: a face that two cells share becomes a
contact, a face of one cell only becomes a boundary face. Cell node orders are
meshio's (VTK's); the local face lists below are ordered so that the right-hand
rule gives the outward normal of a positively oriented cell.
"""

from __future__ import annotations

import logging
import os
from typing import Any

import numpy as np

from ..errors import InputError
from .assemble import COPLANAR_TOL, FaceList, assemble_blocks
from .blocksystem import BlockSystem
from .faces import FloatArray, IntArray
from .polyhedra import polyhedron_cells

_log = logging.getLogger(__name__)

CELL_FACES: dict[str, list[tuple[int, ...]]] = {
    "tetra": [(0, 2, 1), (0, 1, 3), (1, 2, 3), (0, 3, 2)],
    "hexahedron": [
        (0, 3, 2, 1),
        (4, 5, 6, 7),
        (0, 1, 5, 4),
        (1, 2, 6, 5),
        (2, 3, 7, 6),
        (3, 0, 4, 7),
    ],
    # meshio's (VTK's and Gmsh's) wedge: (0, 1, 2) is counter-clockwise seen from (3, 4, 5).
    "wedge": [(0, 2, 1), (3, 4, 5), (0, 1, 4, 3), (1, 2, 5, 4), (2, 0, 3, 5)],
    "pyramid": [(0, 3, 2, 1), (0, 1, 4), (1, 2, 4), (2, 3, 4), (3, 0, 4)],
}
_IGNORED = {"vertex", "line", "line3", "triangle", "quad", "triangle6", "quad8", "quad9", "polygon"}
#: Columns that put a hexahedron numbered the mirrored way (bottom quad clockwise seen
#: from the top one, as a mirrored mesh gives it) into VTK's order.
HEX_MIRROR = [0, 3, 2, 1, 4, 7, 6, 5]
#: scikit-fem's own node order of ``MeshHex.t`` in VTK's (``skfem.io.meshio``'s mapping).
SKFEM_HEX_TO_VTK = [0, 3, 6, 2, 1, 5, 7, 4]


def _hex_volumes(points: FloatArray, conn: IntArray) -> FloatArray:
    """Signed volumes (m³) of hexahedra read in VTK's node order.

    Each face is split into four triangles about its vertex mean (so a warped face
    counts too); positive for the right-handed order, negative for the mirrored one.
    """
    x = points[conn]
    x = x - x.mean(axis=1, keepdims=True)
    vol = np.zeros(len(conn))
    for local in CELL_FACES["hexahedron"]:
        q = x[:, list(local)]
        c = q.mean(axis=1)
        for k in range(4):
            vol += np.einsum("ij,ij->i", c, np.cross(q[:, k], q[:, (k + 1) % 4]))
    return vol / 6.0


def _orient_hexahedra(points: FloatArray, conn: IntArray, bi: int) -> IntArray:
    """``conn`` renumbered right-handed (VTK's order) when it is mirrored throughout.

    A hexahedron of negative volume is the mirror image of a valid one: reversing
    its bottom and top quads (:data:`HEX_MIRROR`) makes it positive, with the same
    faces. A cell block numbered that way throughout (a mesh generator's convention,
    a mirrored mesh) is renumbered; a block where only some cells are mirrored is
    left as it is, for the volume check to refuse those cells (a tangled or
    corrupted mesh). Cells of zero volume are refused there too; when such a cell
    is valid in scikit-fem's own node order the error says so here.
    """
    x = points[conn]
    size = np.ptp(x, axis=1).max(axis=1)
    vol = _hex_volumes(points, conn)
    tiny = 1e-12 * size**3
    flat = ~(np.abs(vol) > tiny)
    if np.any(flat):
        c = int(np.flatnonzero(flat)[0])
        if _hex_volumes(points, conn[c : c + 1, SKFEM_HEX_TO_VTK])[0] > tiny[c]:
            raise InputError(
                f"hexahedron {c} of cell block {bi} is not in VTK's node order (its faces "
                "cross), but it is valid in scikit-fem's own MeshHex.t order: convert with "
                "skfem.io.meshio.to_meshio(mesh), or reorder the columns with "
                f"cells[:, {SKFEM_HEX_TO_VTK}]"
            )
    if not np.all(vol < -tiny):
        return conn
    _log.info(
        "from_meshio: the %d hexahedra of cell block %d are numbered the mirrored way "
        "(negative volume); renumbered to VTK's order",
        len(conn),
        bi,
    )
    return conn[:, HEX_MIRROR]


def _read(mesh_or_path: Any) -> Any:
    """The meshio mesh, read from a path if one is given."""
    if isinstance(mesh_or_path, (str, os.PathLike)):
        import meshio

        if not os.path.isfile(mesh_or_path):
            raise InputError(f"mesh file {os.fspath(mesh_or_path)!r} does not exist")
        try:
            return meshio.read(mesh_or_path)
        # meshio raises many kinds (ReadError, KeyError, ...) and its VTU reader even
        # calls sys.exit on a corrupt file.
        except (Exception, SystemExit) as exc:
            raise InputError(
                f"mesh file {os.fspath(mesh_or_path)!r} cannot be read by meshio: {exc}"
            ) from exc
    if not (hasattr(mesh_or_path, "points") and hasattr(mesh_or_path, "cells")):
        raise InputError(
            "mesh_or_path must be a meshio.Mesh or a path to a mesh file, got "
            f"{type(mesh_or_path).__name__}"
        )
    return mesh_or_path


def _conn(data: Any, ctype: str, bi: int) -> IntArray:
    conn = np.asarray(data)
    nv = max(max(f) for f in CELL_FACES[ctype]) + 1
    integral = np.issubdtype(conn.dtype, np.integer) or (
        np.issubdtype(conn.dtype, np.floating) and np.all(conn == np.round(conn))
    )
    if conn.ndim != 2 or conn.shape[1] != nv or not integral:
        raise InputError(
            f"cell block {bi} ({ctype}) must be integer connectivity of shape (n, {nv}), "
            f"got {conn.dtype} {conn.shape}"
        )
    return conn.astype(np.int64)


def _face_list(blocks_cells: list[tuple[str, Any, int]]) -> tuple[FaceList, int, bool]:
    """All faces of all cells: for template cells in the order cell block, local face, cell."""
    chunks_len: list[IntArray] = []
    chunks_nodes: list[IntArray] = []
    chunks_cell: list[IntArray] = []
    start = 0
    has_poly = False
    for ctype, conn, _ in blocks_cells:
        cid = start + np.arange(len(conn))
        if ctype.startswith("polyhedron"):
            has_poly = True
            for k, cell in enumerate(conn):
                for f in cell:
                    f = np.asarray(f, dtype=np.int64).ravel()
                    chunks_len.append(np.array([len(f)]))
                    chunks_nodes.append(f)
                    chunks_cell.append(cid[k : k + 1])
        else:
            for local in CELL_FACES[ctype]:
                chunks_len.append(np.full(len(conn), len(local)))
                chunks_nodes.append(conn[:, list(local)].ravel())
                chunks_cell.append(cid)
        start += len(conn)
    lengths = np.concatenate(chunks_len)
    flat_off = np.zeros(len(lengths) + 1, dtype=np.int64)
    np.cumsum(lengths, out=flat_off[1:])
    flat_nodes = np.concatenate(chunks_nodes)
    face_cell = np.concatenate(chunks_cell)

    def label(f: int) -> str:
        verts = flat_nodes[flat_off[f] : flat_off[f + 1]].tolist()
        return f"face of cell {face_cell[f]} with vertices {verts}"

    if lengths.min() < 3:
        f = int(np.argmin(lengths))
        raise InputError(f"{label(f)} has {lengths[f]} vertices; a face needs at least 3")
    return FaceList(flat_off, flat_nodes, face_cell, label), start, has_poly


def from_meshio(
    mesh_or_path: Any,
    *,
    planarity_tol: float = 1e-6,
    merge_tol: float = 1e-9,
    coplanar_tol: float = COPLANAR_TOL,
) -> BlockSystem:
    """Build a :class:`BlockSystem` from a meshio mesh or a mesh file.

    Parameters
    ----------
    mesh_or_path : meshio.Mesh or path-like
        Supported 3-D cells: ``tetra``, ``hexahedron``, ``wedge`` and ``pyramid``
        (linear). Lower-dimensional cells are ignored. Blocks are numbered in
        the order of the 3-D cell blocks.
    planarity_tol : float
        Largest vertex distance from a face's plane, relative to sqrt(face area).
    merge_tol : float
        Points closer than ``merge_tol`` times the mesh size count as one when
        faces are matched, so meshes that give each block its own nodes get
        their contacts. 0 matches by point index only.
    coplanar_tol : float
        Faces that do not match vertex for vertex but lie in one plane (normals
        opposite within ``coplanar_tol`` rad, offsets within ``coplanar_tol``
        times the median block size), facing each other and overlapping,
        become a contact over their common area (a non-conforming mesh).

    Returns
    -------
    BlockSystem
        With ``cell_data`` (3-D cells only) and ``cell_sets`` carried over as groups.
        A cell block of hexahedra all numbered the mirrored way (negative volume in
        VTK's order, e.g. a mirrored mesh) is renumbered, and ``mesh_cells`` hold
        the VTK order; other inverted cells are refused.

    Raises
    ------
    InputError
        For non-finite coordinates, an unsupported 3-D cell type, cells of zero
        or negative volume (degenerate or inverted; a block of hexahedra mirrored
        throughout is renumbered instead, see above), cells with coincident
        vertices, non-planar faces, faces shared by more than two cells,
        cells that overlap, a cell block with no cells, an argument that is not
        a mesh, a file that cannot be read, and meshes with no 3-D cells.
    """
    mesh = _read(mesh_or_path)
    points = np.asarray(mesh.points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise InputError(f"mesh points must be (n, 3), got shape {points.shape}")
    if points.shape[1] == 2:
        raise InputError("mesh points are 2-D; blocks need 3-D coordinates")

    blocks_cells: list[tuple[str, Any, int]] = []
    for bi, cb in enumerate(mesh.cells):
        if cb.type in CELL_FACES or cb.type.startswith("polyhedron"):
            if len(cb.data) == 0:
                raise InputError(f"cell block {bi} ({cb.type}) has no cells")
            data = cb.data if cb.type.startswith("polyhedron") else _conn(cb.data, cb.type, bi)
            blocks_cells.append((cb.type, data, bi))
        elif cb.type not in _IGNORED:
            raise InputError(f"cell block {bi} has unsupported cell type {cb.type!r}")
    if not blocks_cells:
        raise InputError(
            "the mesh has no 3-D cells (tetra, hexahedron, wedge, pyramid or polyhedron)"
        )
    for k, (ctype, conn, bi) in enumerate(blocks_cells):
        # Bad indices and coordinates are refused below, naming the point.
        if ctype == "hexahedron" and conn.min() >= 0 and conn.max() < len(points):
            if np.isfinite(points[conn]).all():
                blocks_cells[k] = (ctype, _orient_hexahedra(points, conn, bi), bi)
    faces, n_cells, has_poly = _face_list(blocks_cells)
    used = np.unique(faces.nodes)
    if used.min() < 0 or used.max() >= len(points):
        raise InputError("a cell refers to a point index outside the point array")
    finite = np.isfinite(points[used]).all(axis=1)
    if not finite.all():
        p = int(used[np.flatnonzero(~finite)[0]])
        raise InputError(f"mesh point {p} has a non-finite coordinate: {points[p]}")
    offsets = np.cumsum([0] + [len(c) for _, c, _ in blocks_cells])

    def check(rep: IntArray) -> None:
        """Merging must not collapse a cell: coincident vertices of one cell are an error."""
        scale = np.ptp(points[used] - points[used].min(axis=0), axis=0).max()
        for ctype, conn, _ in blocks_cells:
            if ctype.startswith("polyhedron"):
                continue
            srt = np.sort(rep[conn], axis=1)
            dup = np.any(srt[:, 1:] == srt[:, :-1], axis=1)
            if np.any(dup):
                c = int(np.flatnonzero(dup)[0])
                raise InputError(
                    f"{ctype} cell {c} of its block has coincident vertices {conn[c].tolist()} "
                    f"(within merge_tol × mesh size = {merge_tol * scale:.3g} m)"
                )

    cell_data: dict[str, np.ndarray] = {}
    for name, arrays in getattr(mesh, "cell_data", {}).items():
        parts = [np.asarray(arrays[bi]) for _, _, bi in blocks_cells]
        if all(p.shape[:1] == (len(c),) for p, (_, c, _) in zip(parts, blocks_cells, strict=True)):
            cell_data[name] = np.concatenate(parts)
    cell_sets: dict[str, IntArray] = {}
    for name, sets in getattr(mesh, "cell_sets", {}).items():
        ids = [
            off + np.asarray(sets[bi], dtype=np.int64)
            for (_, _, bi), off in zip(blocks_cells, offsets[:-1], strict=True)
            if bi < len(sets) and sets[bi] is not None
        ]
        if ids:
            cell_sets[name] = np.concatenate(ids)

    return assemble_blocks(
        points,
        faces,
        n_cells,
        mesh_cells=tuple(
            (t, polyhedron_cells(c) if t.startswith("polyhedron") else c)
            for t, c, _ in blocks_cells
        ),
        planarity_tol=planarity_tol,
        merge_tol=merge_tol,
        coplanar_tol=coplanar_tol,
        what="cell",
        closed=has_poly,
        check=check,
        cell_data=cell_data,
        cell_sets=cell_sets,
    )
