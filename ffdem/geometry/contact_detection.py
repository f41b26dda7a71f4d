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


@dataclass(frozen=True)
class Overlaps:
    """Result of :func:`find_overlaps`.

    Attributes
    ----------
    pairs : (M, 2) int
        Blocks of each new contact, ``pairs[:, 0] < pairs[:, 1]``.
    polygons : list of (k, 3) float arrays, m
        Contact polygons, counter-clockwise about the outward normal of the
        face of ``pairs[:, 0]`` (on that face's plane).
    touched : (F,) bool
        Faces that take part in at least one new contact.
    remainder : list of (face index, (k, 3) float array)
        The uncovered pieces of the touched faces, each counter-clockwise
        about its face's outward normal; a fully covered face has none.
    """

    pairs: IntArray
    polygons: list[FloatArray]
    touched: np.ndarray
    remainder: list[tuple[int, FloatArray]]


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


def _polygons_2d(faces: FaceSet, ids: IntArray, base: FloatArray, s: FloatArray, t: FloatArray):
    """Shapely polygons of faces ``ids`` in the frames (base, s, t) given per face."""
    off = faces.vertex_offsets
    cnt = off[ids + 1] - off[ids]
    seg = np.repeat(np.arange(len(ids)), cnt)
    starts = np.repeat(off[ids] - np.cumsum(cnt) + cnt, cnt)
    v = faces.vertex_coords[starts + np.arange(int(cnt.sum()))] - base[seg]
    uv = np.c_[np.einsum("kd,kd->k", v, s[seg]), np.einsum("kd,kd->k", v, t[seg])]
    # Close each ring: linearrings needs the first point repeated per ring or closes it.
    rings = shapely.linearrings(uv, indices=seg)
    return shapely.polygons(rings)


def _pieces(geom: object, min_area: float) -> list[np.ndarray]:
    """Exterior rings (k, 2) of the polygonal parts of ``geom``; holes are triangulated."""
    out = []
    for part in shapely.get_parts(shapely.get_parts(geom)):
        if not isinstance(part, shapely.Polygon) or part.area <= min_area:
            continue
        part = shapely.remove_repeated_points(part, 1e-9 * np.sqrt(part.area))
        if len(part.interiors):
            tris = shapely.get_parts(shapely.constrained_delaunay_triangles(part))
            polys = [p for p in tris if p.area > min_area]
        else:
            polys = [part]
        for p in polys:
            ring = np.asarray(shapely.orient_polygons(p).exterior.coords)[:-1]
            if len(ring) >= 3:
                out.append(ring)
    return out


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
    empty = Overlaps(np.zeros((0, 2), np.int64), [], np.zeros(nf, bool), [])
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
    tree = cKDTree(X)
    hits = tree.query_ball_point(X, r=2.0 * radius + tol_d, return_sorted=False)
    lens = np.fromiter((len(h) for h in hits), dtype=np.int64, count=nf)
    i = np.repeat(np.arange(nf), lens)
    j = np.concatenate([np.asarray(h, dtype=np.int64) for h in hits]) if nf else i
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
    opposite = np.linalg.norm(n[i] + n[j], axis=1) <= coplanar_tol
    same = np.linalg.norm(n[i] - n[j], axis=1) <= coplanar_tol
    _check_same_side(faces, blocks, i[inplane & same], j[inplane & same])
    sel = inplane & opposite
    i, j = i[sel], j[sel]
    if len(i) == 0:
        return empty
    # A common 2-D frame per pair: that of the face i (its plane, its normal).
    s, t = _frames(n[i])
    base = faces.centroids[i]
    Pi = _polygons_2d(faces, i, base, s, t)
    Pj = _polygons_2d(faces, j, base, s, t)
    inter = shapely.intersection(Pi, Pj)
    area = shapely.area(inter)
    min_area = AREA_FRACTION * np.minimum(faces.areas[i], faces.areas[j])
    hit = area > min_area
    i, j, inter, s, t, base, min_area = (a[hit] for a in (i, j, inter, s, t, base, min_area))
    return _collect(faces, blocks, i, j, inter, s, t, base, min_area)


