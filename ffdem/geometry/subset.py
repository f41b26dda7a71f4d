"""The block system of a subset of blocks: what an excavation leaves.

:func:`subset_system` is a pure function of a :class:`BlockSystem` and a mask
of the blocks to keep. It builds a new (immutable) system:

- the kept blocks, renumbered in their old order;
- the contacts between two kept blocks, in their old order, each with its
  quadrature points as they were (same points, weights and frame);
- the boundary faces of the kept blocks, in their old order, followed by the
  *exposed* faces: every contact between a kept and a removed block becomes a
  boundary face of the kept block, in the order of the contacts. Where the
  kept block is ``pairs[c, 0]`` the face is the contact face itself (its
  normal already points out of that block); where it is ``pairs[c, 1]`` the
  face is turned over: vertices in reverse order, normal and bitangent
  negated, the same tangent, points and weights.

The :class:`Subset` it returns holds the maps from the old numbering to the
new one (blocks, contacts, contact points, boundary faces), which a stage
uses to carry a state over (:mod:`ffdem.analyses.stages`), and
:func:`severed_loads` gives the forces that tractions at the severed contacts'
points exert on the kept blocks.

Mesh vertices are kept as they are (a stage draws only its own cells, and its
length scale stays that of the whole model); the cells of removed blocks are
dropped. ``cell_data`` and ``contact_data`` are taken at the kept rows,
``cell_sets`` renumbered (removed blocks leave them), and
``cell_data["original_block_id"]`` records every block's index in the first
system of a sequence of subsets, so that output of successive stages can be
matched block by block.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from .blocksystem import BlockSystem, Boundary, Contacts, LocalGeometry
from .faces import FaceSet, FloatArray, IntArray, ranges

#: The ``cell_data`` entry that names each block's index before any excavation.
ORIGINAL_ID = "original_block_id"


@dataclass(frozen=True, eq=False)
class Subset:
    """How a sub-system's numbering relates to its parent's.

    Attributes
    ----------
    blocks : (n,) int
        Old index of every new block (ascending).
    block_map : (N,) int
        New index of every old block, -1 for a removed one.
    contacts : (m,) int
        Old index of every new contact (ascending).
    contact_map : (M,) int
        New index of every old contact, -1 for a dropped one.
    points : (q,) int
        Old index of every new contact point.
    point_map : (Q,) int
        New index of every old contact point, -1 for a dropped one.
    severed : (s,) int
        Old contacts between a kept and a removed block, ascending.
    severed_side : (s,) int
        0 where the kept block is ``pairs[c, 0]``, 1 where it is ``pairs[c, 1]``.
    boundary : (f,) int
        Old index of every new boundary face that was a boundary face already.
    exposed : (s,) int
        New boundary-face index of each severed contact (the excavation surface).
    """

    blocks: IntArray
    block_map: IntArray
    contacts: IntArray
    contact_map: IntArray
    points: IntArray
    point_map: IntArray
    severed: IntArray
    severed_side: IntArray
    boundary: IntArray
    exposed: IntArray

    def __post_init__(self) -> None:
        for f in self.__dataclass_fields__:
            getattr(self, f).setflags(write=False)

    @property
    def removed(self) -> IntArray:
        """Old indices of the removed blocks."""
        return np.flatnonzero(self.block_map < 0)


def _take(fs: FaceSet, idx: IntArray, flip: np.ndarray | None = None) -> dict[str, Any]:
    """The :class:`FaceSet` fields of faces ``idx`` of ``fs``; ``flip``: turned over."""
    idx = np.asarray(idx, dtype=np.int64)
    nv = np.diff(fs.vertex_offsets)[idx]
    nq = np.diff(fs.qp_offsets)[idx]
    vsel = ranges(fs.vertex_offsets, idx)
    normals = fs.normals[idx].copy()
    bitangents = fs.bitangents[idx].copy()
    if flip is not None and flip.any():
        # Reverse each flipped face's vertex ring: counter-clockwise about -n.
        start = np.repeat(np.cumsum(nv) - nv, nv)  # where each vertex's face begins
        at = np.arange(len(vsel))
        mirrored = 2 * start + np.repeat(nv, nv) - 1 - at
        vsel = vsel[np.where(np.repeat(flip, nv), mirrored, at)]
        normals[flip] *= -1.0
        bitangents[flip] *= -1.0  # (−n, s, −t) stays right-handed
    qsel = ranges(fs.qp_offsets, idx)
    return {
        "vertex_offsets": np.r_[0, np.cumsum(nv)].astype(np.int64),
        "vertex_coords": fs.vertex_coords[vsel],
        "areas": fs.areas[idx],
        "centroids": fs.centroids[idx],
        "normals": normals,
        "tangents": fs.tangents[idx],
        "bitangents": bitangents,
        "qp_offsets": np.r_[0, np.cumsum(nq)].astype(np.int64),
        "qp_points": fs.qp_points[qsel],
        "qp_weights": fs.qp_weights[qsel],
        "qp_face": np.repeat(np.arange(len(idx), dtype=np.int64), nq),
    }


def _concat(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """Face fields of ``a`` followed by those of ``b``."""
    out = {}
    for k in a:
        if k in ("vertex_offsets", "qp_offsets"):
            out[k] = np.r_[a[k], a[k][-1] + b[k][1:]].astype(np.int64)
        elif k == "qp_face":
            out[k] = np.r_[a[k], b[k] + len(a["areas"])].astype(np.int64)
        else:
            out[k] = np.concatenate([a[k], b[k]])
    return out


def _frozen(fields: dict[str, Any]) -> dict[str, Any]:
    for v in fields.values():
        v.setflags(write=False)
    return fields


def _cells(mesh_cells: tuple[tuple[str, Any], ...], keep: np.ndarray) -> tuple[Any, ...]:
    """The meshio cell blocks of the kept blocks (cells of block b are row b overall)."""
    out: list[tuple[str, Any]] = []
    start = 0
    for ctype, conn in mesh_cells:
        k = len(conn)
        sel = keep[start : start + k]
        start += k
        if not sel.any():
            continue
        if isinstance(conn, np.ndarray):
            out.append((ctype, conn[sel]))
        else:  # polyhedra: a tuple over cells of face tuples
            out.append((ctype, tuple(c for c, s in zip(conn, sel, strict=True) if s)))
    return tuple(out)


def subset_system(system: BlockSystem, keep: Any) -> tuple[BlockSystem, Subset]:
    """The block system of the blocks ``keep`` selects, and the maps to it.

    Parameters
    ----------
    system : BlockSystem
    keep : (N,) bool
        True for the blocks that stay.

    Returns
    -------
    (BlockSystem, Subset)
        The new system (see the module notes for its numbering) and the maps.

    Raises
    ------
    InputError
        ``keep`` is not a boolean mask of length N, or keeps no block.
    """
    keep = np.asarray(keep)
    n = system.n_blocks
    if keep.dtype != bool or keep.shape != (n,):
        raise InputError(
            f"keep must be a boolean mask of length {n}, got {keep.dtype} {keep.shape}"
        )
    if not keep.any():
        raise InputError("a subset of blocks must keep at least one block")
    blocks = np.flatnonzero(keep)
    block_map = np.full(n, -1, dtype=np.int64)
    block_map[blocks] = np.arange(len(blocks))
    c, bnd = system.contacts, system.boundary
    side = keep[c.pairs]
    both = side.all(axis=1)
    severed = np.flatnonzero(side.any(axis=1) & ~both)
    severed_side = np.where(side[severed, 0], 0, 1).astype(np.int64)
    contacts = np.flatnonzero(both)
    contact_map = np.full(c.n_contacts, -1, dtype=np.int64)
    contact_map[contacts] = np.arange(len(contacts))
    points = ranges(c.qp_offsets, contacts)
    point_map = np.full(len(c.qp_weights), -1, dtype=np.int64)
    point_map[points] = np.arange(len(points))
    kept_bnd = np.flatnonzero(keep[bnd.blocks])
    exposed = len(kept_bnd) + np.arange(len(severed), dtype=np.int64)

    new_contacts = Contacts(
        **_frozen(_take(c, contacts)), pairs=block_map[c.pairs[contacts]].copy()
    )
    bfields = _concat(_take(bnd, kept_bnd), _take(c, severed, severed_side == 1))
    owner = c.pairs[severed, severed_side]
    new_boundary = Boundary(
        **_frozen(bfields), blocks=block_map[np.r_[bnd.blocks[kept_bnd], owner]].astype(np.int64)
    )
    local = None
    if system.local_geometry is not None:
        loc = system.local_geometry
        bq = ranges(bnd.qp_offsets, kept_bnd)
        sq = ranges(c.qp_offsets, severed)
        local = LocalGeometry(
            loc.origin.copy(),
            loc.centroids[blocks],
            loc.contact_centroids[contacts],
            loc.contact_qp[points],
            np.concatenate([loc.boundary_qp[bq], loc.contact_qp[sq]]),
        )
    cell_data = {k: np.asarray(v)[blocks] for k, v in system.cell_data.items()}
    if ORIGINAL_ID not in cell_data:
        cell_data[ORIGINAL_ID] = blocks.copy()
    cell_sets = {k: block_map[v][keep[v]] for k, v in system.cell_sets.items()}
    new = BlockSystem(
        centroids=system.centroids[blocks],
        volumes=system.volumes[blocks],
        contacts=new_contacts,
        boundary=new_boundary,
        mesh_points=system.mesh_points.copy(),
        mesh_cells=_cells(system.mesh_cells, keep),
        cell_data=cell_data,
        cell_sets=cell_sets,
        contact_data={k: np.asarray(v)[contacts] for k, v in system.contact_data.items()},
        local_geometry=local,
    )
    sub = Subset(
        blocks=blocks,
        block_map=block_map,
        contacts=contacts,
        contact_map=contact_map,
        points=points,
        point_map=point_map,
        severed=severed,
        severed_side=severed_side,
        boundary=kept_bnd,
        exposed=exposed,
    )
    return new, sub


@dataclass(frozen=True)
class SeveredLoads:
    """Loads on the kept blocks from tractions at the severed contacts' points.

    Attributes (new block numbering, n kept blocks)
    ----------
    loads : (n, 6) float, N and N·m
        Forces and moments about the block centroids.
    dyads : (n, 3, 3) float, N·m
        ``Σ (p − x_b) ⊗ F`` of the point forces (Love–Weber).
    couples : (n, 3, 3) float, N·m
        ``Σ (p − x_f) ⊗ F`` about each exposed face's centroid (the part of
        ``dyads`` that a face-traction stress read-out removes).
    """

    loads: FloatArray
    dyads: FloatArray
    couples: FloatArray


def severed_loads(system: BlockSystem, sub: Subset, tau: FloatArray) -> SeveredLoads:
    """What the point tractions ``tau`` of the severed contacts exert on the kept blocks.

    Parameters
    ----------
    system : BlockSystem
        The parent system (old numbering).
    sub : Subset
        From :func:`subset_system` of ``system``.
    tau : (Q, 3) float, Pa
        Global traction at every contact point of ``system``, acting on
        ``pairs[:, 0]`` (its reaction ``−τ`` acts on ``pairs[:, 1]``): the
        convention of the solves. Only the severed contacts' points are read.

    Returns
    -------
    SeveredLoads
        Lever arms are formed from model-local positions (as every load).
    """
    c = system.contacts
    n = len(sub.blocks)
    q = ranges(c.qp_offsets, sub.severed)
    face = c.qp_face[q]
    which = np.repeat(np.arange(len(sub.severed)), np.diff(c.qp_offsets)[sub.severed])
    side = sub.severed_side[which]
    owner = c.pairs[face, side]
    sign = np.where(side == 0, 1.0, -1.0)
    F = (sign * c.qp_weights[q])[:, None] * np.asarray(tau, dtype=float)[q]
    loc = system.local
    r = loc.contact_qp[q] - loc.centroids[owner]
    blk = sub.block_map[owner]
    # Face centroids of the severed contacts from model-local points (lever-arm precision).
    xf = loc.contact_centroids[face]
    loads = np.zeros((n, 6))
    M = np.cross(r, F)
    for d in range(3):
        loads[:, d] = np.bincount(blk, F[:, d], n)
        loads[:, 3 + d] = np.bincount(blk, M[:, d], n)
    return SeveredLoads(loads, _dyads(blk, r, F, n), _dyads(blk, loc.contact_qp[q] - xf, F, n))


def _dyads(blk: IntArray, r: FloatArray, F: FloatArray, n: int) -> FloatArray:
    """``Σ r ⊗ F`` per block (n, 3, 3) over rows of block ``blk``."""
    d = (r[:, :, None] * F[:, None, :]).reshape(-1, 9)
    out = np.zeros((n, 9))
    for k in range(9):
        out[:, k] = np.bincount(blk, d[:, k], n)
    return out.reshape(n, 3, 3)


__all__ = ["ORIGINAL_ID", "SeveredLoads", "Subset", "severed_loads", "subset_system"]
