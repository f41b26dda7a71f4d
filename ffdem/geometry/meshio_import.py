"""Block systems from meshio meshes: every 3-D cell is a rigid block.

Faces are matched by their vertex sets: a face that two cells share becomes a
contact, a face of one cell only becomes a boundary face. Cell node orders are
meshio's (VTK's); the local face lists below are ordered so that the right-hand
rule gives the outward normal of a positively oriented cell.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ..errors import InputError
from .blocksystem import BlockSystem, make_block_system
from .conformity import find_overlapping_faces, merge_coincident_points
from .faces import FloatArray, IntArray, build_faces, ranges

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
    "wedge": [(0, 1, 2), (3, 5, 4), (0, 3, 4, 1), (1, 4, 5, 2), (2, 5, 3, 0)],
    "pyramid": [(0, 3, 2, 1), (0, 1, 4), (1, 2, 4), (2, 3, 4), (3, 0, 4)],
}
_IGNORED = {"vertex", "line", "line3", "triangle", "quad", "triangle6", "quad8", "quad9", "polygon"}


def _volume_centroid(
    points: FloatArray, face_nodes: list[IntArray], face_cell: list[IntArray], n_cells: int
) -> tuple[FloatArray, FloatArray]:
    """Volume and centroid of each cell from tetrahedra on its outward face fans."""
    ref = np.zeros((n_cells, 3))
    cnt = np.zeros(n_cells)
    for nodes, cell in zip(face_nodes, face_cell, strict=True):
        np.add.at(ref, cell, points[nodes].sum(axis=1))
        np.add.at(cnt, cell, nodes.shape[1])
    ref /= cnt[:, None]
    vol = np.zeros(n_cells)
    mom = np.zeros((n_cells, 3))
    for nodes, cell in zip(face_nodes, face_cell, strict=True):
        P = points[nodes]
        m = P.mean(axis=1)
        r = ref[cell]
        for i in range(nodes.shape[1]):
            a, b = P[:, i], P[:, (i + 1) % nodes.shape[1]]
            v = np.einsum("fd,fd->f", np.cross(a - r, b - r), m - r) / 6.0
            vol += np.bincount(cell, weights=v, minlength=n_cells)
            c = (r + a + b + m) / 4.0
            mom += np.stack(
                [np.bincount(cell, weights=v * c[:, d], minlength=n_cells) for d in range(3)], 1
            )
    return vol, mom / np.where(vol == 0, 1.0, vol)[:, None]


def _area_vectors(points: FloatArray, face_nodes: list[IntArray]) -> FloatArray:
    """Newell area vectors of all local faces, in the concatenated order, (n_faces, 3)."""
    out = []
    for nodes in face_nodes:
        P = points[nodes]
        out.append(0.5 * np.cross(P, np.roll(P, -1, axis=1)).sum(axis=1))
    return np.concatenate(out)


def from_meshio(
    mesh_or_path: Any, *, planarity_tol: float = 1e-6, merge_tol: float = 1e-9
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

    Returns
    -------
    BlockSystem
        With ``cell_data`` (3-D cells only) and ``cell_sets`` carried over as groups.

    Raises
    ------
    InputError
        For non-finite coordinates, an unsupported 3-D cell type, cells of zero
        or negative volume (degenerate or inverted), cells with coincident
        vertices, non-planar faces, faces shared by more than two cells,
        unmatched faces (a boundary face overlapping another one with the
        opposite normal: a non-conforming interface) and meshes with no 3-D cells.
    """
    import meshio

    mesh = mesh_or_path
    if isinstance(mesh_or_path, (str, os.PathLike)):
        mesh = meshio.read(mesh_or_path)
    points = np.asarray(mesh.points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise InputError(f"mesh points must be (n, 3), got shape {points.shape}")
    if points.shape[1] == 2:
        raise InputError("mesh points are 2-D; blocks need 3-D coordinates")

    blocks_cells: list[tuple[str, IntArray, int]] = []
    for bi, cb in enumerate(mesh.cells):
        if cb.type in CELL_FACES:
            blocks_cells.append((cb.type, np.asarray(cb.data, dtype=np.int64), bi))
        elif cb.type not in _IGNORED:
            raise InputError(f"cell block {bi} has unsupported cell type {cb.type!r}")
    if not blocks_cells:
        raise InputError("the mesh has no 3-D cells (tetra, hexahedron, wedge or pyramid)")

    used = np.unique(np.concatenate([c.ravel() for _, c, _ in blocks_cells]))
    if used.min() < 0 or used.max() >= len(points):
        raise InputError("a cell refers to a point index outside the point array")
    finite = np.isfinite(points[used]).all(axis=1)
    if not finite.all():
        p = int(used[np.flatnonzero(~finite)[0]])
        raise InputError(f"mesh point {p} has a non-finite coordinate: {points[p]}")

    # Every local face of every cell, grouped by vertex count.
    offsets = np.cumsum([0] + [len(c) for _, c, _ in blocks_cells])
    n_cells = int(offsets[-1])
    face_nodes: list[IntArray] = []
    face_cell: list[IntArray] = []
    for (ctype, conn, _), off in zip(blocks_cells, offsets[:-1], strict=True):
        cid = off + np.arange(len(conn))
        for local in CELL_FACES[ctype]:
            face_nodes.append(conn[:, list(local)])
            face_cell.append(cid)
    vol, cen = _volume_centroid(points, face_nodes, face_cell, n_cells)
    scale = np.ptp(points[used], axis=0).max()
    # Degeneracy is judged against each cell's own size, not the mesh's.
    cell_size = np.concatenate(
        [np.ptp(points[conn], axis=1).max(axis=1) for _, conn, _ in blocks_cells]
    )
    bad = vol <= 1e-12 * cell_size**3
    if np.any(bad):
        c = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"cell {c} has non-positive volume {vol[c]:.3g} m³ (degenerate or inverted node order)"
        )

    rep = merge_coincident_points(points, used, merge_tol * scale)
    for ctype, conn, _ in blocks_cells:
        srt = np.sort(rep[conn], axis=1)
        dup = np.any(srt[:, 1:] == srt[:, :-1], axis=1)
        if np.any(dup):
            c = int(np.flatnonzero(dup)[0])
            raise InputError(
                f"{ctype} cell {c} of its block has coincident vertices {conn[c].tolist()} "
                f"(within merge_tol × mesh size = {merge_tol * scale:.3g} m)"
            )

    # Match faces across cells by their sorted (merged) vertex sets, padded with -1.
    width = max(f.shape[1] for f in face_nodes)
    keys = np.concatenate(
        [
            np.pad(np.sort(rep[f], axis=1), ((0, 0), (0, width - f.shape[1])), constant_values=-1)
            for f in face_nodes
        ]
    )
    all_cell = np.concatenate(face_cell)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    if counts.max(initial=0) > 2:
        g = int(np.flatnonzero(counts > 2)[0])
        members = np.flatnonzero(inverse == g)
        nodes = keys[members[0]][keys[members[0]] >= 0]
        raise InputError(
            f"face with vertices {nodes.tolist()} is shared by {counts[g]} cells "
            f"{all_cell[members].tolist()}; a face may join at most two cells"
        )
    # Sort the local faces by group; in each shared pair the first is the owner.
    order = np.argsort(inverse, kind="stable")
    grp = inverse[order]
    first = np.r_[True, grp[1:] != grp[:-1]]
    starts = order[first]
    shared = counts[grp[first]] == 2
    owner = starts[shared]
    other = order[np.flatnonzero(first)[shared] + 1]
    single = starts[~shared]
    # The two cells must lie on opposite sides of a shared face (else cells overlap).
    av = _area_vectors(points, face_nodes)
    same_side = np.einsum("kd,kd->k", av[owner], av[other]) >= 0
    if np.any(same_side):
        k = int(np.flatnonzero(same_side)[0])
        raise InputError(
            f"cells {all_cell[owner[k]]} and {all_cell[other[k]]} share the face with vertices "
            f"{np.sort(keys[owner[k]][keys[owner[k]] >= 0]).tolist()} but lie on the same side "
            "of it: the cells overlap (duplicated or folded cells)"
        )
    # Canonical orientation: the lower-numbered cell owns the face (pairs[:, 0] < pairs[:, 1]).
    swap = all_cell[owner] > all_cell[other]
    owner[swap], other[swap] = other[swap], owner[swap]

    lengths = np.concatenate([np.full(len(f), f.shape[1]) for f in face_nodes])
    flat_off = np.zeros(len(lengths) + 1, dtype=np.int64)
    np.cumsum(lengths, out=flat_off[1:])
    flat_nodes = np.concatenate([f.ravel() for f in face_nodes])

    def faceset(ids: IntArray, what: str, rule: str) -> Any:
        off = np.zeros(len(ids) + 1, dtype=np.int64)
        np.cumsum(lengths[ids], out=off[1:])
        nodes = flat_nodes[ranges(flat_off, ids)]

        def label(f: int) -> str:
            i = ids[f]
            verts = flat_nodes[flat_off[i] : flat_off[i + 1]].tolist()
            return f"{what} face of cell {all_cell[i]} with vertices {verts}"

        return build_faces(off, points[nodes], planarity_tol=planarity_tol, labels=label, rule=rule)

    # Contacts get edge points (hinges can form there); boundary faces carry only
    # traction loads, integrated at interior points as before.
    cfaces = faceset(owner, "contact", "lobatto")
    bfaces = faceset(single, "boundary", "gauss")
    overlaps = find_overlapping_faces(bfaces)
    if overlaps:
        a, b = overlaps[0]
        raise InputError(
            f"unmatched faces: boundary face of cell {all_cell[single[a]]} overlaps boundary "
            f"face of cell {all_cell[single[b]]} with the opposite normal ({len(overlaps)} such "
            "pair(s)); the mesh is non-conforming there (hanging nodes or split faces), so the "
            "cells would not be connected. Make the interface conforming."
        )
    pairs = np.stack([all_cell[owner], all_cell[other]], axis=1)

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

    return make_block_system(
        centroids=cen,
        volumes=vol,
        contact_faces=cfaces,
        pairs=pairs,
        boundary_faces=bfaces,
        boundary_blocks=all_cell[single],
        mesh_points=points,
        mesh_cells=tuple((t, c) for t, c, _ in blocks_cells),
        cell_data=cell_data,
        cell_sets=cell_sets,
    )
