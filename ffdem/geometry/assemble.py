"""Block systems from blocks given by their faces: the common core of the constructors.

:func:`ffdem.from_meshio` and :func:`ffdem.from_polyhedra` both reduce their
input to one list of planar faces per block (vertex indices, counter-clockwise
seen from outside). :func:`assemble_blocks` then

1. moves everything to model-local coordinates (relative to the lower corner
   of the points), so geometry does not depend on where the model sits;
2. computes block volumes and centroids from tetrahedra on the face fans;
3. matches faces with the same (merged) vertex set: those are the contacts
   of a conforming mesh, in the order of their sorted vertex sets;
4. finds contacts between the remaining faces that overlap without matching
   (:mod:`ffdem.geometry.contact_detection`); the uncovered parts of those
   faces stay boundary.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError
from .blocksystem import BlockSystem, make_block_system
from .conformity import merge_coincident_points
from .contact_detection import Overlaps, Polygons, find_overlaps
from .faces import FaceSet, FloatArray, IntArray, build_faces, ranges
from .interpenetration import check_interpenetration

#: Default relative coplanarity tolerance for non-conforming contacts.
COPLANAR_TOL = 1e-6


@dataclass
class FaceList:
    """All faces of all blocks, flat.

    Attributes
    ----------
    offsets : (F + 1,) int
        Face ``f`` has the nodes ``nodes[offsets[f]:offsets[f + 1]]``.
    nodes : (V,) int
        Point indices, counter-clockwise seen from outside the block.
    block : (F,) int
        The block of each face.
    label : callable
        ``label(f)`` names face ``f`` in error messages.
    """

    offsets: IntArray
    nodes: IntArray
    block: IntArray
    label: Callable[[int], str] = field(default=lambda f: f"face {f}")

    @property
    def n_faces(self) -> int:
        return int(len(self.block))

    def next_nodes(self) -> IntArray:
        """The node after each node in its face (cyclic), (V,)."""
        idx = np.arange(len(self.nodes))
        nxt = idx + 1
        last = self.offsets[1:] - 1
        nxt[last] = self.offsets[:-1]
        return self.nodes[nxt]


def volume_centroid(
    loc: FloatArray, faces: FaceList, n_blocks: int
) -> tuple[FloatArray, FloatArray]:
    """Volume and centroid of each block from tetrahedra on its outward face fans.

    Each face is fanned about its vertex mean ``m``; each fan triangle is
    joined to the block's vertex mean ``r``. The sum of the signed tetrahedra
    is the block, convex or not.
    """
    seg = np.repeat(np.arange(faces.n_faces), np.diff(faces.offsets))
    blk = faces.block[seg]
    P = loc[faces.nodes]
    cnt = np.bincount(blk, minlength=n_blocks).astype(float)
    ref = np.stack([np.bincount(blk, P[:, d], n_blocks) for d in range(3)], axis=1).astype(
        np.float64
    )
    ref /= np.where(cnt == 0, 1.0, cnt)[:, None]
    m = np.stack([np.bincount(seg, P[:, d], faces.n_faces) for d in range(3)], axis=1).astype(
        np.float64
    )
    m /= np.diff(faces.offsets)[:, None]
    r = ref[blk]
    a, b = P - r, loc[faces.next_nodes()] - r
    v = np.einsum("kd,kd->k", np.cross(a, b), m[seg] - r) / 6.0
    vol = np.bincount(blk, v, n_blocks).astype(np.float64)
    c = (r + P + loc[faces.next_nodes()] + m[seg]) / 4.0
    mom = np.stack([np.bincount(blk, v * c[:, d], n_blocks) for d in range(3)], axis=1)
    return vol, mom / np.where(vol == 0, 1.0, vol)[:, None]


def block_sizes(vol: FloatArray, face_sets: list[FaceSet], owners: list[IntArray]) -> FloatArray:
    """A length per block, ``6 V / S`` (the edge of a cube; about 3× the thickness of a slab)."""
    n = len(vol)
    surf = np.zeros(n)
    for fs, own in zip(face_sets, owners, strict=True):
        for col in np.atleast_2d(own.T):
            surf += np.bincount(col, fs.areas, n)
    return 6.0 * vol / np.where(surf > 0, surf, 1.0)


def check_closed(rep: IntArray, faces: FaceList, what: str = "block") -> None:
    """Each block's surface must be closed and consistently oriented (every edge once each way)."""
    u = rep[faces.nodes]
    v = rep[faces.next_nodes()]
    seg = np.repeat(np.arange(faces.n_faces), np.diff(faces.offsets))
    blk = faces.block[seg]
    width = int(max(rep.max(initial=0), 0)) + 1
    fwd = (blk * width + u) * width + v
    rev = (blk * width + v) * width + u
    srt = np.sort(fwd)
    dup = srt[1:] == srt[:-1]
    if np.any(dup):
        # Name the face with the most edges run the wrong way (a flipped face has all).
        bad_edge = np.isin(fwd, srt[1:][dup])
        per_face = np.bincount(seg[bad_edge], minlength=faces.n_faces)
        k = int(np.flatnonzero(bad_edge & (seg == int(np.argmax(per_face))))[0])
        raise InputError(
            f"{faces.label(int(seg[k]))} runs along edge {u[k]}-{v[k]} in the same direction as "
            f"another face of {what} {blk[k]}: the faces are not consistently oriented "
            "(each must be counter-clockwise seen from outside)"
        )
    pos = np.searchsorted(srt, rev)
    missing = (pos >= len(srt)) | (srt[np.minimum(pos, len(srt) - 1)] != rev)
    if np.any(missing):
        k = int(np.flatnonzero(missing)[0])
        raise InputError(
            f"{what} {blk[k]} is not closed: edge {u[k]}-{v[k]} of {faces.label(int(seg[k]))} "
            "has no neighbouring face running the other way (open surface or hole)"
        )


