"""The part of a block system made of some of its blocks: what a rank keeps of a serial geometry.

:func:`subsystem_fields` takes the blocks ``keep`` (a rank's owned blocks and
its halo) out of a :class:`~ffdem.geometry.BlockSystem`, with every contact
between two kept blocks, every boundary face of a kept block, the cells that
draw them (and only the vertices those cells use), the model-local positions,
cell data and named sets, all renumbered to the kept blocks. Contacts between
a kept block and a dropped one are dropped; one halo layer around the owned
blocks keeps every contact of an owned block.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..geometry import BlockSystem
from ..geometry.blocksystem import Boundary, Contacts, LocalGeometry
from ..geometry.faces import FaceSet, IntArray, ranges


def subset_faces(fs: FaceSet, idx: IntArray) -> dict[str, Any]:
    """The :class:`~ffdem.geometry.faces.FaceSet` fields of the faces ``idx``, renumbered."""
    idx = np.asarray(idx, dtype=np.int64)
    v = ranges(fs.vertex_offsets, idx)
    q = ranges(fs.qp_offsets, idx)
    nv = fs.vertex_offsets[idx + 1] - fs.vertex_offsets[idx]
    nq = fs.qp_offsets[idx + 1] - fs.qp_offsets[idx]
    return {
        "vertex_offsets": np.r_[0, np.cumsum(nv)].astype(np.int64),
        "vertex_coords": fs.vertex_coords[v],
        "areas": fs.areas[idx],
        "centroids": fs.centroids[idx],
        "normals": fs.normals[idx],
        "tangents": fs.tangents[idx],
        "bitangents": fs.bitangents[idx],
        "qp_offsets": np.r_[0, np.cumsum(nq)].astype(np.int64),
        "qp_points": fs.qp_points[q],
        "qp_weights": fs.qp_weights[q],
        "qp_face": np.repeat(np.arange(len(idx)), nq).astype(np.int64),
    }


def _cells(system: BlockSystem, keep: IntArray) -> tuple[Any, tuple[tuple[str, Any], ...]]:
    """Mesh points used by the cells of ``keep``, and those cells renumbered to them."""
    picked: list[tuple[str, Any]] = []
    start = 0
    for cell_type, cells in system.mesh_cells:
        k = len(cells)
        sel = keep[(keep >= start) & (keep < start + k)] - start
        if isinstance(cells, np.ndarray):
            picked.append((cell_type, cells[sel]))
        else:  # polyhedra: a tuple over cells of tuples of face arrays
            picked.append((cell_type, tuple(cells[i] for i in sel)))
        start += k
    used_parts = [
        c.ravel() if isinstance(c, np.ndarray) else np.concatenate([f for cell in c for f in cell])
        for _, c in picked
        if len(c)
    ]
    used = np.unique(np.concatenate(used_parts)) if used_parts else np.zeros(0, dtype=np.int64)
    new = np.full(len(system.mesh_points), -1, dtype=np.int64)
    new[used] = np.arange(len(used))
    out: list[tuple[str, Any]] = []
    for cell_type, c in picked:
        if isinstance(c, np.ndarray):
            out.append((cell_type, new[c]))
        else:
            out.append((cell_type, tuple(tuple(new[np.asarray(f)] for f in cell) for cell in c)))
    return system.mesh_points[used], tuple(out)


def subsystem_fields(system: BlockSystem, keep: IntArray) -> dict[str, Any]:
    """The :class:`~ffdem.geometry.BlockSystem` fields of the blocks ``keep`` (ascending).

    Block ``keep[i]`` of ``system`` becomes block ``i``.
    """
    keep = np.asarray(keep, dtype=np.int64)
    pos = np.full(system.n_blocks, -1, dtype=np.int64)
    pos[keep] = np.arange(len(keep))
    c, b = system.contacts, system.boundary
    ci = np.flatnonzero((pos[c.pairs[:, 0]] >= 0) & (pos[c.pairs[:, 1]] >= 0))
    bi = np.flatnonzero(pos[b.blocks] >= 0)
    loc = system.local
    local: LocalGeometry | None = None
    if system.local_geometry is not None:  # else the piece's local positions are its global ones
        local = LocalGeometry(
            loc.origin.copy(),
            loc.centroids[keep],
            loc.contact_centroids[ci],
            loc.contact_qp[ranges(c.qp_offsets, ci)],
            loc.boundary_qp[ranges(b.qp_offsets, bi)],
        )
    points, cells = _cells(system, keep)
    sets = {}
    for name, arr in system.cell_sets.items():
        p = pos[np.asarray(arr, dtype=np.int64)]
        sets[name] = np.sort(p[p >= 0])
    fields = {f.name: getattr(system, f.name) for f in dataclasses.fields(BlockSystem)}
    fields.update(
        centroids=system.centroids[keep],
        volumes=system.volumes[keep],
        contacts=Contacts(**subset_faces(c, ci), pairs=pos[c.pairs[ci]]),
        boundary=Boundary(**subset_faces(b, bi), blocks=pos[b.blocks[bi]]),
        mesh_points=points,
        mesh_cells=cells,
        cell_data={k: np.asarray(v)[keep] for k, v in system.cell_data.items()},
        cell_sets=sets,
        contact_data={k: np.asarray(v)[ci] for k, v in system.contact_data.items()},
        local_geometry=local,
    )
    return fields
