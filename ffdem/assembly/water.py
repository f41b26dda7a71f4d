"""Joint water as the dead load it is: pressures on faces to block loads.

Terzaghi's effective stress at a joint, tension positive, is σ'_n = σ_n + p
with p ≥ 0 the pore pressure. Contacts never change and displacements are
small, so the water is a known load: at every point of a contact face it
pushes the two blocks apart with ``p n dA`` (block ``pairs[:, 0]`` gets
``−p n dA``, n the contact normal from a to b, block b the opposite), and on
a boundary face it acts as the traction ``−p n`` (n outward). The springs of
the joint then carry the effective traction, so the joint laws see σ'_n with
no change to their return mapping, and every driver (Newton, dynamic
relaxation, the linear solves, limit analysis as a dead load) sees the water
through the model's load arrays.

Integration. A face wholly below the water table (or under a pressure
field) uses its own quadrature, exact for degree 2: the force of a linear p
and its dyads ``Σ (x − x_b) ⊗ F`` are exact. A face that the table crosses
is clipped at the table (Sutherland–Hodgman on the depth at its vertices,
exact for a planar table), and its wet part is integrated by a fan of
triangles with the edge-midpoint rule (exact for degree 2; signed areas,
so that non-convex polygons integrate right too). So a closed block under a
planar table feels ``∮ −p n dA = γ_w V_wet e_z`` to rounding (Archimedes),
however far it is submerged.

Each face's water is kept as its resultant ``R`` on the first block (N)
and its couple ``S = Σ (x − x_f) ⊗ F`` about the face centroid x_f (N·m);
the block loads follow from them: force R, moment ``(x_f − x_b) × R +
axial(S)``, dyad ``(x_f − x_b) ⊗ R + S``, traction couple S. A call on a
selection of faces replaces those faces' rows only (docs/water.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry import BlockSystem
from ..geometry.faces import FaceSet, FloatArray, IntArray, ranges
from ..laws.water import WaterField

#: Names of a :class:`Water`'s saved arrays (its block loads are derived from them).
ARRAYS = (
    "contact_force",
    "contact_couple",
    "boundary_force",
    "boundary_couple",
    "contact_pressure",
    "boundary_pressure",
    "contact_unit_weight",
    "boundary_unit_weight",
)


@dataclass(frozen=True, eq=False)
class Water:
    """The water of a model (``Model.water``): face resultants and point pressures.

    Attributes
    ----------
    contact_force : (M, 3) float, N
        Resultant of the water on block ``pairs[c, 0]`` of each contact (block b
        gets the opposite); ``−R · n`` is the contact's uplift force.
    contact_couple : (M, 3, 3) float, N·m
        ``Σ (x − x_f) ⊗ F`` of those forces about the contact centroid.
    boundary_force : (F, 3) float, N
        Resultant of ``−p n`` on each boundary face.
    boundary_couple : (F, 3, 3) float, N·m
    contact_pressure, boundary_pressure : (Qc,), (Qb,) float, Pa
        p at every quadrature point of the contact and boundary faces.
    contact_unit_weight, boundary_unit_weight : (Qc,), (Qb,) float, N/m³
        γ_w of the description that set each point (0 where none did); the
        piezometric level of a wet point is ``z + p / γ_w``.
    specs : tuple of str
        What each ``set_water`` call set, in order (for the summary).
    loads : (N, 6) float, N and N·m
        The water's block forces and moments about the centroids.
    load_dyads : (N, 3, 3) float, N·m
        ``Σ (x − x_b) ⊗ F`` per block (the strain loads of deformable blocks).
    load_couples : (N, 3, 3) float, N·m
        The couples S of the block's faces (the face-traction stress read-out).
    """

    contact_force: FloatArray
    contact_couple: FloatArray
    boundary_force: FloatArray
    boundary_couple: FloatArray
    contact_pressure: FloatArray
    boundary_pressure: FloatArray
    contact_unit_weight: FloatArray
    boundary_unit_weight: FloatArray
    specs: tuple[str, ...]
    loads: FloatArray
    load_dyads: FloatArray
    load_couples: FloatArray


def face_centroids(fs: FaceSet, local_qp: FloatArray) -> FloatArray:
    """Face centroids (F, 3), m, from the model-local quadrature points (lever-arm precision)."""
    wp = fs.qp_weights[:, None] * local_qp
    nf = fs.n_faces
    s = np.stack([np.bincount(fs.qp_face, wp[:, d], nf) for d in range(3)], axis=1)
    return np.asarray(s / np.where(fs.areas > 0, fs.areas, 1.0)[:, None])


def clip_polygons(
    offsets: IntArray, coords: FloatArray, depth: FloatArray
) -> tuple[IntArray, FloatArray]:
    """The parts of polygons where ``depth ≥ 0``, by Sutherland–Hodgman on each edge.

    Parameters
    ----------
    offsets : (K + 1,) int
        Polygon k has the vertices ``coords[offsets[k]:offsets[k + 1]]``.
    coords : (V, 3) float, m
    depth : (V,) float
        A function of position at the vertices, taken as linear along the edges.

    Returns
    -------
    (offsets (K + 1,), coords (W, 3))
        The clipped polygons, in the same vertex order; a polygon may become
        empty. For a non-convex polygon the result can have edges that run
        back along the clip line; its signed integrals are still those of the
        clipped region.
    """
    nv = np.diff(offsets)
    face = np.repeat(np.arange(len(nv)), nv)
    nxt = np.arange(len(coords)) + 1
    nxt[offsets[1:][nv > 0] - 1] = offsets[:-1][nv > 0]
    gi, gj = depth, depth[nxt]
    keep = gi >= 0.0
    cross = ((gi > 0.0) & (gj < 0.0)) | ((gi < 0.0) & (gj > 0.0))
    count = keep.astype(np.int64) + cross
    start = np.cumsum(count) - count
    out = np.empty((int(count.sum()), 3))
    out[start[keep]] = coords[keep]
    c = np.flatnonzero(cross)
    t = gi[c] / (gi[c] - gj[c])
    out[start[c] + keep[c]] = coords[c] + t[:, None] * (coords[nxt[c]] - coords[c])
    m = np.bincount(face, count, len(nv)).astype(np.int64)
    return np.concatenate([[0], np.cumsum(m)]).astype(np.int64), out


def fan_rule(
    offsets: IntArray, coords: FloatArray, normals: FloatArray
) -> tuple[FloatArray, FloatArray, IntArray]:
    """Points, signed weights and polygon of a degree-2 rule on each polygon.

    Every polygon is fanned from its first vertex; each triangle gets its three
    edge midpoints with a third of its signed area (about ``normals[k]``):
    exact for polynomials of degree 2, on non-convex polygons too.

    Returns
    -------
    points (T, 3) float, m; weights (T,) float, m²; polygon (T,) int
    """
    m = np.diff(offsets)
    poly = np.repeat(np.arange(len(m)), m)
    local = np.arange(len(coords)) - offsets[:-1][poly]
    tri = np.flatnonzero((local >= 1) & (local <= m[poly] - 2))
    k = poly[tri]
    a, b, c = coords[offsets[:-1][k]], coords[tri], coords[tri + 1]
    area = 0.5 * np.einsum("td,td->t", np.cross(b - a, c - a), normals[k])
    pts = np.concatenate([(a + b) / 2, (b + c) / 2, (c + a) / 2])
    w = np.tile(area / 3.0, 3)
    return pts, w, np.tile(k, 3)


def _face_loads(
    system: BlockSystem, part: str, idx: IntArray, field: WaterField
) -> tuple[FloatArray, FloatArray, IntArray, FloatArray]:
    """Resultants (k, 3), couples (k, 3, 3) of the water on faces ``idx`` of ``part``,
    and the quadrature points of those faces with their pressures."""
    fs: FaceSet = getattr(system, part)
    loc = system.local
    local_qp = loc.contact_qp if part == "contacts" else loc.boundary_qp
    xf = face_centroids(fs, local_qp)[idx]
    q = ranges(fs.qp_offsets, idx)
    p = field.pressure_at(fs.qp_points[q]) if len(q) else np.zeros(0)
    k = len(idx)
    slot = np.full(fs.n_faces, -1, dtype=np.int64)
    slot[idx] = np.arange(k)
    clipped = np.zeros(k, dtype=bool)
    if field.is_table and k:
        v = ranges(fs.vertex_offsets, idx)
        g = field.depth(fs.vertex_coords[v])
        nv = np.diff(fs.vertex_offsets)[idx]
        owner = np.repeat(np.arange(k), nv)
        wet = np.bincount(owner, g > 0.0, k) > 0
        dry = np.bincount(owner, g < 0.0, k) > 0
        clipped = wet & dry  # the table crosses these faces
    # Faces under water (or under a pressure field): the face's own rule.
    whole = ~clipped[slot[fs.qp_face[q]]]
    qs = q[whole]
    F = -(p[whole] * fs.qp_weights[qs])[:, None] * fs.normals[fs.qp_face[qs]]
    at = slot[fs.qp_face[qs]]
    arm = local_qp[qs] - xf[at]
    if clipped.any():
        cf = np.flatnonzero(clipped)
        v = ranges(fs.vertex_offsets, idx[cf])
        nv = np.diff(fs.vertex_offsets)[idx[cf]]
        offs = np.concatenate([[0], np.cumsum(nv)]).astype(np.int64)
        verts = fs.vertex_coords[v] - loc.origin  # model-local
        offs, verts = clip_polygons(offs, verts, field.depth(fs.vertex_coords[v]))
        pts, w, poly = fan_rule(offs, verts, fs.normals[idx[cf]])
        pc = field.pressure_at(pts + loc.origin)
        Fc = -(pc * w)[:, None] * fs.normals[idx[cf][poly]]
        F = np.concatenate([F, Fc])
        arm = np.concatenate([arm, pts - xf[cf[poly]]])
        at = np.concatenate([at, cf[poly]])
    R = _sums(at, F, k)
    S = _sums(at, (arm[:, :, None] * F[:, None, :]).reshape(-1, 9), k).reshape(k, 3, 3)
    return R, S, q, p


def _sums(idx: IntArray, values: FloatArray, n: int) -> FloatArray:
    """Column sums of ``values`` (k, c) into n rows by ``idx`` (k,): (n, c)."""
    cols = [np.bincount(idx, values[:, j], n) for j in range(values.shape[1])]
    return np.asarray(np.stack(cols, axis=1), dtype=np.float64).reshape(n, values.shape[1])


def block_loads(
    system: BlockSystem,
    contact_force: FloatArray,
    contact_couple: FloatArray,
    boundary_force: FloatArray,
    boundary_couple: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Block loads (N, 6), dyads (N, 3, 3) and couples (N, 3, 3) of face resultants."""
    loc = system.local
    c, b = system.contacts, system.boundary
    xc = face_centroids(c, loc.contact_qp)
    xb = face_centroids(b, loc.boundary_qp)
    blk = np.concatenate([c.pairs[:, 0], c.pairs[:, 1], b.blocks]).astype(np.int64)
    R = np.concatenate([contact_force, -contact_force, boundary_force])
    S = np.concatenate([contact_couple, -contact_couple, boundary_couple])
    xf = np.concatenate([xc, xc, xb])
    r = xf - loc.centroids[blk]
    dyad = r[:, :, None] * R[:, None, :] + S
    axial = np.stack(
        [S[:, 1, 2] - S[:, 2, 1], S[:, 2, 0] - S[:, 0, 2], S[:, 0, 1] - S[:, 1, 0]], axis=1
    )
    M = np.cross(r, R) + axial
    n = system.n_blocks
    loads = _sums(blk, np.concatenate([R, M], axis=1), n)
    dyads = _sums(blk, dyad.reshape(-1, 9), n).reshape(n, 3, 3)
    return loads, dyads, _sums(blk, S.reshape(-1, 9), n).reshape(n, 3, 3)