def _sub_faceset(loc: FloatArray, faces: FaceList, ids: IntArray, tol: float, what: str) -> FaceSet:
    cnt = np.diff(faces.offsets)[ids]
    off = np.zeros(len(ids) + 1, dtype=np.int64)
    np.cumsum(cnt, out=off[1:])
    nodes = faces.nodes[ranges(faces.offsets, ids)]

    def label(f: int) -> str:
        return f"{what} {faces.label(int(ids[f]))}"

    return build_faces(off, loc[nodes], planarity_tol=tol, labels=label, rule=_rule(what))


def match_faces(
    rep: IntArray, faces: FaceList, what: str = "block"
) -> tuple[IntArray, IntArray, IntArray]:
    """Faces with equal vertex sets: (owner faces, their partners, unmatched faces).

    The order is that of the sorted vertex sets; the owner is the face of the
    lower-numbered block.
    """
    cnt = np.diff(faces.offsets)
    width = int(cnt.max(initial=0))
    keys = np.full((faces.n_faces, width), -1, dtype=np.int64)
    for nv in np.unique(cnt):
        idx = np.flatnonzero(cnt == nv)
        keys[idx, :nv] = np.sort(rep[faces.nodes[faces.offsets[idx][:, None] + np.arange(nv)]], 1)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    if counts.max(initial=0) > 2:
        g = int(np.flatnonzero(counts > 2)[0])
        members = np.flatnonzero(inverse == g)
        nodes = keys[members[0]][keys[members[0]] >= 0]
        raise InputError(
            f"face with vertices {nodes.tolist()} is shared by {counts[g]} {what}s "
            f"{faces.block[members].tolist()}; a face may join at most two {what}s"
        )
    order = np.argsort(inverse, kind="stable")
    grp = inverse[order]
    first = np.r_[True, grp[1:] != grp[:-1]] if len(grp) else np.zeros(0, bool)
    starts = order[first]
    shared = counts[grp[first]] == 2
    owner = starts[shared]
    other = order[np.flatnonzero(first)[shared] + 1]
    same_block = faces.block[owner] == faces.block[other]
    if np.any(same_block):
        k = int(np.flatnonzero(same_block)[0])
        raise InputError(
            f"{faces.label(int(owner[k]))} and {faces.label(int(other[k]))} have the same "
            f"vertices: block {faces.block[owner[k]]} has a duplicated face"
        )
    return owner, other, starts[~shared]