def _check_same_side(faces: FaceSet, blocks: IntArray, i: IntArray, j: IntArray) -> None:
    """Faces of two blocks overlapping in one plane with one orientation: the blocks overlap."""
    if len(i) == 0:
        return
    s, t = _frames(faces.normals[i])
    base = faces.centroids[i]
    area = shapely.area(
        shapely.intersection(_polygons_2d(faces, i, base, s, t), _polygons_2d(faces, j, base, s, t))
    )
    bad = np.flatnonzero(area > AREA_FRACTION * np.minimum(faces.areas[i], faces.areas[j]))
    if len(bad):
        k = int(bad[0])
        a, b = sorted((int(blocks[i[k]]), int(blocks[j[k]])))
        raise InputError(
            f"blocks {a} and {b} overlap: two of their faces lie in one plane with the same "
            f"outward normal and share {area[k]:.3g} m² (interpenetrating or duplicated blocks)"
        )


def _to_3d(ring: np.ndarray, base: FloatArray, s: FloatArray, t: FloatArray) -> FloatArray:
    return base + ring[:, :1] * s + ring[:, 1:2] * t


def _collect(
    faces: FaceSet,
    blocks: IntArray,
    i: IntArray,
    j: IntArray,
    inter: np.ndarray,
    s: FloatArray,
    t: FloatArray,
    base: FloatArray,
    min_area: FloatArray,
) -> Overlaps:
    """Contact polygons of the overlapping pairs and the uncovered remainders of their faces."""
    pairs: list[tuple[int, int]] = []
    polygons: list[FloatArray] = []
    for k in range(len(i)):
        a, b = int(blocks[i[k]]), int(blocks[j[k]])
        # The frame is face i's (counter-clockwise rings are about its outward normal);
        # the lower-numbered block owns the contact and its outward normal is the contact's.
        for ring in _pieces(inter[k], min_area[k]):
            poly = _to_3d(ring, base[k], s[k], t[k])
            if a < b:
                pairs.append((a, b))
                polygons.append(poly)
            else:
                pairs.append((b, a))
                polygons.append(poly[::-1].copy())
    touched = np.zeros(faces.n_faces, bool)
    touched[i] = True
    touched[j] = True
    remainder = _remainders(faces, np.r_[i, j], np.r_[inter, inter])
    return Overlaps(np.array(pairs, dtype=np.int64).reshape(-1, 2), polygons, touched, remainder)


def _remainders(
    faces: FaceSet, face_ids: IntArray, covers: np.ndarray
) -> list[tuple[int, FloatArray]]:
    """Each touched face minus the union of what covers it, in the face's own frame."""
    uniq, inv = np.unique(face_ids, return_inverse=True)
    s, t = _frames(faces.normals[uniq])
    base = faces.centroids[uniq]
    own = _polygons_2d(faces, uniq, base, s, t)
    # The covers were formed in their pair's frame: re-project them through 3-D.
    rest = own.copy()
    order = np.argsort(inv, kind="stable")
    rank = np.empty(len(inv), dtype=np.int64)
    counts = np.bincount(inv, minlength=len(uniq))
    rank[order] = np.arange(len(inv)) - np.repeat(np.cumsum(counts) - counts, counts)
    proj = _reproject(faces, face_ids, covers, uniq, inv, base, s, t)
    # Subtract the k-th cover of every face at once, k = 0, 1, ...
    for k in range(int(rank.max(initial=-1)) + 1):
        sel = rank == k
        rest[inv[sel]] = shapely.difference(rest[inv[sel]], proj[sel])
    out = []
    for u, f in enumerate(uniq):
        min_area = AREA_FRACTION * faces.areas[f]
        for ring in _pieces(rest[u], min_area):
            out.append((int(f), _to_3d(ring, base[u], s[u], t[u])))
    return out


def _reproject(
    faces: FaceSet,
    face_ids: IntArray,
    covers: np.ndarray,
    uniq: IntArray,
    inv: IntArray,
    base: FloatArray,
    s: FloatArray,
    t: FloatArray,
) -> np.ndarray:
    """The cover polygons (given in the frame of pair face i) in the frame of each face."""
    # Covers were built in face i's frame, where i is the first of the pair: for the
    # faces j the 2-D frame differs, so map each cover through 3-D coordinates.
    n_pairs = len(covers) // 2
    pair_face_i = face_ids[:n_pairs]
    si, ti = _frames(faces.normals[pair_face_i])
    bi = faces.centroids[pair_face_i]
    si, ti, bi = np.r_[si, si], np.r_[ti, ti], np.r_[bi, bi]
    out = np.empty(len(covers), dtype=object)
    for k, geom in enumerate(covers):
        u = inv[k]

        def remap(xy: np.ndarray, k: int = k, u: int = u) -> np.ndarray:
            p = bi[k] + xy[:, :1] * si[k] + xy[:, 1:2] * ti[k] - base[u]
            return np.c_[p @ s[u], p @ t[u]]

        out[k] = shapely.transform(geom, remap)
    return out