def _built(system: BlockSystem, arrays: dict[str, FloatArray], specs: tuple[str, ...]) -> Water:
    """The :class:`Water` of its face and point arrays, with its block loads."""
    loads, dyads, couples = block_loads(
        system,
        arrays["contact_force"],
        arrays["contact_couple"],
        arrays["boundary_force"],
        arrays["boundary_couple"],
    )
    return Water(**arrays, specs=tuple(specs), loads=loads, load_dyads=dyads, load_couples=couples)


def dry(system: BlockSystem) -> dict[str, FloatArray]:
    """The arrays of a model without water (zeros of every shape in :data:`ARRAYS`)."""
    m, f = system.contacts.n_contacts, system.boundary.n_faces
    qc, qb = len(system.contacts.qp_weights), len(system.boundary.qp_weights)
    shapes = shapes_of(m, f, qc, qb)
    return {k: np.zeros(shapes[k]) for k in ARRAYS}


def shapes_of(m: int, f: int, qc: int, qb: int) -> dict[str, tuple[int, ...]]:
    """Shapes of the :data:`ARRAYS` for M contacts, F boundary faces and their Qc, Qb points."""
    return {
        "contact_force": (m, 3),
        "contact_couple": (m, 3, 3),
        "boundary_force": (f, 3),
        "boundary_couple": (f, 3, 3),
        "contact_pressure": (qc,),
        "boundary_pressure": (qb,),
        "contact_unit_weight": (qc,),
        "boundary_unit_weight": (qb,),
    }


