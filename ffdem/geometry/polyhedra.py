"""Block systems from polyhedra given by vertices and faces.

A block is a closed polyhedron with planar faces, convex or not (no
self-intersection). Each face is a sequence of vertex indices ordered
counter-clockwise seen from outside the block, so the right-hand rule gives
the outward normal. Blocks may share vertex indices or carry their own copies
of coincident points; faces that match vertex for vertex become contacts as in
a conforming mesh, and faces that overlap without matching become contacts
over their common area (see ``docs/geometry.md``).

For output, blocks are drawn as meshio ``polyhedron`` cells: see
:func:`polyhedron_cells`.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import InputError
from .blocksystem import BlockSystem
from .faces import IntArray


def polyhedron_cells(cells: Sequence[Sequence[Any]]) -> tuple[tuple[IntArray, ...], ...]:
    """meshio's polyhedron cell data: per cell, a tuple of read-only (k,) int face arrays.

    This is the form meshio writes as VTU polyhedron cells (``meshio.write``
    with a cell block of type ``"polyhedron<n>"``, n the number of distinct
    nodes of its cells).
    """
    out = []
    for cell in cells:
        faces = []
        for f in cell:
            a = np.array(f, dtype=np.int64).ravel()
            a.setflags(write=False)
            faces.append(a)
        out.append(tuple(faces))
    return tuple(out)


def _cell_runs(faces: list[list[IntArray]]) -> tuple[tuple[str, Any], ...]:
    """Consecutive blocks with the same number of distinct nodes share a cell block."""
    runs: list[tuple[str, list[list[IntArray]]]] = []
    for blk in faces:
        key = f"polyhedron{np.unique(np.concatenate(blk)).size}"
        if not runs or runs[-1][0] != key:
            runs.append((key, []))
        runs[-1][1].append(blk)
    return tuple((k, polyhedron_cells(c)) for k, c in runs)


def _parse_faces(faces: Any, n_points: int) -> list[list[IntArray]]:
    if isinstance(faces, (str, bytes)) or not isinstance(faces, Sequence):
        raise InputError(
            "faces must be a list over blocks, each a list of faces (sequences of vertex "
            f"indices), got {type(faces).__name__}"
        )
    if len(faces) == 0:
        raise InputError("faces is empty: there are no blocks")
    out: list[list[IntArray]] = []
    for b, blk in enumerate(faces):
        if isinstance(blk, (str, bytes)) or not isinstance(blk, Sequence) or len(blk) < 4:
            raise InputError(f"block {b} must be a list of at least 4 faces, got {blk!r:.80}")
        lst = []
        for f, face in enumerate(blk):
            try:
                idx = np.array([operator.index(v) for v in face], dtype=np.int64)
            except TypeError as exc:
                raise InputError(
                    f"face {f} of block {b} must be a sequence of integer vertex indices, "
                    f"got {face!r:.80}"
                ) from exc
            if len(idx) < 3:
                raise InputError(f"face {f} of block {b} has {len(idx)} vertices; needs >= 3")
            if idx.min() < 0 or idx.max() >= n_points:
                raise InputError(
                    f"face {f} of block {b} refers to vertex {int(idx.max())} or "
                    f"{int(idx.min())}, outside 0 … {n_points - 1}"
                )
            if len(np.unique(idx)) != len(idx):
                raise InputError(f"face {f} of block {b} repeats a vertex: {idx.tolist()}")
            lst.append(idx)
        out.append(lst)
    return out


def from_polyhedra(
    vertices: Any,
    faces: Any,
    *,
    planarity_tol: float = 1e-6,
    merge_tol: float = 1e-9,
    coplanar_tol: float | None = None,
) -> BlockSystem:
    """Build a :class:`BlockSystem` from polyhedral blocks.

    Parameters
    ----------
    vertices : (P, 3) float, m
    faces : list over blocks of lists of faces
        ``faces[b][f]`` is a sequence of indices into ``vertices``, ordered
        counter-clockwise seen from outside block ``b``.
    planarity_tol : float
        Largest vertex distance from a face's plane, relative to sqrt(face area).
    merge_tol : float
        Points closer than ``merge_tol`` times the model size count as one
        when faces are matched and surfaces are checked for closure.
    coplanar_tol : float, optional
        Relative tolerance for faces that overlap without matching (default
        ``1e-6``): normals opposite within ``coplanar_tol`` rad, offsets within
        ``coplanar_tol`` times the median block size.

    Returns
    -------
    BlockSystem
        Block ``b`` is ``faces[b]``; ``mesh_cells`` holds meshio polyhedron
        cells (see :func:`polyhedron_cells`).

    Raises
    ------
    InputError
        Naming the block and face, for vertices that are not a finite (P, 3)
        array, faces that are not lists of valid indices, a face with a
        repeated vertex, a non-planar or zero-area face, an open surface, faces
        oriented inconsistently, a block whose faces run clockwise seen from
        outside (negative volume) or of zero volume, a face shared by more than
        two blocks, and blocks that overlap.
    """
    from .assemble import COPLANAR_TOL, FaceList, assemble_blocks

    try:
        pts = np.array(vertices, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"vertices must be a (P, 3) array of numbers: {exc}") from exc
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"vertices must have shape (P, 3), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        p = int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])
        raise InputError(f"vertex {p} has a non-finite coordinate: {pts[p]}")
    blocks = _parse_faces(faces, len(pts))
    per_block = [len(b) for b in blocks]
    flat = [f for b in blocks for f in b]
    lengths = np.array([len(f) for f in flat], dtype=np.int64)
    off = np.zeros(len(flat) + 1, dtype=np.int64)
    np.cumsum(lengths, out=off[1:])
    block_of = np.repeat(np.arange(len(blocks), dtype=np.int64), per_block)
    first = np.cumsum([0] + per_block)

    def label(f: int) -> str:
        b = int(block_of[f])
        return f"face {f - first[b]} of block {b}"

    fl = FaceList(off, np.concatenate(flat), block_of, label)
    return assemble_blocks(
        pts,
        fl,
        len(blocks),
        mesh_cells=_cell_runs(blocks),
        planarity_tol=planarity_tol,
        merge_tol=merge_tol,
        coplanar_tol=COPLANAR_TOL if coplanar_tol is None else float(coplanar_tol),
        what="block",
        closed=True,
    )
