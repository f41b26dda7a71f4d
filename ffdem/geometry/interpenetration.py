"""Refuse blocks that share volume (interpenetrating or duplicated blocks).

Blocks of a valid assembly touch only on their surfaces. Two checks catch
blocks that overlap instead:

- faces of two blocks that lie in one plane with the same outward normal and
  overlap (in :mod:`ffdem.geometry.contact_detection`);
- a vertex or the centroid of one block strictly inside another (here).

"Strictly inside" means on the inner side of every face plane of the block by
more than the tolerance (for a convex block that is the whole test; for any
block it means inside its kernel), or, for a non-convex block, a generalised
winding number above 1/2 (the sum of the solid angles of the block's face
triangles seen from the point, over 4π: 1 inside, 0 outside) at a distance from
every face plane above the tolerance. A vertex resting on a face is touching,
not inside. Candidate (point, block) pairs come from a KD-tree: the points within
the circumscribed sphere of each block. Blocks that cross each other with no
vertex and no centroid inside the other (two long bars crossing) are not
caught.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import chain

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from .faces import FloatArray, IntArray, ranges

#: Pair × triangle evaluations per chunk (bounds the memory).
CHUNK = 2_000_000


def _solid_angles(a: FloatArray, b: FloatArray, c: FloatArray) -> FloatArray:
    """Signed solid angles of triangles (a, b, c) seen from the origin (Van Oosterom–Strackee)."""
    la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
    num = np.einsum("kd,kd->k", a, np.cross(b, c))
    den = (
        la * lb * lc
        + np.einsum("kd,kd->k", a, b) * lc
        + np.einsum("kd,kd->k", a, c) * lb
        + np.einsum("kd,kd->k", b, c) * la
    )
    return 2.0 * np.arctan2(num, den)


def check_interpenetration(
    loc: FloatArray,
    offsets: IntArray,
    nodes: IntArray,
    face_block: IntArray,
    rep: IntArray,
    centroids: FloatArray,
    tol: FloatArray,
    what: str = "block",
) -> None:
    """Raise InputError if a vertex or centroid of one block lies strictly inside another.

    Parameters
    ----------
    loc : (P, 3) float, m
        Model-local point coordinates.
    offsets, nodes, face_block
        All faces of all blocks (outward, counter-clockwise), flat.
    rep : (P,) int
        Merged point numbering (coincident points share a number).
    centroids : (N, 3) float, m
        Model-local block centroids.
    tol : (N,) float, m
        Per block: points closer than this to a face plane are on the surface.
    """
    n = len(centroids)
    nf = len(face_block)
    cnt = np.diff(offsets)
    seg = np.repeat(np.arange(nf), cnt)
    # Vertices of each block (merged numbering) and the block's circumradius.
    inc = np.unique(face_block[seg] * len(loc) + rep[nodes])
    inc_block, inc_pt = inc // len(loc), inc % len(loc)
    radius = np.zeros(n)
    np.maximum.at(radius, inc_block, np.linalg.norm(loc[inc_pt] - centroids[inc_block], axis=1))
    pts_id, first_inc = np.unique(inc_pt, return_index=True)
    test = np.concatenate([loc[pts_id], centroids])
    owner_pt = np.r_[pts_id, np.full(n, -1)]  # centroids are no vertex
    # A block that has each vertex (for the message).
    vertex_of = np.r_[inc_block[first_inc], np.arange(n)]
    owner_blk = np.r_[np.full(len(pts_id), -1), np.arange(n)]  # the block of a centroid
    hits = cKDTree(test).query_ball_point(centroids, r=radius * (1 + 1e-9), return_sorted=False)
    lens = np.fromiter((len(h) for h in hits), dtype=np.int64, count=n)
    if lens.sum() == 0:
        return
    blk = np.repeat(np.arange(n), lens)
    p = np.fromiter(chain.from_iterable(hits), dtype=np.int64, count=int(lens.sum()))
    keep = owner_blk[p] != blk
    # A vertex of the block itself is on its surface.
    key = blk * len(loc) + owner_pt[p]
    pos = np.minimum(np.searchsorted(inc, key), len(inc) - 1)
    is_vertex = (inc[pos] == key) & (owner_pt[p] >= 0)
    keep &= ~is_vertex
    blk, p = blk[keep], p[keep]
    if len(blk) == 0:
        return
    # Faces grouped by block, and their planes (Newell normals about the first vertex).
    order = np.argsort(face_block, kind="stable")
    bf_off = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(face_block, minlength=n), out=bf_off[1:])
    first = loc[nodes[offsets[:-1]]]
    nxt_idx = np.arange(len(nodes)) + 1
    nxt_idx[offsets[1:] - 1] = offsets[:-1]
    cr = np.cross(loc[nodes] - first[seg], loc[nodes[nxt_idx]] - first[seg])
    area_vec = np.stack([np.bincount(seg, cr[:, d], nf) for d in range(3)], axis=1)
    planes = _Planes(order, bf_off, first, area_vec / np.linalg.norm(area_vec, axis=1)[:, None])
    convex = _convex(planes, inc_block, loc[inc_pt], tol, n)
    step = max(1, CHUNK // 8)
    for start in range(0, len(blk), step):
        sl = slice(start, start + step)
        j = _inside(planes, blk[sl], test[p[sl]], tol, convex, offsets, nodes, loc)
        if j is not None:
            q = int(p[sl][j])
            who = (
                f"the centroid of {what} {vertex_of[q]}"
                if owner_pt[q] < 0
                else f"point {owner_pt[q]} (a vertex of {what} {vertex_of[q]})"
            )
            raise InputError(
                f"{what}s overlap: {who} lies inside {what} {blk[sl][j]} (interpenetrating or "
                "duplicated blocks; blocks may only touch on their faces)"
            )


@dataclass(frozen=True)
class _Planes:
    """Face planes grouped by block: faces ``order[off[b]:off[b + 1]]`` bound block b."""

    order: IntArray
    off: IntArray
    point: FloatArray
    normal: FloatArray

    def signed(self, blk: IntArray, x: FloatArray) -> tuple[IntArray, IntArray, FloatArray]:
        """Signed distances of x[k] from every face plane of blk[k]: (row, face, distance)."""
        nfb = self.off[blk + 1] - self.off[blk]
        row = np.repeat(np.arange(len(blk)), nfb)
        face = self.order[ranges(self.off, blk)]
        d = np.einsum("kd,kd->k", x[row] - self.point[face], self.normal[face])
        return row, face, d


def _convex(planes: _Planes, inc_block: IntArray, x: FloatArray, tol: FloatArray, n: int):
    """Blocks whose every vertex lies on the inner side of every face plane (within tol)."""
    row, _, d = planes.signed(inc_block, x)
    out = d > tol[inc_block[row]]
    bad = np.zeros(n, bool)
    bad[inc_block[row[out]]] = True
    return ~bad


def _inside(
    planes: _Planes,
    blk: IntArray,
    x: FloatArray,
    tol: FloatArray,
    convex: np.ndarray,
    offsets: IntArray,
    nodes: IntArray,
    loc: FloatArray,
) -> int | None:
    """Index of the first point strictly inside its block, or None."""
    row, face, d = planes.signed(blk, x)
    starts = np.flatnonzero(np.r_[True, row[1:] != row[:-1]])
    dmax = np.maximum.reduceat(d, starts)
    dmin_abs = np.minimum.reduceat(np.abs(d), starts)
    # Inside every face plane: inside the block's kernel, so inside the block.
    hit = np.flatnonzero(dmax < -tol[blk])
    if len(hit):
        return int(hit[0])
    # A non-convex block: the winding number decides, away from its face planes.
    cand = np.flatnonzero(~convex[blk] & (dmin_abs > tol[blk]))
    if len(cand) == 0:
        return None
    sel = np.isin(row, cand)
    row, face = row[sel], face[sel]
    xr = x[row]
    ntri = offsets[face + 1] - offsets[face] - 2
    tp = np.repeat(np.arange(len(row)), ntri)
    k = np.arange(int(ntri.sum())) - np.repeat(np.cumsum(ntri) - ntri, ntri)
    base = offsets[face][tp]
    o = xr[tp]
    a = loc[nodes[base]] - o
    b = loc[nodes[base + k + 1]] - o
    c = loc[nodes[base + k + 2]] - o
    w = np.bincount(row[tp], _solid_angles(a, b, c), len(blk)) / (4 * np.pi)
    inside = np.flatnonzero(w[cand] > 0.5)
    return int(cand[inside[0]]) if len(inside) else None