def assemble_blocks(
    points: FloatArray,
    faces: FaceList,
    n_blocks: int,
    *,
    mesh_cells: tuple[tuple[str, Any], ...],
    planarity_tol: float = 1e-6,
    merge_tol: float = 1e-9,
    coplanar_tol: float = COPLANAR_TOL,
    what: str = "block",
    closed: bool = False,
    cell_data: dict[str, Any] | None = None,
    cell_sets: dict[str, IntArray] | None = None,
    check: Callable[[IntArray], None] | None = None,
) -> BlockSystem:
    """Build the block system of blocks given by their outward faces.

    Parameters
    ----------
    points : (P, 3) float, m
    faces : FaceList
    n_blocks : int
    mesh_cells : meshio cell blocks that draw the blocks (for output)
    planarity_tol, merge_tol, coplanar_tol : float
        See :func:`ffdem.from_polyhedra`.
    what : str
        ``"block"`` or ``"cell"``: how blocks are named in messages.
    closed : bool
        Check that every block's surface is closed and consistently oriented
        (needless for cells whose faces come from a fixed template).
    check : callable, optional
        ``check(rep)`` runs after the volume check with the merged point
        numbering ``rep`` (P,), to refuse e.g. cells with coincident vertices.
    """
    for name, val in (
        ("planarity_tol", planarity_tol),
        ("merge_tol", merge_tol),
        ("coplanar_tol", coplanar_tol),
    ):
        if isinstance(val, bool) or not isinstance(val, (int, float, np.floating, np.integer)):
            raise InputError(f"{name} must be a number, got {val!r}")
        low = 0.0 if name != "coplanar_tol" else np.nextafter(0.0, 1.0)
        if not (np.isfinite(val) and val >= low):
            bound = "> 0" if name == "coplanar_tol" else ">= 0"
            raise InputError(f"{name} must be finite and {bound}, got {val!r}")
    used = np.unique(faces.nodes)
    # Model-local coordinates: differences of nearby points are exact (Sterbenz), so the
    # local geometry is the same wherever the model sits.
    origin = points[used].min(axis=0)
    loc = points - origin
    vol, cen = volume_centroid(loc, faces, n_blocks)
    scale = float(np.ptp(loc[used], axis=0).max())
    rep = merge_coincident_points(loc, used, merge_tol * scale)
    if closed:
        check_closed(rep, faces, what)
    seg = np.repeat(np.arange(faces.n_faces), np.diff(faces.offsets))
    lo = np.full((n_blocks, 3), np.inf)
    hi = np.full((n_blocks, 3), -np.inf)
    np.minimum.at(lo, faces.block[seg], loc[faces.nodes])
    np.maximum.at(hi, faces.block[seg], loc[faces.nodes])
    size = (hi - lo).max(axis=1)
    bad = ~(vol > 1e-12 * size**3)
    if np.any(bad):
        b = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"{what} {b} has non-positive volume {vol[b]:.3g} m³ (degenerate, or faces ordered "
            "clockwise seen from outside: inverted node order)"
        )
    if check is not None:
        check(rep)
    owner, other, single = match_faces(rep, faces, what)
    av = _area_vectors(loc, faces)
    same_side = np.einsum("kd,kd->k", av[owner], av[other]) >= 0
    if np.any(same_side):
        k = int(np.flatnonzero(same_side)[0])
        raise InputError(
            f"{what}s {faces.block[owner[k]]} and {faces.block[other[k]]} share the face "
            f"({faces.label(int(owner[k]))}) but lie on the same side of it: the {what}s "
            "overlap (duplicated or folded)"
        )
    swap = faces.block[owner] > faces.block[other]
    owner[swap], other[swap] = other[swap], owner[swap]
    cfaces = _sub_faceset(loc, faces, owner, planarity_tol, "contact")
    bfaces = _sub_faceset(loc, faces, single, planarity_tol, "boundary")
    pairs = np.stack([faces.block[owner], faces.block[other]], axis=1)
    bblocks = faces.block[single]
    sizes = block_sizes(vol, [cfaces, bfaces], [pairs, bblocks])
    typical = float(np.median(sizes)) if n_blocks else 1.0
    # The search runs on model-local faces: its polygons are formed without the origin.
    ov = find_overlaps(bfaces, bblocks, np.zeros(3), typical, coplanar_tol)
    if len(ov.pairs):
        cfaces, pairs, bfaces, bblocks = _merge(cfaces, pairs, bfaces, bblocks, ov)
    check_interpenetration(
        loc, faces.offsets, faces.nodes, faces.block, rep, cen, coplanar_tol * sizes, what
    )
    return make_block_system(
        centroids=cen,
        volumes=vol,
        contact_faces=cfaces,
        pairs=pairs,
        boundary_faces=bfaces,
        boundary_blocks=bblocks,
        mesh_points=points,
        mesh_cells=mesh_cells,
        cell_data=cell_data,
        cell_sets=cell_sets,
        origin=origin,
    )