def updated(
    system: BlockSystem,
    old: Water | None,
    field: WaterField,
    contacts: IntArray,
    boundary: IntArray,
) -> Water | None:
    """``old`` with the water of ``field`` on the selected faces (None: no water left)."""
    arrays = dry(system) if old is None else {k: np.array(getattr(old, k)) for k in ARRAYS}
    for part, faces, idx in (("contact", "contacts", contacts), ("boundary", "boundary", boundary)):
        R, S, q, p = _face_loads(system, faces, idx, field)
        arrays[f"{part}_force"][idx] = R
        arrays[f"{part}_couple"][idx] = S
        arrays[f"{part}_pressure"][q] = p
        arrays[f"{part}_unit_weight"][q] = field.unit_weight
    if not any(np.any(arrays[k]) for k in ARRAYS if "unit_weight" not in k):
        return None
    spec = f"{field.describe()} on {len(contacts)} contacts and {len(boundary)} boundary faces"
    return _built(system, arrays, (() if old is None else old.specs) + (spec,))


def swap(
    loads: FloatArray, dyads: FloatArray, couples: FloatArray, old: Water | None, new: Water | None
) -> None:
    """Replace the water ``old`` in a model's load arrays by ``new`` (in place)."""
    for target, name in ((loads, "loads"), (dyads, "load_dyads"), (couples, "load_couples")):
        if old is not None:
            target -= getattr(old, name)
        if new is not None:
            target += getattr(new, name)


