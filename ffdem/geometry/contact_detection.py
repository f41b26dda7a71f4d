"""Face-to-face contacts between faces that overlap without matching vertex for vertex.

Two faces of different blocks that lie in one plane, face each other (opposite
outward normals) and overlap form a contact whose polygon is their common area
(see ``docs/geometry.md``, "Non-conforming contacts"). The part of a face that
no other face covers stays a boundary face, so that tractions on it integrate
over the right area.

The search is O(F log F) in the number of faces F:

1. Every face is keyed by its plane: the outward unit normal ``n`` and the
   offset ``d = n · (c − o)`` (``o`` a model-local origin), both quantised on
   a grid whose cell is the coplanarity tolerance. Grid cells that touch are
   joined (connected components over a KD-tree of the occupied cells), so a
   plane that straddles a cell boundary still gets one label. A face facing
   the other way in the same plane has the label of the mirrored key
   ``(−n, −d)``.
2. Within each plane, candidate pairs come from a KD-tree on face centroids,
   each face searching within twice its own radius (a pair that overlaps is
   found from the larger face). The plane label is a fourth coordinate far
   larger than the model, so faces of different planes never meet.
3. Candidates that pass the exact pairwise tests (normals opposite and offsets
   equal within the tolerance) are intersected with shapely in the plane's
   2-D frame, all pairs at once.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import chain

import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..errors import InputError
from .faces import FaceSet, FloatArray, IntArray

#: Pieces of an intersection or of a remainder smaller than this fraction of
#: the smaller face's area are dropped (slivers from edges that only touch).
AREA_FRACTION = 1e-9
#: Vertices closer than this fraction of a piece's size to the line through their
#: neighbours are dropped from contact and remainder polygons.
COLLINEAR_TOL = 1e-9
#: Faces covered by more pieces than this subtract the union of their covers at once.
MANY_COVERS = 8


@dataclass(frozen=True)
class Polygons:
    """Flat polygons: polygon ``k`` has the vertices ``coords[offsets[k]:offsets[k + 1]]``.

    Attributes
    ----------
    offsets : (K + 1,) int
    coords : (V, 3) float, m
    """

    offsets: IntArray
    coords: FloatArray

    @property
    def n(self) -> int:
        return len(self.offsets) - 1


@dataclass(frozen=True)
class Overlaps:
    """Result of :func:`find_overlaps`.

    Attributes
    ----------
    pairs : (M, 2) int
        Blocks of each new contact, ``pairs[:, 0] < pairs[:, 1]``.
    polygons : Polygons
        Contact polygons, counter-clockwise about the outward normal of the
        face of ``pairs[:, 0]`` (on that face's plane).
    touched : (F,) bool
        Faces that take part in at least one new contact.
    remainder_face : (R,) int
        The face each remainder piece comes from (in increasing order).
    remainder : Polygons
        The uncovered pieces of the touched faces, each counter-clockwise
        about its face's outward normal; a fully covered face has none.
    """

    pairs: IntArray
    polygons: Polygons
    touched: np.ndarray
    remainder_face: IntArray
    remainder: Polygons


def _face_radius(faces: FaceSet) -> FloatArray:
    """Largest distance of a vertex from its face centroid, (F,) m."""
    seg = np.repeat(np.arange(faces.n_faces), np.diff(faces.vertex_offsets))
    d = np.linalg.norm(faces.vertex_coords - faces.centroids[seg], axis=1)
    r = np.zeros(faces.n_faces)
    np.maximum.at(r, seg, d)
    return r


def _labels(keys: FloatArray) -> IntArray:
    """One label per row of ``keys`` (in tolerance units); rows within 1 of each other share it."""
    cells = np.floor(keys).astype(np.int64)
    uniq, inverse = np.unique(cells, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    # Cells that touch (Chebyshev distance 1) hold points of one plane.
    pairs = cKDTree(uniq).query_pairs(1.5, p=np.inf, output_type="ndarray")
    k = len(uniq)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(k, k))
    _, lab = connected_components(g, directed=False)
    return lab[inverse].astype(np.int64)


def plane_labels(
    faces: FaceSet, origin: FloatArray, tol_angle: float, tol_dist: float
) -> tuple[IntArray, IntArray]:
    """Plane label of each face and of its mirror (the plane faced the other way).

    Face ``j`` can touch face ``i`` face to face only if
    ``out[j] == mirror[i]``.
    """
    n = faces.normals
    d = np.einsum("fd,fd->f", n, faces.centroids - origin)
    # An error δn in the normal moves d by up to δn·|c − o|: the offset key is coarse
    # enough for that; the pairwise test that follows is exact.
    extent = float(np.abs(faces.centroids - origin).max(initial=0.0))
    dcell = tol_dist + 2 * tol_angle * extent
    keys = np.concatenate([np.c_[n / tol_angle, d / dcell], -np.c_[n / tol_angle, d / dcell]])
    lab = _labels(keys)
    return lab[: faces.n_faces], lab[faces.n_faces :]


def _frames(n: FloatArray) -> tuple[FloatArray, FloatArray]:
    """In-plane unit vectors (s, t) with (s, t, n) right-handed, for each row of n."""
    helper = np.where(np.abs(n[:, [0]]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    s = np.cross(helper, n)
    s /= np.linalg.norm(s, axis=1, keepdims=True)
    return s, np.cross(n, s)


@dataclass(frozen=True)
class _Frames:
    """One 2-D frame per plane group, given per face: base point, s, t and normal."""

    base: FloatArray
    s: FloatArray
    t: FloatArray
    n: FloatArray

    def to_3d(self, uv: FloatArray, face: IntArray, faces: FaceSet) -> FloatArray:
        """2-D points of face ``face`` (one per row) back on that face's own plane."""
        w = np.einsum("kd,kd->k", faces.centroids[face] - self.base[face], self.n[face])
        return (
            self.base[face]
            + uv[:, :1] * self.s[face]
            + uv[:, 1:2] * self.t[face]
            + w[:, None] * self.n[face]
        )


def _group_frames(faces: FaceSet, group: IntArray) -> _Frames:
    _, first, inv = np.unique(group, return_index=True, return_inverse=True)
    n = faces.normals[first]
    s, t = _frames(n)
    inv = inv.ravel()
    return _Frames(faces.centroids[first][inv], s[inv], t[inv], n[inv])


def _polygons_2d(faces: FaceSet, fr: _Frames) -> np.ndarray:
    """Shapely polygons of all faces, each in its group's frame."""
    off = faces.vertex_offsets
    seg = np.repeat(np.arange(faces.n_faces), np.diff(off))
    v = faces.vertex_coords - fr.base[seg]
    uv = np.c_[np.einsum("kd,kd->k", v, fr.s[seg]), np.einsum("kd,kd->k", v, fr.t[seg])]
    return shapely.polygons(shapely.linearrings(uv, indices=seg))


def _bbox_overlap(bounds: FloatArray, i: IntArray, j: IntArray) -> FloatArray:
    """Area of the overlap of the 2-D bounding boxes of polygons i and j."""
    ox = np.minimum(bounds[i, 2], bounds[j, 2]) - np.maximum(bounds[i, 0], bounds[j, 0])
    oy = np.minimum(bounds[i, 3], bounds[j, 3]) - np.maximum(bounds[i, 1], bounds[j, 1])
    return np.maximum(ox, 0.0) * np.maximum(oy, 0.0)


def _significant(geoms: np.ndarray, min_area: FloatArray, min_width: float) -> np.ndarray:
    """Pieces that count: area above ``min_area`` and mean width ``2 A / P`` above ``min_width``.

    Slivers along an edge that two faces only share (their width is the rounding of
    the coordinates, far below the coplanarity tolerance) do not count.
    """
    area = shapely.area(geoms)
    length = shapely.length(geoms)
    return (area > min_area) & (2.0 * area > min_width * np.maximum(length, 1e-300))


def _rings(
    geoms: np.ndarray, min_area: FloatArray, min_width: float
) -> tuple[IntArray, FloatArray, IntArray]:
    """Polygonal pieces of ``geoms``: (source index, 2-D vertices, ring offsets).

    Each ring is counter-clockwise in the frame, without its closing point. Pieces
    smaller than ``min_area`` (of their source) are dropped; pieces with holes are
    triangulated (a face of a block system is a simple polygon).
    """
    parts, src = shapely.get_parts(geoms, return_index=True)
    poly = shapely.get_type_id(parts) == 3
    parts, src = parts[poly], src[poly]
    big = _significant(parts, min_area[src], min_width)
    parts, src = parts[big], src[big]
    holed = shapely.get_num_interior_rings(parts) > 0
    if np.any(holed):
        tris, tsrc = shapely.get_parts(
            shapely.constrained_delaunay_triangles(parts[holed]), return_index=True
        )
        parts = np.concatenate([parts[~holed], tris])
        src = np.concatenate([src[~holed], src[holed][tsrc]])
        keep = _significant(parts, min_area[src], 0.0)
        parts, src = parts[keep], src[keep]
    # Drop repeated and collinear vertices (within 1e-9 of the piece's size of the line
    # through their neighbours) that clipping leaves, so that a rectangle overlap is a
    # quadrilateral (2 × 2 Gauss). A larger tolerance would cost area accuracy.
    tol = COLLINEAR_TOL * np.sqrt(shapely.area(parts))
    parts = shapely.orient_polygons(shapely.simplify(parts, tol))
    xy, ring = shapely.get_coordinates(shapely.get_exterior_ring(parts), return_index=True)
    # Drop each ring's closing point.
    last = np.r_[ring[1:] != ring[:-1], True] if len(ring) else np.zeros(0, bool)
    xy, ring = xy[~last], ring[~last]
    cnt = np.bincount(ring, minlength=len(parts))
    ok = cnt >= 3
    sel = ok[ring]
    xy, ring = xy[sel], ring[sel]
    off = np.zeros(int(ok.sum()) + 1, dtype=np.int64)
    np.cumsum(cnt[ok], out=off[1:])
    return src[ok], xy, off


def find_overlaps(
    faces: FaceSet, blocks: IntArray, origin: FloatArray, size: float, coplanar_tol: float
) -> Overlaps:
    """Contacts between overlapping, opposite, coplanar faces of different blocks.

    Parameters
    ----------
    faces : FaceSet
        Candidate faces (the boundary faces left after matching by vertices).
    blocks : (F,) int
        The block of each face (its normal points out of it).
    origin : (3,) float, m
        A model-local origin (offsets are measured from it).
    size : float, m
        Typical block size; the distance tolerance is ``coplanar_tol * size``.
    coplanar_tol : float
        Relative tolerance: two faces are coplanar when their unit normals
        differ by at most ``coplanar_tol`` (rad) from opposite and each face's
        centroid lies within ``coplanar_tol * size`` of the other's plane.

    Raises
    ------
    InputError
        When two faces of different blocks lie in one plane with the *same*
        outward normal and overlap: the two blocks then share volume.
    """
    nf = faces.n_faces
    none = Polygons(np.zeros(1, np.int64), np.zeros((0, 3)))
    empty = Overlaps(
        np.zeros((0, 2), np.int64), none, np.zeros(nf, bool), np.zeros(0, np.int64), none
    )
    if nf < 2:
        return empty
    tol_d = coplanar_tol * size
    out, mir = plane_labels(faces, origin, coplanar_tol, tol_d)
    radius = _face_radius(faces)
    c = faces.centroids - origin
    far = 4.0 * (float(np.abs(c).max()) + float(radius.max())) + 1.0
    # Plane pair id: both sides of a plane get min(label, mirror label).
    pid = np.minimum(out, mir)
    X = np.c_[c, pid * far]
    hits = cKDTree(X).query_ball_point(X, r=2.0 * radius + tol_d, return_sorted=False)
    lens = np.fromiter((len(h) for h in hits), dtype=np.int64, count=nf)
    i = np.repeat(np.arange(nf), lens)
    j = np.fromiter(chain.from_iterable(hits), dtype=np.int64, count=int(lens.sum()))
    # Faces i, j can overlap only if |c_i − c_j| <= r_i + r_j <= 2 max(r_i, r_j): the
    # query of the larger face finds the pair, which may come out as (big, small) with
    # big > small; so keep both orders and make each pair unique.
    keep = (i != j) & (blocks[i] != blocks[j])
    ij = np.unique(np.sort(np.c_[i[keep], j[keep]], axis=1), axis=0)
    i, j = ij[:, 0], ij[:, 1]
    n = faces.normals
    dij = np.einsum("kd,kd->k", n[i], c[j] - c[i])
    dji = np.einsum("kd,kd->k", n[j], c[i] - c[j])
    inplane = (np.abs(dij) <= tol_d) & (np.abs(dji) <= tol_d)
    i, j = i[inplane], j[inplane]
    fr = _group_frames(faces, pid)
    polys = _polygons_2d(faces, fr)
    bounds = shapely.bounds(polys)
    min_area_f = AREA_FRACTION * faces.areas
    min_pair = np.minimum(min_area_f[i], min_area_f[j])
    maybe = _bbox_overlap(bounds, i, j) > min_pair
    i, j, min_pair = i[maybe], j[maybe], min_pair[maybe]
    same = np.linalg.norm(n[i] - n[j], axis=1) <= coplanar_tol
    _check_same_side(polys, blocks, i[same], j[same], min_pair[same], tol_d)
    sel = np.linalg.norm(n[i] + n[j], axis=1) <= coplanar_tol
    i, j, min_pair = i[sel], j[sel], min_pair[sel]
    if len(i) == 0:
        return empty
    inter = shapely.intersection(polys[i], polys[j])
    hit = _significant(inter, min_pair, tol_d)
    i, j, inter, min_pair = i[hit], j[hit], inter[hit], min_pair[hit]
    if len(i) == 0:
        return empty
    # The lower-numbered block owns the contact: its face gives the plane and normal.
    swap = blocks[i] > blocks[j]
    own = np.where(swap, j, i)
    src, xy, off = _rings(inter, min_pair, tol_d)
    face = own[src]
    seg = np.repeat(np.arange(len(src)), np.diff(off))
    coords = fr.to_3d(xy, face[seg], faces)
    flip = np.einsum("kd,kd->k", n[face], fr.n[face]) < 0
    coords, off = _reverse_rings(coords, off, flip)
    pairs = np.stack([blocks[own[src]], blocks[np.where(swap, i, j)[src]]], axis=1)
    touched = np.zeros(nf, bool)
    touched[i] = True
    touched[j] = True
    rface, rpoly = _remainders(faces, fr, polys, np.r_[i, j], np.r_[inter, inter], tol_d)
    return Overlaps(pairs, Polygons(off, coords), touched, rface, rpoly)


def _reverse_rings(
    coords: FloatArray, off: IntArray, flip: np.ndarray
) -> tuple[FloatArray, IntArray]:
    """Reverse the vertex order of the rings where ``flip``."""
    cnt = np.diff(off)
    seg = np.repeat(np.arange(len(cnt)), cnt)
    pos = np.arange(len(coords)) - off[seg]
    new = np.where(flip[seg], off[seg] + cnt[seg] - 1 - pos, off[seg] + pos)
    return coords[new], off


def _check_same_side(
    polys: np.ndarray,
    blocks: IntArray,
    i: IntArray,
    j: IntArray,
    min_area: FloatArray,
    min_width: float,
) -> None:
    """Faces of two blocks overlapping in one plane with one orientation: the blocks overlap."""
    if len(i) == 0:
        return
    inter = shapely.intersection(polys[i], polys[j])
    area = shapely.area(inter)
    bad = np.flatnonzero(_significant(inter, min_area, min_width))
    if len(bad):
        k = int(bad[0])
        a, b = sorted((int(blocks[i[k]]), int(blocks[j[k]])))
        raise InputError(
            f"blocks {a} and {b} overlap: two of their faces lie in one plane with the same "
            f"outward normal and share {area[k]:.3g} m² (interpenetrating or duplicated blocks)"
        )


def _remainders(
    faces: FaceSet,
    fr: _Frames,
    polys: np.ndarray,
    face_ids: IntArray,
    covers: np.ndarray,
    tol_d: float,
) -> tuple[IntArray, Polygons]:
    """Each touched face minus the union of what covers it (all in the group frames)."""
    uniq, inv = np.unique(face_ids, return_inverse=True)
    inv = inv.ravel()
    rest = polys[uniq].copy()
    order = np.argsort(inv, kind="stable")
    counts = np.bincount(inv, minlength=len(uniq))
    rank = np.empty(len(inv), dtype=np.int64)
    rank[order] = np.arange(len(inv)) - np.repeat(np.cumsum(counts) - counts, counts)
    # A face whose covers add up to its area is fully covered: the covers of one face
    # cannot overlap each other (their blocks would overlap), so nothing remains.
    covered = np.bincount(inv, shapely.area(covers), len(uniq))
    full = covered >= (1.0 - AREA_FRACTION) * faces.areas[uniq]
    rest[full] = shapely.from_wkt("POLYGON EMPTY")
    # Subtract the k-th cover of every other face at once, k = 0, 1, ...; a face with
    # many covers (a foundation under a whole wall) subtracts their union once instead.
    many = (counts > MANY_COVERS) & ~full
    todo = ~full & ~many
    for k in range(min(int(rank.max(initial=-1)) + 1, MANY_COVERS)):
        sel = (rank == k) & todo[inv]
        rest[inv[sel]] = shapely.difference(rest[inv[sel]], covers[sel])
    for u in np.flatnonzero(many):
        mine = order[np.cumsum(counts)[u] - counts[u] : np.cumsum(counts)[u]]
        rest[u] = shapely.difference(rest[u], shapely.union_all(covers[mine]))
    src, xy, off = _rings(rest, AREA_FRACTION * faces.areas[uniq], tol_d)
    face = uniq[src]
    seg = np.repeat(np.arange(len(src)), np.diff(off))
    coords = fr.to_3d(xy, face[seg], faces)
    flip = np.einsum("kd,kd->k", faces.normals[face], fr.n[face]) < 0
    coords, off = _reverse_rings(coords, off, flip)
    return face, Polygons(off, coords)