def _area_vectors(loc: FloatArray, faces: FaceList) -> FloatArray:
    """Newell area vectors of the faces (relative to each face's first vertex), (F, 3)."""
    seg = np.repeat(np.arange(faces.n_faces), np.diff(faces.offsets))
    first = loc[faces.nodes[faces.offsets[:-1]]][seg]
    a = loc[faces.nodes] - first
    b = loc[faces.next_nodes()] - first
    cr = 0.5 * np.cross(a, b)
    return np.stack([np.bincount(seg, cr[:, d], faces.n_faces) for d in range(3)], axis=1)


def _polys_faceset(polys: Polygons, what: str) -> FaceSet:
    return build_faces(
        polys.offsets, polys.coords, labels=lambda f: f"{what} polygon {f}", rule=_rule(what)
    )


def _rule(what: str) -> str:
    """Contacts get edge points (hinges can form there, docs/nonlinear.md); boundary faces
    carry only traction loads and keep interior Gauss points."""
    return "lobatto" if what == "contact" else "gauss"


def take_faces(fs: FaceSet, ids: IntArray) -> FaceSet:
    """The faces ``ids`` of ``fs`` (in that order) with their quadrature, unchanged."""
    ids = np.asarray(ids, dtype=np.int64)
    vo, qo = fs.vertex_offsets, fs.qp_offsets
    v_off = np.zeros(len(ids) + 1, dtype=np.int64)
    np.cumsum(vo[ids + 1] - vo[ids], out=v_off[1:])
    q_off = np.zeros(len(ids) + 1, dtype=np.int64)
    np.cumsum(qo[ids + 1] - qo[ids], out=q_off[1:])
    qsel = ranges(qo, ids)
    return FaceSet(
        vertex_offsets=v_off,
        vertex_coords=fs.vertex_coords[ranges(vo, ids)],
        areas=fs.areas[ids],
        centroids=fs.centroids[ids],
        normals=fs.normals[ids],
        tangents=fs.tangents[ids],
        bitangents=fs.bitangents[ids],
        qp_offsets=q_off,
        qp_points=fs.qp_points[qsel],
        qp_weights=fs.qp_weights[qsel],
        qp_face=np.repeat(np.arange(len(ids), dtype=np.int64), np.diff(q_off)),
    )


def concat_faces(a: FaceSet, b: FaceSet) -> FaceSet:
    """The faces of ``a`` followed by those of ``b``."""
    return FaceSet(
        vertex_offsets=np.r_[a.vertex_offsets, a.vertex_offsets[-1] + b.vertex_offsets[1:]],
        vertex_coords=np.concatenate([a.vertex_coords, b.vertex_coords]),
        areas=np.r_[a.areas, b.areas],
        centroids=np.concatenate([a.centroids, b.centroids]),
        normals=np.concatenate([a.normals, b.normals]),
        tangents=np.concatenate([a.tangents, b.tangents]),
        bitangents=np.concatenate([a.bitangents, b.bitangents]),
        qp_offsets=np.r_[a.qp_offsets, a.qp_offsets[-1] + b.qp_offsets[1:]],
        qp_points=np.concatenate([a.qp_points, b.qp_points]),
        qp_weights=np.r_[a.qp_weights, b.qp_weights],
        qp_face=np.r_[a.qp_face, a.n_faces + b.qp_face],
    )


def _merge(
    cfaces: FaceSet,
    pairs: IntArray,
    bfaces: FaceSet,
    bblocks: IntArray,
    ov: Overlaps,
) -> tuple[FaceSet, IntArray, FaceSet, IntArray]:
    """Append the non-conforming contacts; replace touched boundary faces by their remainders.

    Conforming contacts and untouched boundary faces keep their numbers bit for bit.
    """
    contacts = concat_faces(cfaces, _polys_faceset(ov.polygons, "contact"))
    new_pairs = np.concatenate([pairs, ov.pairs])
    rem_face = ov.remainder_face
    pieces = _polys_faceset(ov.remainder, "boundary remainder")
    both = concat_faces(bfaces, pieces)
    # Untouched boundary faces keep their place; a touched face is replaced by its pieces.
    key = np.r_[np.arange(bfaces.n_faces), rem_face].astype(float)
    key[bfaces.n_faces :] += 0.5  # after their face, in the order found
    keep = np.r_[~ov.touched, np.ones(len(rem_face), bool)]
    order = np.flatnonzero(keep)[np.argsort(key[keep], kind="stable")]
    owners = np.r_[bblocks, bblocks[rem_face]]
    return contacts, new_pairs, take_faces(both, order), owners[order]