def merged(
    system: BlockSystem, a: Water | None, b: Water | None, factor: float, b_system: BlockSystem
) -> Water | None:
    """The water ``a + factor b`` (``Model.add_loads_from``): pressures and loads add.

    ``b`` belongs to a model on ``b_system``, which must be ``system`` (or have its
    geometry digest): the pressures are per face point.

    Raises
    ------
    InputError
        ``factor < 0`` with water in ``b`` (negative pore pressures), or ``b``
        on faces other than ``system``'s.
    """
    if b is None or factor == 0.0:
        return a
    if b_system is not system and b_system.digest != system.digest:
        raise InputError(
            "add_loads_from: the other model's water lies on another block system's faces; "
            "set this model's water with set_water instead"
        )
    if factor < 0.0:
        raise InputError(
            f"add_loads_from: factor {factor!r} < 0 would give the other model's water a "
            "negative pressure; set this model's water with set_water instead"
        )
    arrays = dry(system) if a is None else {k: np.array(getattr(a, k)) for k in ARRAYS}
    for k in ARRAYS:
        if "unit_weight" in k:  # γ_w of the points a leaves dry come from b
            part = k.split("_")[0]
            free = arrays[f"{part}_pressure"] == 0.0
            arrays[k] = np.where(free, getattr(b, k), arrays[k])
    for k in ARRAYS:
        if "unit_weight" not in k:
            arrays[k] = arrays[k] + factor * getattr(b, k)
    specs = (() if a is None else a.specs) + tuple(f"{factor:g} × ({s})" for s in b.specs)
    return _built(system, arrays, specs)


