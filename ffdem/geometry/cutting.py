"""Cutting a convex region into blocks by joint sets (rock-mass models).

A joint set is a family of parallel planes given the way rock engineers give
them: dip δ and dip direction α (degrees; α clockwise from north, the +y
axis; x is east, z up), a spacing and a point on one of the planes. The upward
unit normal of the planes is::

    n = (sin δ sin α, sin δ cos α, cos δ)

and the planes are ``n·x = n·origin + k·spacing`` for every integer k whose
plane cuts the region. Every block is convex: it starts as the (convex)
region and is split plane by plane, each split being an exact clip of a convex
polyhedron by a plane (see ``docs/geometry.md``, "Cutting by joint sets").

Non-persistent sets (``JointSet(..., extent=(lower, upper))``) follow the
``range`` rule of 3DEC's ``jset``: sets are applied in the order given, and a
restricted set splits a block (by all of its planes that cross it) only when
the block's centroid, as the block stands before that set is applied, lies in
the box ``extent``. The joint planes then run through the whole of each block
they split (a block is never partly split; it stays convex), and the blocks
beside it meet the split pieces over non-conforming faces, which the contact
detection of :func:`ffdem.from_polyhedra` handles.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..errors import InputError
from .blocksystem import BlockSystem
from .faces import FloatArray, IntArray, ranges
from .polyhedra import from_polyhedra

# A convex block while it is being cut: its vertices, its faces (vertex index
# lists, counter-clockwise seen from outside) and the tag of each face (the
# joint set that made it, -1 for the region's own faces).
_Block = tuple[FloatArray, list[list[int]], list[int]]

# Tolerances relative to the region's diagonal L. A vertex within _ON_PLANE·L
# of a plane lies on it (round-off of computed vertices is ~1e-16·L). A plane
# that passes within _GRAZE·L of a vertex without passing through it does not
# cut that block: the cut would make vertices closer than the merge distance of
# from_polyhedra (1e-9·L) and slivers; the block stays whole, the neighbours
# that the plane does cut meet it over non-conforming faces, and the blocks
# still tile the region exactly.
_ON_PLANE = 1e-12
_GRAZE = 1e-8


def _sin_cos_deg(angle: float) -> tuple[float, float]:
    """sin and cos of an angle in degrees, exact at multiples of 90° (so axis sets are exact)."""
    a = float(angle) % 360.0
    exact = {0.0: (0.0, 1.0), 90.0: (1.0, 0.0), 180.0: (0.0, -1.0), 270.0: (-1.0, 0.0)}
    if a in exact:
        return exact[a]
    r = math.radians(a)
    return math.sin(r), math.cos(r)


@dataclass(frozen=True)
class JointSet:
    """A set of parallel joint planes.

    Parameters
    ----------
    dip : float, degrees
        Inclination of the planes from the horizontal, in [0, 90].
    dip_direction : float, degrees
        Azimuth of the line of steepest descent, clockwise from north (+y):
        90 is east (+x). Any finite value (taken modulo 360).
    spacing : float, m
        Normal distance between consecutive planes (> 0).
    origin : (3,) float, m
        A point on one of the planes.
    extent : ((3,), (3,)) float, m, optional
        ``(lower, upper)`` corners of an axis-aligned box: the set is then
        non-persistent and splits only the blocks whose centroid lies in that
        box (see :func:`cut_blocks`). None (default): persistent.

    Raises
    ------
    InputError
        For a dip outside [0, 90], a non-positive or non-finite spacing, a
        non-finite dip direction or origin, or an empty extent box.
    """

    dip: float
    dip_direction: float
    spacing: float
    origin: Sequence[float] = (0.0, 0.0, 0.0)
    extent: tuple[Sequence[float], Sequence[float]] | None = None

    def __post_init__(self) -> None:
        def bad(msg: str) -> InputError:
            return InputError(f"{self!r}: {msg}")

        for name in ("dip", "dip_direction", "spacing"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise bad(f"{name} must be a number, got {v!r}")
            if not math.isfinite(float(v)):
                raise bad(f"{name} must be finite, got {v!r}")
        if not 0.0 <= float(self.dip) <= 90.0:
            raise bad(f"dip must be within [0, 90] degrees, got {self.dip}")
        if float(self.spacing) <= 0.0:
            raise bad(f"spacing must be positive, got {self.spacing}")
        try:
            o = np.asarray(self.origin, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise bad(f"origin must be 3 finite numbers, got {self.origin!r}") from exc
        if o.shape != (3,) or not np.all(np.isfinite(o)):
            raise bad(f"origin must be 3 finite numbers, got {self.origin!r}")
        # Plain tuples: the set stays hashable and comparable whatever was passed.
        object.__setattr__(self, "origin", tuple(float(v) for v in o))
        if self.extent is not None:
            try:
                lo, hi = (np.asarray(c, dtype=np.float64) for c in self.extent)
            except (TypeError, ValueError) as exc:
                raise bad(f"extent must be (lower (3,), upper (3,)), got {self.extent!r}") from exc
            if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite([lo, hi])):
                raise bad(f"extent must be (lower (3,), upper (3,)), got {self.extent!r}")
            if np.any(hi <= lo):
                raise bad(f"extent box is empty: upper {hi.tolist()} <= lower {lo.tolist()}")
            object.__setattr__(self, "extent", (tuple(lo.tolist()), tuple(hi.tolist())))

    @property
    def normal(self) -> FloatArray:
        """Upward unit normal (3,) of the planes."""
        sd, cd = _sin_cos_deg(self.dip)
        sa, ca = _sin_cos_deg(self.dip_direction)
        return np.array([sd * sa, sd * ca, cd])

    def offset(self) -> float:
        """``n·origin`` (m): the offset of the plane through ``origin``."""
        return float(self.normal @ np.asarray(self.origin, dtype=np.float64))


def box_region(lower: Any, upper: Any) -> tuple[FloatArray, list[list[int]]]:
    """Vertices (8, 3) and outward-ordered faces of the box ``lower``–``upper``.

    Raises
    ------
    InputError
        For corners that are not 3 finite numbers or a box of zero or negative size.
    """
    try:
        lo = np.asarray(lower, dtype=np.float64)
        hi = np.asarray(upper, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(
            f"box region corners must be 3 numbers each, got {lower!r}, {upper!r}"
        ) from exc
    if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite([lo, hi])):
        raise InputError(
            f"box region corners must be 3 finite numbers each, got {lower!r}, {upper!r}"
        )
    if np.any(hi <= lo):
        raise InputError(
            f"degenerate region: box upper corner {hi.tolist()} is not above lower {lo.tolist()} "
            "on every axis"
        )
    bits = np.array([[i & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)])
    verts = lo + bits * (hi - lo)
    # Vertex i has bits (x, y, z) = (i & 1, i >> 1 & 1, i >> 2 & 1).
    faces = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]]
    return verts, faces


def volume_centroid(verts: FloatArray, faces: Sequence[Sequence[int]]) -> tuple[float, FloatArray]:
    """Volume (m³) and centroid (3,) of a closed polyhedron with outward-ordered faces.

    Sums signed tetrahedra from a reference point (the vertex mean) to each
    face's fan triangles (divergence theorem; exact for planar faces).
    """
    ref = verts.mean(axis=0)
    vol = 0.0
    mom = np.zeros(3)
    for f in faces:
        P = verts[list(f)] - ref
        a, b, c = P[0], P[1:-1], P[2:]
        v = np.einsum("kd,kd->k", np.cross(b, c), np.broadcast_to(a, b.shape)) / 6.0
        vol += float(v.sum())
        mom += ((a + b + c) / 4.0 * v[:, None]).sum(axis=0)
    return vol, ref + mom / vol if vol != 0 else ref


def _check_polyhedron(vertices: Any, faces: Any) -> tuple[FloatArray, list[list[int]]]:
    """Validate a convex polyhedron region (vertices, faces) and return it as arrays/lists."""
    try:
        V = np.asarray(vertices, dtype=np.float64)
        F = [[int(i) for i in f] for f in faces]
    except (TypeError, ValueError) as exc:
        raise InputError(f"polyhedron region must be (vertices (P, 3), faces), got {exc}") from exc
    if V.ndim != 2 or V.shape[1] != 3 or len(V) < 4 or not np.all(np.isfinite(V)):
        raise InputError(f"polyhedron region vertices must be (P >= 4, 3) finite, got {V.shape}")
    if len(F) < 4 or any(len(f) < 3 for f in F):
        raise InputError("degenerate region: a polyhedron needs >= 4 faces of >= 3 vertices")
    if any(i < 0 or i >= len(V) for f in F for i in f):
        raise InputError("polyhedron region: a face refers to a vertex index out of range")
    used = sorted({i for f in F for i in f})
    remap = {old: new for new, old in enumerate(used)}
    V = V[used]
    F = [[remap[i] for i in f] for f in F]
    size = float(np.linalg.norm(np.ptp(V, axis=0)))
    vol, _ = volume_centroid(V, F)
    if not vol > 1e-12 * size**3:
        raise InputError(
            f"degenerate region: polyhedron volume is {vol:.3g} m³ (flat, or faces ordered "
            "clockwise seen from outside)"
        )
    for k, f in enumerate(F):
        P = V[f]
        area_vec = 0.5 * np.cross(P, np.roll(P, -1, axis=0)).sum(axis=0)
        n = area_vec / np.linalg.norm(area_vec)
        outside = (V - P.mean(axis=0)) @ n
        if outside.max() > 1e-9 * size:
            raise InputError(
                f"polyhedron region is not convex (or face {k} is not planar / mis-ordered): "
                f"a vertex lies {outside.max():.3g} m outside the plane of face {k}"
            )
    return V, F


def split_block(
    block: _Block,
    n: FloatArray,
    d: float,
    eps: float,
    tag: int,
    frame: tuple[FloatArray, FloatArray] | None = None,
    graze: float = 0.0,
) -> tuple[_Block, _Block] | None:
    """Split a convex block by the plane ``n·x = d`` into (below, above); None if it does not cut.

    Vertices within ``eps`` (m) of the plane count as on it; if some vertex
    lies off the plane but within ``graze`` (m), the block is not cut (None).
    Each face is
    clipped on both sides (Sutherland–Hodgman against one plane); the new
    edge points are computed once per edge, so the faces of a block share
    their vertices exactly. The cut section closes both pieces with a face
    tagged ``tag``: outward normal +n for the piece below, −n above.
    ``frame`` is an in-plane orthonormal pair ``(e1, e2)`` with ``e1 × e2 = n``
    (computed when omitted).
    """
    V, faces, tags = block
    s = V @ n - d
    a = np.abs(s)
    s[a <= eps] = 0.0
    if s.max() <= 0.0 or s.min() >= 0.0 or np.any((a > eps) & (a < graze)):
        return None
    sl = s.tolist()
    nv = len(V)
    new_pts: list[FloatArray] = []
    edge_pt: dict[tuple[int, int], int] = {}

    def cut(i: int, j: int) -> int:
        key = (i, j) if i < j else (j, i)
        k = edge_pt.get(key)
        if k is None:
            a, b = key
            t = sl[a] / (sl[a] - sl[b])
            new_pts.append(V[a] + t * (V[b] - V[a]))
            k = nv + len(new_pts) - 1
            edge_pt[key] = k
        return k

    lo_f: list[list[int]] = []
    lo_t: list[int] = []
    hi_f: list[list[int]] = []
    hi_t: list[int] = []
    for f, tg in zip(faces, tags, strict=True):
        lo: list[int] = []
        hi: list[int] = []
        lo_in = hi_in = False
        m = len(f)
        for q in range(m):
            i, j = f[q], f[(q + 1) % m]
            si, sj = sl[i], sl[j]
            if si <= 0.0:
                lo.append(i)
                lo_in = lo_in or si < 0.0
            if si >= 0.0:
                hi.append(i)
                hi_in = hi_in or si > 0.0
            if (si < 0.0 < sj) or (sj < 0.0 < si):
                k = cut(i, j)
                lo.append(k)
                hi.append(k)
        # A part with no vertex strictly on its side is a sliver along the plane: dropped.
        if lo_in and len(lo) >= 3:
            lo_f.append(lo)
            lo_t.append(tg)
        if hi_in and len(hi) >= 3:
            hi_f.append(hi)
            hi_t.append(tg)

    W = np.vstack([V, np.array(new_pts)]) if new_pts else V
    on = [i for i in range(nv) if sl[i] == 0.0] + list(range(nv, len(W)))
    P = W[on]
    c = P.mean(axis=0)
    e1, e2 = plane_frame(n) if frame is None else frame
    ang = np.arctan2((P - c) @ e2, (P - c) @ e1)
    cap = [on[i] for i in np.argsort(ang)]  # counter-clockwise about +n
    lo_f.append(cap)
    lo_t.append(tag)
    hi_f.append(cap[::-1])
    hi_t.append(tag)
    return _compact(W, lo_f, lo_t), _compact(W, hi_f, hi_t)


def plane_frame(n: FloatArray) -> tuple[FloatArray, FloatArray]:
    """In-plane unit vectors ``(e1, e2)`` with ``e1 × e2 = n`` for a unit normal ``n``."""
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def _compact(W: FloatArray, faces: list[list[int]], tags: list[int]) -> _Block:
    """Keep only the vertices the faces use, renumbered."""
    used = sorted({i for f in faces for i in f})
    remap = {old: new for new, old in enumerate(used)}
    return W[used], [[remap[i] for i in f] for f in faces], tags


def _split_by_set(
    block: _Block, n: FloatArray, d0: float, h: float, size: float, tag: int
) -> list[_Block]:
    """All pieces of a block cut by the planes ``n·x = d0 + k h`` that cross it, bottom to top."""
    eps, graze = _ON_PLANE * size, _GRAZE * size
    p = block[0] @ n
    k_lo = math.ceil((float(p.min()) + eps - d0) / h)
    k_hi = math.floor((float(p.max()) - eps - d0) / h)
    out = []
    rest = block
    frame = plane_frame(n)
    for k in range(k_lo, k_hi + 1):
        parts = split_block(rest, n, d0 + k * h, eps, tag, frame, graze)
        if parts is None:
            continue
        out.append(parts[0])
        rest = parts[1]
    out.append(rest)
    return out


def _in_box(x: FloatArray, box: tuple[Sequence[float], Sequence[float]]) -> bool:
    lo, hi = (np.asarray(c, dtype=np.float64) for c in box)
    return bool(np.all(x >= lo) and np.all(x <= hi))


def cut_region(region: Any, joint_sets: Sequence[JointSet]) -> tuple[list[_Block], float]:
    """The convex blocks of ``region`` cut by ``joint_sets`` and the region's diagonal (m).

    Pure geometry (no contacts): see :func:`cut_blocks` for the semantics.
    The cut is made in coordinates relative to the centre of the region's
    bounding box and the blocks are moved back at the end: at georeferenced
    coordinates (1e6 m) ``n·x − d`` loses ~1e-9 m to cancellation, a hundred
    times the on-plane tolerance, so vertices on a plane would not count as on
    it and grazing planes would leave blocks uncut that the same scene at the
    origin cuts.
    """
    V, F = parse_region(region)
    if isinstance(joint_sets, JointSet):
        joint_sets = [joint_sets]
    sets = list(joint_sets)
    for k, js in enumerate(sets):
        if not isinstance(js, JointSet):
            raise InputError(f"joint_sets[{k}] must be an ffdem.JointSet, got {js!r}")
    size = float(np.linalg.norm(np.ptp(V, axis=0)))
    centre = 0.5 * (V.min(axis=0) + V.max(axis=0))
    blocks: list[_Block] = [(V - centre, F, [-1] * len(F))]
    for k, js in enumerate(sets):
        n, h = js.normal, float(js.spacing)
        # Offset of the set's planes in the local frame, reduced to one spacing
        # so that the plane numbers k stay small (d0 + k h is then exact enough).
        d0 = math.remainder(float(n @ (np.asarray(js.origin) - centre)), h)
        nxt: list[_Block] = []
        for b in blocks:
            if js.extent is not None:
                c = volume_centroid(b[0], b[1])[1] + centre
                if not _in_box(c, js.extent):
                    nxt.append(b)
                    continue
            nxt.extend(_split_by_set(b, n, d0, h, size, k))
        blocks = nxt
    return [(b[0] + centre, b[1], b[2]) for b in blocks], size


def parse_region(region: Any) -> tuple[FloatArray, list[list[int]]]:
    """``(lower, upper)`` box or ``(vertices, faces)`` convex polyhedron → (vertices, faces).

    Raises
    ------
    InputError
        For anything else, a degenerate box or polyhedron, or a non-convex one.
    """
    try:
        first, second = region
    except (TypeError, ValueError) as exc:
        raise InputError(
            f"region must be (lower (3,), upper (3,)) or (vertices (P, 3), faces), got {region!r}"
        ) from exc
    if np.ndim(first) == 1 and np.ndim(second) == 1 and np.size(second) == 3:
        return box_region(first, second)
    return _check_polyhedron(first, second)


def blocks_to_polyhedra(
    blocks: Sequence[_Block],
) -> tuple[FloatArray, list[list[list[int]]], IntArray]:
    """Global ``(vertices, faces per block, block_offsets)`` for :func:`ffdem.from_polyhedra`.

    Each block keeps its own vertices (``block_offsets[b]`` is its first one).
    """
    counts = [len(b[0]) for b in blocks]
    offsets = np.zeros(len(blocks) + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    verts = np.vstack([b[0] for b in blocks]) if blocks else np.zeros((0, 3))
    faces = [
        [[int(o) + i for i in f] for f in b[1]] for b, o in zip(blocks, offsets[:-1], strict=True)
    ]
    return verts, faces, offsets


def _face_planes(blocks: Sequence[_Block]) -> tuple[IntArray, FloatArray, FloatArray, IntArray]:
    """Face planes of all blocks.

    Returns ``(offsets by block (N + 1,), unit normals (F, 3), offsets n·x (F,), tags (F,))``.
    """
    counts = np.array([len(b[1]) for b in blocks], dtype=np.int64)
    offsets = np.zeros(len(blocks) + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    verts, faces, _ = blocks_to_polyhedra(blocks)
    flat = [f for b in faces for f in b]
    nv = np.array([len(f) for f in flat], dtype=np.int64)
    idx = np.fromiter((i for f in flat for i in f), dtype=np.int64, count=int(nv.sum()))
    starts = np.zeros(len(flat), dtype=np.int64)
    np.cumsum(nv[:-1], out=starts[1:])
    # Next vertex of each face corner (wrapping at the face's end), for Newell's rule.
    nxt = np.arange(len(idx)) + 1
    nxt[starts + nv - 1] = starts
    P, Q = verts[idx], verts[idx[nxt]]
    mean = np.add.reduceat(P, starts, axis=0) / nv[:, None]
    # Newell's rule on coordinates relative to each face's mean: on absolute
    # ones a face of 1e-10 m² at 100 m from the origin has its normal off by
    # 1e-3 rad (cancellation in P × Q), and its contact then matches no face.
    corner_mean = np.repeat(mean, nv, axis=0)
    area_vec = np.add.reduceat(np.cross(P - corner_mean, Q - corner_mean), starts, axis=0)
    normals = area_vec / np.linalg.norm(area_vec, axis=1, keepdims=True)
    dist = np.einsum("fd,fd->f", normals, mean)
    tags = np.fromiter((t for b in blocks for t in b[2]), dtype=np.int64, count=len(flat))
    return offsets, normals, dist, tags


def contact_tags(system: BlockSystem, blocks: Sequence[_Block], tol: float) -> IntArray:
    """The tag of the face of ``pairs[:, 0]`` that each contact lies on, shape (M,).

    A contact lies in the plane of one face of its first block (the face whose
    outward normal is the contact normal); faces of one convex block have
    distinct planes, so the match is unique.

    Raises
    ------
    RuntimeError
        If some contact matches no face (an internal inconsistency).
    """
    c = system.contacts
    if c.n_contacts == 0:
        return np.zeros(0, dtype=np.int64)
    offsets, normals, dist, tags = _face_planes(blocks)
    a = c.pairs[:, 0]
    cand = ranges(offsets, a)
    owner = np.repeat(np.arange(c.n_contacts), offsets[a + 1] - offsets[a])
    aligned = np.einsum("kd,kd->k", normals[cand], c.normals[owner]) > 1.0 - 1e-8
    inplane = np.abs(np.einsum("kd,kd->k", normals[cand], c.centroids[owner]) - dist[cand]) <= tol
    hit = aligned & inplane
    out = np.full(c.n_contacts, -2, dtype=np.int64)
    out[owner[hit]] = tags[cand[hit]]
    if np.any(out == -2):
        k = int(np.flatnonzero(out == -2)[0])
        raise RuntimeError(f"contact {k} lies on no face of block {a[k]} (internal error)")
    return out


def cut_blocks(region: Any, joint_sets: Sequence[JointSet] | JointSet) -> BlockSystem:
    """Cut a box or a convex polyhedron into blocks by joint sets.

    Parameters
    ----------
    region : ``(lower (3,), upper (3,))`` or ``(vertices (P, 3), faces)``
        An axis-aligned box, or a convex polyhedron whose faces are vertex
        index lists ordered counter-clockwise seen from outside (m).
    joint_sets : sequence of :class:`JointSet`
        Applied in this order. A persistent set cuts the whole region along
        every plane ``n·x = n·origin + k·spacing`` that crosses it. A set with
        an ``extent`` box splits (by all of its planes) only the blocks whose
        centroid, as they stand before that set is applied, lies in the box,
        like the ``range`` of 3DEC's ``jset``; the planes then cross such a
        block completely, so blocks stay convex and their neighbours meet them
        over non-conforming faces.

    Returns
    -------
    BlockSystem
        Convex blocks with their face-to-face contacts (from
        :func:`ffdem.from_polyhedra`), in the order they are produced. Per block,
        ``cell_data["joint_set"]`` is the set whose plane cut it last (-1: not
        cut) and ``cell_data[f"slab_{k}"]`` is ``floor((n_k·c − n_k·origin_k) /
        spacing_k)``, the slab of set ``k`` that holds the block centroid c.
        Per contact, ``contact_data["joint_set"]`` is the set whose plane the
        contact lies on (-1: none), so ``model.set_law(system.contact_data
        ["joint_set"] == k, law)`` gives set k its own law.

    Raises
    ------
    InputError
        For a region that is not a box or convex polyhedron, a degenerate
        (zero-size) region, or an item of ``joint_sets`` that is not a
        :class:`JointSet` (bad dips and spacings are refused when the
        :class:`JointSet` is made, naming the set).
    """
    if isinstance(joint_sets, JointSet):
        joint_sets = [joint_sets]
    sets = list(joint_sets)
    blocks, size = cut_region(region, sets)
    verts, faces, _ = blocks_to_polyhedra(blocks)
    system = from_polyhedra(verts, faces)
    tags = contact_tags(system, blocks, 1e-6 * size)
    cell_data = dict(system.cell_data)
    last = np.array([max((t for t in b[2] if t >= 0), default=-1) for b in blocks], dtype=np.int64)
    cell_data["joint_set"] = last
    for k, js in enumerate(sets):
        # Differences first: n·c − n·origin would cancel at georeferenced coordinates.
        rel = ((system.centroids - np.asarray(js.origin)) @ js.normal) / float(js.spacing)
        cell_data[f"slab_{k}"] = np.floor(rel).astype(np.int64)
    contact_data = dict(system.contact_data)
    contact_data["joint_set"] = tags
    return replace(system, cell_data=cell_data, contact_data=contact_data)
