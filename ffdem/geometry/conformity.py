"""Conformity of imported meshes: coincident points.

Blocky meshes often give every block its own copy of the nodes (a joint is
two coincident faces). :func:`merge_coincident_points` numbers coincident
points alike, so that such faces match by vertex set and become contacts.
Faces that still do not match (hanging nodes, a quad against two triangles,
a brick on two bricks) are found by :mod:`ffdem.geometry.contact_detection`.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .faces import FloatArray, IntArray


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