def to_arrays(water: Water | None) -> tuple[Any, dict[str, FloatArray]]:
    """The header entry and the arrays that ``Model.save`` writes for ``water``."""
    if water is None:
        return None, {}
    return {"specs": list(water.specs)}, {f"water.{k}": getattr(water, k) for k in ARRAYS}


def from_arrays(
    system: BlockSystem, header: Any, arrays: dict[str, np.ndarray], where: str, checked: Any
) -> Water | None:
    """The :class:`Water` of a saved model (``checked`` reads one array by name and shape)."""
    if header is None:
        return None
    specs = header.get("specs") if isinstance(header, dict) else None
    if not isinstance(specs, list) or not all(isinstance(s, str) for s in specs):
        raise InputError(f"{where}: malformed water header ({header!r})")
    c, b = system.contacts, system.boundary
    shapes = shapes_of(c.n_contacts, b.n_faces, len(c.qp_weights), len(b.qp_weights))
    got = {k: np.array(checked(arrays, f"water.{k}", where, "f", shapes[k])) for k in ARRAYS}
    for k in (
        "contact_pressure",
        "boundary_pressure",
        "contact_unit_weight",
        "boundary_unit_weight",
    ):
        if np.any(got[k] < 0.0):
            raise InputError(f"{where}: water.{k} has negative values")
    return _built(system, got, tuple(specs))


def summary(water: Water | None, system: BlockSystem) -> str:
    """One line for ``Model.summary``: what set the water, its uplift and net force."""
    if water is None:
        return "none"
    total = ", ".join(f"{v:.4g}" for v in water.loads[:, :3].sum(axis=0))
    up = float(uplift(water, system).sum())
    last = water.specs[-1] if water.specs else ""
    more = f" (+{len(water.specs) - 1} earlier)" if len(water.specs) > 1 else ""
    return f"{last}{more}; uplift {up:.4g} N on the contacts, net force ({total}) N"


def uplift(water: Water, system: BlockSystem) -> FloatArray:
    """(M,) float, N: the normal force ``∫ p dA`` of the water in each contact."""
    return np.asarray(-np.einsum("cd,cd->c", water.contact_force, system.contacts.normals))


def mean_pressure(water: Water, system: BlockSystem) -> FloatArray:
    """(M,) float, Pa: ``∫ p dA / A`` of each contact (exact under a crossing table)."""
    a = system.contacts.areas
    return uplift(water, system) / np.where(a > 0, a, 1.0)


def water_table(pressure: FloatArray, unit_weight: FloatArray, z: FloatArray) -> FloatArray:
    """Piezometric level ``z + p / γ_w`` (m) at points, NaN where the point is dry."""
    wet = (pressure > 0.0) & (unit_weight > 0.0)
    out = np.full(len(pressure), np.nan)
    out[wet] = z[wet] + pressure[wet] / unit_weight[wet]
    return out


__all__ = [
    "ARRAYS",
    "Water",
    "block_loads",
    "clip_polygons",
    "fan_rule",
    "from_arrays",
    "mean_pressure",
    "merged",
    "summary",
    "swap",
    "to_arrays",
    "updated",
    "uplift",
    "water_table",
]
