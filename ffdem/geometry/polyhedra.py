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

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import InputError
from .assemble import COPLANAR_TOL, FaceList, assemble_blocks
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


def _cell_runs(fl: Any) -> tuple[tuple[str, Any], ...]:
    """meshio cell blocks: consecutive blocks with the same number of distinct nodes share one."""
    n = int(fl.block.max()) + 1
    seg = np.repeat(np.arange(fl.n_faces), np.diff(fl.offsets))
    distinct = np.bincount(
        np.unique(fl.block[seg] * (int(fl.nodes.max()) + 1) + fl.nodes)
        // (int(fl.nodes.max()) + 1),
        minlength=n,
    )
    starts = np.r_[0, np.flatnonzero(np.diff(distinct)) + 1, n]
    face_off = np.r_[0, np.cumsum(np.bincount(fl.block, minlength=n))]
    cells = []
    for b in range(n):
        fs = range(int(face_off[b]), int(face_off[b + 1]))
        cells.append([fl.nodes[fl.offsets[f] : fl.offsets[f + 1]] for f in fs])
    return tuple(
        (f"polyhedron{distinct[a]}", polyhedron_cells(cells[a:b]))
        for a, b in zip(starts[:-1], starts[1:], strict=True)
    )


def _parse_faces(faces: Any, n_points: int) -> tuple[list[int], IntArray, IntArray]:
    """Validate the nested face lists: (faces per block, face lengths, flat vertex indices)."""
    if isinstance(faces, np.ndarray):
        faces = faces.tolist()
    if isinstance(faces, (str, bytes)) or not isinstance(faces, Sequence):
        raise InputError(
            "faces must be a list over blocks, each a list of faces (sequences of vertex "
            f"indices), got {type(faces).__name__}"
        )
    if len(faces) == 0:
        raise InputError("faces is empty: there are no blocks")
    per_block: list[int] = []
    lengths: list[int] = []
    flat: list[Any] = []
    for b, blk in enumerate(faces):
        if isinstance(blk, np.ndarray):
            blk = blk.tolist()
        if isinstance(blk, (str, bytes)) or not isinstance(blk, Sequence) or len(blk) < 4:
            raise InputError(f"block {b} must be a list of at least 4 faces, got {blk!r:.80}")
        per_block.append(len(blk))
        for f, face in enumerate(blk):
            if isinstance(face, (str, bytes)) or not hasattr(face, "__len__"):
                raise InputError(
                    f"face {f} of block {b} must be a sequence of integer vertex indices, "
                    f"got {face!r:.80}"
                )
            lengths.append(len(face))
            flat.extend(face)
    cnt = np.array(lengths, dtype=np.int64)
    first = np.cumsum([0] + per_block)
    block_of = np.repeat(np.arange(len(per_block)), per_block)

    def name(k: int) -> str:
        b = int(block_of[k])
        return f"face {k - first[b]} of block {b}"

    if cnt.min() < 3:
        k = int(np.argmin(cnt))
        raise InputError(f"{name(k)} has {cnt[k]} vertices; a face needs at least 3")
    seg = np.repeat(np.arange(len(cnt)), cnt)
    try:
        raw = np.array(flat)
        ok = raw.ndim == 1 and (
            np.issubdtype(raw.dtype, np.integer)
            or (np.issubdtype(raw.dtype, np.floating) and np.all(raw == np.round(raw)))
        )
    except (TypeError, ValueError):
        ok = False
    if not ok:
        bad = next(
            k
            for k, v in enumerate(flat)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer))
        )
        raise InputError(
            f"{name(int(seg[bad]))} must be a sequence of integer vertex indices, "
            f"got the entry {flat[bad]!r:.40}"
        )
    idx = raw.astype(np.int64)
    out = (idx < 0) | (idx >= n_points)
    if np.any(out):
        k = int(np.flatnonzero(out)[0])
        raise InputError(
            f"{name(int(seg[k]))} refers to vertex {int(idx[k])}, outside 0 … {n_points - 1}"
        )
    # A repeated vertex within a face: sort (face, index) keys and compare neighbours.
    key = seg * n_points + idx
    srt = np.sort(key)
    rep = srt[1:] == srt[:-1]
    if np.any(rep):
        k = int(srt[1:][rep][0] // n_points)
        verts = idx[seg == k].tolist()
        raise InputError(f"{name(k)} repeats a vertex: {verts}")
    return per_block, cnt, idx


def from_polyhedra(
    vertices: Any,
    faces: Any,
    *,
    planarity_tol: float = 1e-6,
    merge_tol: float = 1e-9,
    coplanar_tol: float = COPLANAR_TOL,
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
    coplanar_tol : float
        Relative tolerance for faces that overlap without matching: normals
        opposite within ``coplanar_tol`` rad, offsets within ``coplanar_tol``
        times the median block size.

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
    try:
        pts = np.array(vertices, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"vertices must be a (P, 3) array of numbers: {exc}") from exc
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"vertices must have shape (P, 3), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        p = int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])
        raise InputError(f"vertex {p} has a non-finite coordinate: {pts[p]}")
    per_block, lengths, flat = _parse_faces(faces, len(pts))
    off = np.zeros(len(lengths) + 1, dtype=np.int64)
    np.cumsum(lengths, out=off[1:])
    block_of = np.repeat(np.arange(len(per_block), dtype=np.int64), per_block)
    first = np.cumsum([0] + per_block)

    def label(f: int) -> str:
        b = int(block_of[f])
        return f"face {f - first[b]} of block {b}"

    fl = FaceList(off, flat, block_of, label)
    return assemble_blocks(
        pts,
        fl,
        len(per_block),
        mesh_cells=_cell_runs(fl),
        planarity_tol=planarity_tol,
        merge_tol=merge_tol,
        coplanar_tol=coplanar_tol,
        what="block",
        closed=True,
    )
