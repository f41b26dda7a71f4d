"""Conformity of imported meshes: coincident points and unmatched faces.

Blocky meshes often give every block its own copy of the nodes (a joint is
two coincident faces). :func:`merge_coincident_points` numbers coincident
points alike, so that such faces match by vertex set and become contacts.
Faces that still do not match although they overlap another boundary face
with the opposite normal (hanging nodes, a quad against two triangles) are
unmatched: :func:`find_overlapping_faces` finds them so that the import can
refuse the mesh instead of silently leaving the two sides unconnected.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .faces import FaceSet, FloatArray, IntArray


def merge_coincident_points(points: FloatArray, used: IntArray, tol: float) -> IntArray:
    """A representative index for every point, equal for points closer than ``tol`` (m).

    Only the points in ``used`` take part; the others map to themselves.
    """
    rep = np.arange(len(points), dtype=np.int64)
    if tol <= 0 or len(used) < 2:
        return rep
    pairs = cKDTree(points[used]).query_pairs(tol, output_type="ndarray")
    if len(pairs) == 0:
        return rep
    k = len(used)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(k, k))
    _, label = connected_components(g, directed=False)
    first = np.full(label.max() + 1, k, dtype=np.int64)
    np.minimum.at(first, label, np.arange(k))
    rep[used] = used[first[label]]
    return rep


def _inside(face: FaceSet, f: int, p: FloatArray, tol: float) -> bool:
    v = face.vertex_coords[face.vertex_offsets[f] : face.vertex_offsets[f + 1]]
    edges = np.roll(v, -1, axis=0) - v
    side = np.einsum("kd,d->k", np.cross(edges, p - v), face.normals[f])
    return bool(np.all(side > -tol * np.sqrt(face.areas[f])))


def find_overlapping_faces(faces: FaceSet, rel_tol: float = 1e-6) -> list[tuple[int, int]]:
    """Pairs of faces that lie on one plane with opposite normals and overlap.

    Two boundary faces of a valid mesh never do: where they do, the cells on
    either side touch without sharing a face (a non-conforming interface).
    The test is that the centroid of one face lies inside the other polygon.
    """
    nf = faces.n_faces
    if nf < 2:
        return []
    c = faces.centroids
    diam = np.zeros(nf)
    counts = np.diff(faces.vertex_offsets)
    for nv in np.unique(counts):
        idx = np.flatnonzero(counts == nv)
        V = faces.vertex_coords[faces.vertex_offsets[idx][:, None] + np.arange(nv)]
        diam[idx] = np.linalg.norm(V - c[idx][:, None], axis=2).max(axis=1)
    # Each face looks within its own size: a pair closer than diam_i + diam_j is
    # found from the larger face, and one large face does not make all pairs candidates.
    hits = cKDTree(c).query_ball_point(c, r=2 * diam)
    lens = np.fromiter((len(h) for h in hits), dtype=np.int64, count=nf)
    if lens.sum() == 0:
        return []
    i = np.repeat(np.arange(nf), lens)
    j = np.concatenate([np.asarray(h, dtype=np.int64) for h in hits])
    pairs = np.unique(np.stack([np.minimum(i, j), np.maximum(i, j)], axis=1), axis=0)
    pairs = pairs[pairs[:, 0] < pairs[:, 1]]
    i, j = pairs[:, 0], pairs[:, 1]
    n = faces.normals
    opposite = np.einsum("kd,kd->k", n[i], n[j]) < -1 + 1e-6
    scale = np.sqrt(np.maximum(faces.areas[i], faces.areas[j]))
    coplanar = np.abs(np.einsum("kd,kd->k", c[j] - c[i], n[i])) < rel_tol * scale
    near = np.linalg.norm(c[j] - c[i], axis=1) < diam[i] + diam[j]
    cand = np.flatnonzero(opposite & coplanar & near)
    out = []
    for k in cand:
        a, b = int(i[k]), int(j[k])
        if _inside(faces, b, c[a], rel_tol) or _inside(faces, a, c[b], rel_tol):
            out.append((a, b))
    return out
