"""Planar polygon faces: area, centroid, normal, in-plane frame and quadrature.

Every contact and boundary face of a block system is a planar polygon. The
face-spring integrand (docs/theory.md §2) is a polynomial of degree 2 in the
point ``p``, so each face carries a quadrature rule exact for degree 2. Two
families (argument ``rule``):

- ``"lobatto"`` (default): points on the vertices and edges of the face, so
  that the resultant of a compressive traction can reach the edge and a hinge
  forms there (docs/nonlinear.md). Convex quadrilaterals: 3 × 3 Gauss–Lobatto
  through the bilinear map (exact for degree 3 per direction); triangles: 7
  points at the vertices (weight A/20), mid-edges (2A/15) and centroid
  (9A/20), exact for degree 3; non-convex quadrilaterals: two triangles split
  at the reflex vertex; pentagons and up: the fan of triangles about the
  vertex mean, each with the 7-point rule.
- ``"gauss"``: interior points only: 2 × 2 Gauss on convex quadrilaterals,
  the 3-point rule (barycentric 2/3, 1/6, 1/6) on triangles, split
  quadrilaterals and fan triangles.

For a planar quadrilateral the Jacobian of the bilinear map is linear in
(ξ, η), so a degree-2 polynomial of the physical point times the Jacobian has
degree ≤ 3 in each of ξ and η, which both quadrilateral rules integrate
exactly. Either rule therefore gives the same elastic stiffness; they differ
only where a nonlinear joint is evaluated point by point.

All functions are vectorised over faces; faces are grouped by vertex count.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

_G = 1.0 / np.sqrt(3.0)
_GAUSS_2x2 = np.array([[-_G, -_G], [_G, -_G], [_G, _G], [-_G, _G]])
_TRI_BARY = np.array([[2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3]])
# 7-point rule on a triangle: vertices, mid-edges and centroid (exact for degree 3).
_TRI7_BARY = np.array(
    [
        [1, 0, 0],
        [0, 1, 0],
        [0, 0, 1],
        [0.5, 0.5, 0],
        [0, 0.5, 0.5],
        [0.5, 0, 0.5],
        [1 / 3, 1 / 3, 1 / 3],
    ]
)
_TRI7_W = np.array([1 / 20, 1 / 20, 1 / 20, 2 / 15, 2 / 15, 2 / 15, 9 / 20])
#: Face rules: ``"lobatto"`` has points on the polygon's vertices and edges
#: (hinges can form at the edge), ``"gauss"`` only interior points.
RULES = ("lobatto", "gauss")


def _readonly(*arrays: np.ndarray) -> None:
    for a in arrays:
        a.setflags(write=False)


@dataclass(frozen=True, eq=False)
class FaceSet:
    """A set of planar polygon faces with their quadrature.

    Attributes
    ----------
    vertex_offsets : (F + 1,) int
        Face ``f`` has the vertices ``vertex_coords[vertex_offsets[f]:vertex_offsets[f + 1]]``.
    vertex_coords : (V, 3) float, m
        Polygon vertices, counter-clockwise about the normal.
    areas : (F,) float, m²
    centroids : (F, 3) float, m
    normals : (F, 3) float
        Unit normals (right-hand rule on the vertex order).
    tangents, bitangents : (F, 3) float
        In-plane unit vectors ``s`` and ``t = n × s``; ``(n, s, t)`` is right-handed.
    qp_offsets : (F + 1,) int
        Face ``f`` has the quadrature points ``qp_offsets[f]:qp_offsets[f + 1]``.
    qp_points : (Q, 3) float, m
    qp_weights : (Q,) float, m²
        They sum to the face area and integrate degree-2 polynomials exactly.
    qp_face : (Q,) int
        The face each point belongs to.
    """

    vertex_offsets: IntArray
    vertex_coords: FloatArray
    areas: FloatArray
    centroids: FloatArray
    normals: FloatArray
    tangents: FloatArray
    bitangents: FloatArray
    qp_offsets: IntArray
    qp_points: FloatArray
    qp_weights: FloatArray
    qp_face: IntArray

    @property
    def n_faces(self) -> int:
        return int(self.areas.shape[0])

    def second_moments(self) -> FloatArray:
        """Central second moments ``∫ (p - c)(p - c)ᵀ dA``, shape (F, 3, 3), m⁴."""
        d = self.qp_points - self.centroids[self.qp_face]
        prod = self.qp_weights[:, None, None] * d[:, :, None] * d[:, None, :]
        return np.add.reduceat(prod, self.qp_offsets[:-1], axis=0)


def ranges(offsets: IntArray, idx: IntArray) -> IntArray:
    """Concatenation of ``arange(offsets[i], offsets[i + 1])`` for ``i`` in ``idx``."""
    idx = np.asarray(idx, dtype=np.int64)
    cnt = offsets[idx + 1] - offsets[idx]
    starts = np.repeat(offsets[idx] - np.cumsum(cnt) + cnt, cnt)
    return (starts + np.arange(int(cnt.sum()))).astype(np.int64)


def _tri_rule(tris: FloatArray, area: FloatArray, rule: str) -> tuple[FloatArray, FloatArray]:
    """Points and weights on triangles ``tris`` (F, T, 3, 3) of signed areas (F, T).

    ``"gauss"``: the 3 interior points (exact for degree 2); ``"lobatto"``: the
    7 points at vertices, mid-edges and centroid (exact for degree 3).
    """
    bary, wb = (_TRI_BARY, np.full(3, 1 / 3)) if rule == "gauss" else (_TRI7_BARY, _TRI7_W)
    pts = np.einsum("qk,ftkd->ftqd", bary, tris)
    w = area[:, :, None] * wb
    nf = tris.shape[0]
    return pts.reshape(nf, -1, 3), w.reshape(nf, -1)


def _fan_rule(P: FloatArray, rule: str = "gauss") -> tuple[FloatArray, FloatArray]:
    """Triangle rule on the fan of triangles about the vertex mean; P is (F, nv, 3).

    With ``"lobatto"`` the vertex mean, shared vertices and spoke midpoints
    appear once per triangle (the same point twice has the same law response,
    so this only costs evaluations).
    """
    m = P.mean(axis=1, keepdims=True)
    a = P
    b = np.roll(P, -1, axis=1)
    mm = np.broadcast_to(m, P.shape)
    tri = np.stack([mm, a, b], axis=2)  # (F, nv, 3 vertices, 3)
    area_vec = 0.5 * np.cross(a - mm, b - mm)
    # Signed areas: a non-convex fan still integrates exactly when signs are kept.
    total = area_vec.sum(axis=1)
    nrm = total / np.linalg.norm(total, axis=1, keepdims=True)
    tri_area = np.einsum("fnd,fd->fn", area_vec, nrm)
    return _tri_rule(tri, tri_area, rule)


def _lobatto_1d(order: int) -> tuple[FloatArray, FloatArray]:
    """Gauss–Lobatto nodes and weights on [-1, 1] (ends included), exact for degree 2n − 3."""
    leg = np.polynomial.legendre.Legendre.basis(order - 1)
    x = np.concatenate([[-1.0], np.sort(leg.deriv().roots().real), [1.0]])
    w = 2.0 / (order * (order - 1) * leg(x) ** 2)
    return x, w


def _combine(N: FloatArray, P: FloatArray) -> FloatArray:
    """``einsum("qn,fnd->fqd", N, P)``: (F, q, 3) combinations of the nodes P (F, n, 3).

    The same sum in the same order (from 0, node 0 first), so the same bits as
    that einsum, whose loop over a length-4 axis is 2-3× slower than these
    q × n whole-column products (measured on 16k faces; this is most of the
    time of a 10⁶-block :func:`ffdem.box_grid`).
    """
    nf, nn, nd = P.shape
    cols = [np.ascontiguousarray(P[:, k, :]) for k in range(nn)]
    out = np.empty((nf, N.shape[0], nd))
    acc = np.empty((nf, nd))
    tmp = np.empty((nf, nd))
    for q in range(N.shape[0]):
        acc.fill(0.0)
        for k in range(nn):
            np.multiply(N[q, k], cols[k], out=tmp)
            acc += tmp
        out[:, q, :] = acc
    return out


def _gauss_quad_rule(
    P: FloatArray, normal: FloatArray, order: int = 2, rule: str = "gauss"
) -> tuple[FloatArray, FloatArray]:
    """order × order Gauss (or Gauss–Lobatto) points on planar quads (F, 4, 3), bilinear map."""
    if order == 2 and rule == "gauss":
        xi, eta = _GAUSS_2x2[:, 0], _GAUSS_2x2[:, 1]
        wq = np.ones(4)
    else:
        g, gw = np.polynomial.legendre.leggauss(order) if rule == "gauss" else _lobatto_1d(order)
        eta, xi = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
        wq = np.outer(gw, gw).ravel()
    N = 0.25 * np.stack(
        [(1 - xi) * (1 - eta), (1 + xi) * (1 - eta), (1 + xi) * (1 + eta), (1 - xi) * (1 + eta)],
        axis=1,
    )  # (4 points, 4 nodes)
    dxi = 0.25 * np.stack([-(1 - eta), (1 - eta), (1 + eta), -(1 + eta)], axis=1)
    deta = 0.25 * np.stack([-(1 - xi), -(1 + xi), (1 + xi), (1 - xi)], axis=1)
    pts = _combine(N, P)
    j_xi = _combine(dxi, P)
    j_eta = _combine(deta, P)
    jac = np.einsum("fqd,fd->fq", np.cross(j_xi, j_eta), normal)
    return pts, jac * wq


def _split_quad_rule(
    P: FloatArray, normal: FloatArray, rule: str = "gauss"
) -> tuple[FloatArray, FloatArray]:
    """Non-convex planar quads: split at the reflex vertex into two triangles.

    Both triangles have positive area, so every weight is positive (the bilinear
    Gauss rule and a fan about the vertex mean would give negative weights).
    """
    prev, nxt = np.roll(P, 1, axis=1), np.roll(P, -1, axis=1)
    turn = np.einsum("fnd,fd->fn", np.cross(P - prev, nxt - P), normal)
    r = np.argmin(turn, axis=1)
    order = (r[:, None] + np.arange(4)) % 4
    Q = np.take_along_axis(P, order[:, :, None], axis=1)
    tris = np.stack([Q[:, [0, 1, 2]], Q[:, [0, 2, 3]]], axis=1)  # (F, 2, 3, 3)
    area = 0.5 * np.einsum(
        "ftd,fd->ft", np.cross(tris[:, :, 1] - tris[:, :, 0], tris[:, :, 2] - tris[:, :, 0]), normal
    )
    return _tri_rule(tris, area, rule)


#: Most points per direction a face rule takes.
MAX_FACE_POINTS = 64


def check_rule(rule: str, quad_order: int | None) -> int:
    """Validated points per direction on quadrilaterals for ``rule`` (default when None).

    Raises
    ------
    InputError
        For an unknown rule, or fewer points than give the elastic stiffness
        exactly (2 Gauss, 3 Gauss–Lobatto points per direction).
    """
    if not isinstance(rule, str) or rule not in RULES:
        raise InputError(f"unknown face rule {rule!r}; use one of {RULES}")
    least = 3 if rule == "lobatto" else 2
    if quad_order is None:
        return least
    if isinstance(quad_order, bool) or not isinstance(quad_order, (int, np.integer)):
        raise InputError(f"face points must be an integer >= {least}, got {quad_order!r}")
    if quad_order < least:
        raise InputError(
            f"face points must be >= {least} for the {rule!r} rule (exact stiffness), "
            f"got {quad_order}"
        )
    if quad_order > MAX_FACE_POINTS:  # n² points per face: beyond this only memory runs out
        raise InputError(f"face points must be <= {MAX_FACE_POINTS}, got {quad_order}")
    return int(quad_order)


def build_faces(
    vertex_offsets: IntArray,
    vertex_coords: FloatArray,
    *,
    planarity_tol: float = 1e-6,
    labels: Callable[[int], str] | None = None,
    quad_order: int | None = None,
    rule: str = "lobatto",
    origin: FloatArray | None = None,
) -> FaceSet:
    """Compute geometry and quadrature of planar polygons.

    Parameters
    ----------
    vertex_offsets : (F + 1,) int
    vertex_coords : (V, 3) float, m
        Vertices of each polygon in order (counter-clockwise about the wanted normal).
    planarity_tol : float
        Largest allowed distance of a vertex from the face plane, relative to
        the square root of the face area.
    labels : callable, optional
        ``labels(f)`` describes face ``f``; used to name it in error messages.
    quad_order : int, optional
        Points per direction on convex quadrilaterals (default 3 for
        ``"lobatto"``, 2 for ``"gauss"``: the fewest that give the elastic
        stiffness exactly; more points resolve slip and opening fronts of
        nonlinear joints more finely, like 3DEC sub-contacts).
    rule : {"lobatto", "gauss"}
        ``"lobatto"`` (default) puts points on the vertices and edges of every
        face (Gauss–Lobatto on quadrilaterals, vertices + mid-edges + centroid
        on triangles and fan triangles), so that the resultant of a
        compressive traction can reach the face's edge and a hinge forms
        there; ``"gauss"`` keeps interior points only (the resultant stays
        inside their hull: a block topples early). See ``docs/nonlinear.md``.
    origin : (3,) float, m, optional
        When given, ``vertex_coords`` are relative to this point (model-local
        coordinates) and the returned positions (vertices, centroids,
        quadrature points) are ``origin +`` the local ones. Areas, normals and
        weights never see the absolute coordinates, so a model far from the
        global origin (georeferenced) gets the same ones as at the origin.

    Notes
    -----
    Every face is computed relative to its own first vertex, so cross
    products and areas are formed from differences of the face's size, not
    from absolute coordinates (see ``docs/geometry.md``, "Georeferenced
    coordinates").

    Raises
    ------
    InputError
        For non-finite coordinates, polygons with fewer than 3 vertices, zero
        area, or vertices off the face plane beyond ``planarity_tol``.
    """
    quad_order = check_rule(rule, quad_order)
    # Copies: the results are frozen and must not freeze the caller's arrays.
    offsets = np.array(vertex_offsets, dtype=np.int64)
    coords = np.array(vertex_coords, dtype=np.float64)
    nf = offsets.shape[0] - 1
    counts = np.diff(offsets)
    o = np.zeros(3) if origin is None else np.asarray(origin, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(o)):
        raise InputError(f"origin must be 3 finite numbers, got {origin!r}")

    def name(f: int) -> str:
        return labels(f) if labels is not None else f"face {f}"

    if not np.all(np.isfinite(coords)):
        bad = int(np.flatnonzero(~np.isfinite(coords).all(axis=1))[0])
        f = int(np.searchsorted(offsets, bad, side="right") - 1)
        raise InputError(f"{name(f)} has a non-finite vertex coordinate: {coords[bad]}")
    if nf and counts.min() < 3:
        f = int(np.argmin(counts))
        raise InputError(f"{name(f)} has {counts[f]} vertices; a face needs at least 3")

    # Face-local coordinates: each face relative to its first vertex.
    base = coords[offsets[:-1]] if nf else np.zeros((0, 3))
    local = coords - np.repeat(base, counts, axis=0)

    areas = np.empty(nf)
    centroids = np.empty((nf, 3))
    normals = np.empty((nf, 3))
    tangents = np.empty((nf, 3))
    n_qp = np.empty(nf, dtype=np.int64)
    rules: list[tuple[IntArray, FloatArray, FloatArray]] = []

    for nv in np.unique(counts):
        idx = np.flatnonzero(counts == nv)
        P = local[offsets[idx][:, None] + np.arange(nv)]  # (Fg, nv, 3), face-local
        nxt = np.roll(P, -1, axis=1)
        area_vec = 0.5 * np.cross(P, nxt).sum(axis=1)  # Newell
        area = np.linalg.norm(area_vec, axis=1)
        scale = np.ptp(P, axis=1).max(axis=1)
        tiny = area <= 1e-12 * np.maximum(scale, np.finfo(float).tiny) ** 2
        if np.any(tiny):
            f = int(idx[np.flatnonzero(tiny)[0]])
            raise InputError(f"{name(f)} has zero area (degenerate polygon)")
        n = area_vec / area[:, None]
        m = P.mean(axis=1)
        tri_vec = 0.5 * np.cross(P - m[:, None], nxt - m[:, None])
        tri_area = np.einsum("fnd,fd->fn", tri_vec, n)
        tri_cent = (m[:, None] + P + nxt) / 3.0
        c = np.einsum("fn,fnd->fd", tri_area, tri_cent) / tri_area.sum(axis=1)[:, None]
        dev = np.abs(np.einsum("fnd,fd->fn", P - c[:, None], n)).max(axis=1)
        warped = dev > planarity_tol * np.sqrt(area)
        if np.any(warped):
            k = int(np.flatnonzero(warped)[0])
            raise InputError(
                f"{name(int(idx[k]))} is not planar: a vertex lies {dev[k]:.3g} m off its "
                f"plane (tolerance {planarity_tol:g} × sqrt(area))"
            )
        s = P[:, 1] - P[:, 0]
        s -= np.einsum("fd,fd->f", s, n)[:, None] * n
        s /= np.linalg.norm(s, axis=1, keepdims=True)
        areas[idx], centroids[idx], normals[idx], tangents[idx] = area, c, n, s

        if nv == 3:
            pts, w = _tri_rule(P[:, None], area[:, None], rule)
            rules.append((idx, pts, w))
            n_qp[idx] = pts.shape[1]
            continue
        if nv == 4:
            pts, w = _gauss_quad_rule(P, n, quad_order, rule)
            convex = np.all(w > 0, axis=1)
            if np.all(convex):
                rules.append((idx, pts, w))
                n_qp[idx] = quad_order**2
                continue
            rules.append((idx[convex], pts[convex], w[convex]))
            n_qp[idx[convex]] = quad_order**2
            bad = ~convex
            pts, w = _split_quad_rule(P[bad], n[bad], rule)
            rules.append((idx[bad], pts, w))
            n_qp[idx[bad]] = pts.shape[1]
            continue
        pts, w = _fan_rule(P, rule)
        rules.append((idx, pts, w))
        n_qp[idx] = pts.shape[1]

    qp_offsets = np.zeros(nf + 1, dtype=np.int64)
    np.cumsum(n_qp, out=qp_offsets[1:])
    nq = int(qp_offsets[-1])
    qp_points = np.empty((nq, 3))
    qp_weights = np.empty(nq)
    for idx, pts, w in rules:
        if idx.size == 0:
            continue
        pos = qp_offsets[idx][:, None] + np.arange(pts.shape[1])
        qp_points[pos] = pts
        qp_weights[pos] = w
    qp_face = np.repeat(np.arange(nf, dtype=np.int64), n_qp)
    # Back from face-local to model coordinates (and to global ones with ``origin``).
    centroids += base
    qp_points += base[qp_face]
    if origin is not None:
        centroids += o
        qp_points += o
        coords = coords + o
    bitangents = np.cross(normals, tangents)
    _readonly(offsets, coords, areas, centroids, normals, tangents, bitangents)
    _readonly(qp_offsets, qp_points, qp_weights, qp_face)
    return FaceSet(
        vertex_offsets=offsets,
        vertex_coords=coords,
        areas=areas,
        centroids=centroids,
        normals=normals,
        tangents=tangents,
        bitangents=bitangents,
        qp_offsets=qp_offsets,
        qp_points=qp_points,
        qp_weights=qp_weights,
        qp_face=qp_face,
    )
