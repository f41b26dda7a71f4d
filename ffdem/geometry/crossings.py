"""Where a straight segment (a rock bolt) crosses the faces of a block system.

A reinforcement element runs from ``start`` to ``end``. Its mechanics act at
the joints it crosses (a fully grouted bolt: one spring at every crossing)
or at its two ends (an end-anchored bolt: one spring between the blocks that
hold its anchors), so what the mechanics need from the geometry is:

- every crossing of the segment with a contact polygon: the contact, the
  point, the parameter ``t`` along the segment and the two blocks;
- the blocks the segment passes through, in order (the first holds
  ``start``, the last ``end``);
- that the segment stays inside the model: it may begin or end on a
  boundary face (a bolt head on a tunnel wall) but not pass through one,
  which would take it through a void or out of the model.

:func:`bolt_path` computes that and raises :class:`~ffdem.errors.InputError`
saying what is wrong otherwise. Everything here is pure geometry on the
immutable :class:`~ffdem.geometry.BlockSystem`; lengths are compared with a
tolerance of ``1e-9`` times the model's length scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .blocksystem import BlockSystem
from .faces import FaceSet, FloatArray, IntArray, ranges

#: Relative tolerance on lengths (times the model's length scale).
REL_TOL = 1e-9


@dataclass(frozen=True, eq=False)
class FaceHits:
    """Crossings of one segment with a face set, ordered along the segment.

    Attributes
    ----------
    faces : (k,) int
        Face indices.
    t : (k,) float
        Parameters along the segment, ``p = start + t (end − start)``, in [0, 1].
    points : (k, 3) float, m
    on_edge : (k,) bool
        The point lies within the tolerance of the polygon's edge.
    """

    faces: IntArray
    t: FloatArray
    points: FloatArray
    on_edge: np.ndarray


@dataclass(frozen=True, eq=False)
class BoltPath:
    """The path of a segment through a block system (see :func:`bolt_path`).

    Attributes
    ----------
    start, end : (3,) float, m
    contacts : (k,) int
        The contacts crossed, in order from ``start`` to ``end``.
    t : (k,) float
        Their parameters along the segment, strictly inside (0, 1).
    points : (k, 3) float, m
        The crossing points.
    pairs : (k, 2) int
        ``system.contacts.pairs`` of the crossed contacts (block a, block b;
        the contact normal points from a to b).
    blocks : (k + 1,) int
        The blocks the segment passes through: ``blocks[0]`` holds ``start``,
        ``blocks[-1]`` holds ``end``.
    """

    start: FloatArray
    end: FloatArray
    contacts: IntArray
    t: FloatArray
    points: FloatArray
    pairs: IntArray
    blocks: IntArray

    @property
    def length(self) -> float:
        """Length of the segment, m."""
        return float(np.linalg.norm(self.end - self.start))

    @property
    def axis(self) -> FloatArray:
        """Unit vector from ``start`` to ``end``, (3,)."""
        d = self.end - self.start
        return np.asarray(d / np.linalg.norm(d))


def face_hits(faces: FaceSet, start: FloatArray, end: FloatArray, tol: float) -> FaceHits:
    """Crossings of the segment ``start → end`` with the polygons of ``faces``.

    A face is crossed where the segment meets its plane at ``t`` in [0, 1]
    (within ``tol``, a length in m) and the point lies inside the polygon or
    within ``tol`` of its edge (convex or not: the crossing number in the
    face's own frame). Faces the segment lies in (parallel within ``tol``) are
    not crossings.

    Returns
    -------
    FaceHits
        Ordered by ``t``.
    """
    d = end - start
    L = float(np.linalg.norm(d))
    n = faces.normals
    denom = n @ d
    dist = np.einsum("fd,fd->f", n, faces.centroids - start)  # signed distance of the plane
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(np.abs(denom) > tol, dist / denom, np.nan)
    tt = tol / L
    cand = np.flatnonzero((t >= -tt) & (t <= 1 + tt))
    t_c = np.clip(t[cand], 0.0, 1.0)
    p = start + t_c[:, None] * d
    # Bounding boxes first: a long bolt meets the planes of many faces it misses.
    off = faces.vertex_offsets
    lo = np.minimum.reduceat(faces.vertex_coords, off[:-1], axis=0)[cand] if len(cand) else p
    hi = np.maximum.reduceat(faces.vertex_coords, off[:-1], axis=0)[cand] if len(cand) else p
    near = np.all((p >= lo - tol) & (p <= hi + tol), axis=1)
    cand, t_c, p = cand[near], t_c[near], p[near]
    inside, edge = _in_polygons(faces, cand, p, tol)
    order = np.argsort(t_c[inside], kind="stable")
    return FaceHits(
        faces=cand[inside][order].astype(np.int64),
        t=t_c[inside][order],
        points=p[inside][order],
        on_edge=edge[inside][order],
    )


def _in_polygons(
    faces: FaceSet, idx: IntArray, p: FloatArray, tol: float
) -> tuple[np.ndarray, np.ndarray]:
    """(inside or on the edge, within ``tol`` of the edge) of points p (k, 3) in faces idx."""
    if not len(idx):
        return np.zeros(0, dtype=bool), np.zeros(0, dtype=bool)
    off = faces.vertex_offsets
    counts = off[idx + 1] - off[idx]
    v = ranges(off, idx)  # the vertices of each candidate, face by face
    owner = np.repeat(np.arange(len(idx)), counts)
    nxt = v + 1
    last = np.cumsum(counts) - 1
    nxt[last] = v[last - counts + 1]  # each polygon closes on its first vertex
    c = faces.centroids[idx][owner]
    s, b = faces.tangents[idx][owner], faces.bitangents[idx][owner]
    q = p[owner] - c

    def uv(x: FloatArray) -> tuple[FloatArray, FloatArray]:
        y = x - c
        return np.einsum("kd,kd->k", y, s), np.einsum("kd,kd->k", y, b)

    x0, y0 = uv(faces.vertex_coords[v])
    x1, y1 = uv(faces.vertex_coords[nxt])
    px, py = np.einsum("kd,kd->k", q, s), np.einsum("kd,kd->k", q, b)
    # Crossing number of a ray along +x from the point.
    up = (y0 <= py) != (y1 <= py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = x0 + (py - y0) * (x1 - x0) / (y1 - y0)
    cross = up & (px < xc)
    odd = np.bincount(owner, cross.astype(np.int64), len(idx)) % 2 == 1
    # Distance to each edge segment.
    ex, ey = x1 - x0, y1 - y0
    ll = ex * ex + ey * ey
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.clip(np.where(ll > 0, ((px - x0) * ex + (py - y0) * ey) / ll, 0.0), 0.0, 1.0)
    de = np.hypot(px - (x0 + u * ex), py - (y0 + u * ey))
    dmin = np.full(len(idx), np.inf)
    np.minimum.at(dmin, owner, de)
    edge = dmin <= tol
    return odd | edge, edge


def bolt_path(system: BlockSystem, start: FloatArray, end: FloatArray) -> BoltPath:
    """The contacts a straight bolt crosses and the blocks it passes through.

    Parameters
    ----------
    system : BlockSystem
    start, end : (3,) float, m
        The ends of the bolt (distinct).

    Returns
    -------
    BoltPath

    Raises
    ------
    InputError
        The segment has zero length; it crosses no joint (contact); an end
        lies on a joint; it passes through a boundary face between its ends
        (it leaves the model, e.g. across a void); it passes through the edge
        between polygons of different block pairs (ambiguous: move it); or
        the blocks on the two sides of consecutive crossings do not match
        (a gap in the model along the bolt).
    """
    L = float(np.linalg.norm(end - start))
    tol = REL_TOL * system.length_scale
    if not L > tol:
        raise InputError(f"the bolt has zero length (start = end = {tuple(start)})")
    tt = tol / L
    bnd = face_hits(system.boundary, start, end, tol)
    inner = (bnd.t > tt) & (bnd.t < 1 - tt)
    if inner.any():
        k = int(np.flatnonzero(inner)[0])
        raise InputError(
            f"the bolt leaves the model: it passes through boundary face {int(bnd.faces[k])} "
            f"(of block {int(system.boundary.blocks[bnd.faces[k]])}) at "
            f"{_pt(bnd.points[k])}, {bnd.t[k] * L:.4g} m from its start; a bolt must lie in "
            "the rock between its ends (it may start or end on a boundary face)"
        )
    hits = face_hits(system.contacts, start, end, tol)
    c = system.contacts
    at_end = (hits.t <= tt) | (hits.t >= 1 - tt)
    if at_end.any():
        k = int(np.flatnonzero(at_end)[0])
        raise InputError(
            f"an end of the bolt lies on joint (contact) {int(hits.faces[k])} at "
            f"{_pt(hits.points[k])}; move the end into a block"
        )
    keep = _distinct(hits, c.pairs, tol / L)
    if not len(keep):
        raise InputError(
            f"the bolt from {_pt(start)} to {_pt(end)} crosses no joint (no contact between "
            "blocks lies on it); a bolt acts only where it crosses joints"
        )
    idx = hits.faces[keep]
    pairs = c.pairs[idx]
    forward = (c.normals[idx] @ (end - start)) > 0  # crossing from block a into block b
    before = np.where(forward, pairs[:, 0], pairs[:, 1])
    after = np.where(forward, pairs[:, 1], pairs[:, 0])
    gap = np.flatnonzero(after[:-1] != before[1:])
    if len(gap):
        k = int(gap[0])
        raise InputError(
            f"the bolt leaves the model between {_pt(hits.points[keep][k])} and "
            f"{_pt(hits.points[keep][k + 1])}: it enters block {int(after[k])} through contact "
            f"{int(idx[k])} and the next joint it crosses (contact {int(idx[k + 1])}) does not "
            f"belong to that block"
        )
    return BoltPath(
        start=np.array(start, dtype=float),
        end=np.array(end, dtype=float),
        contacts=idx,
        t=hits.t[keep],
        points=hits.points[keep],
        pairs=pairs,
        blocks=np.concatenate([before[:1], after]).astype(np.int64),
    )


def _distinct(hits: FaceHits, pairs: IntArray, tt: float) -> IntArray:
    """Indices of ``hits`` to keep: one per crossing point.

    Two polygons met at the same point are either the same joint split in two
    (same block pair: one is kept) or the meeting edge of two joints between
    different pairs, where the bolt's blocks are ambiguous (an InputError).
    """
    keep: list[int] = []
    for k in range(len(hits.t)):
        if keep and hits.t[k] - hits.t[keep[-1]] <= tt:
            j = keep[-1]
            pa, pb = pairs[hits.faces[j]], pairs[hits.faces[k]]
            if set(pa.tolist()) == set(pb.tolist()):
                continue
            raise InputError(
                f"the bolt passes through the edge between contacts {int(hits.faces[j])} "
                f"(blocks {tuple(pa.tolist())}) and {int(hits.faces[k])} (blocks "
                f"{tuple(pb.tolist())}) at {_pt(hits.points[k])}: which blocks it joins there "
                "is ambiguous; move the bolt slightly"
            )
        keep.append(k)
    return np.asarray(keep, dtype=np.int64)


def _pt(p: FloatArray) -> str:
    """A point for messages."""
    return "(" + ", ".join(f"{float(x):.4g}" for x in p) + ")"


__all__ = ["REL_TOL", "BoltPath", "FaceHits", "bolt_path", "face_hits"]
