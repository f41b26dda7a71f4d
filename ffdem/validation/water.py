"""Joint water pressure against closed forms: buoyancy, uplift, thrust, tension crack.

The water of ``Model.set_water`` is a dead load (docs/water.md): at every
contact point it pushes the two blocks apart with ``p n dA``, on a boundary
face it is the traction ``−p n``, and the joint springs carry the effective
normal traction σ'_n = σ_n + p (tension positive). Every case below has a
closed form; each is checked by the lower-bound program
(:func:`ffdem.limit_analysis`, water as dead load), by the staged Newton solve
(dead loads and water first, then the live load ramped to collapse from that
state with ``initial=``) and by dynamic relaxation (``method="explicit"``: it
stands just below the collapse load and does not settle just above it).

Physics of each case (γ_w = 9810 N/m³, g = 9.81 m/s², per metre of width):

1. **Buoyancy.** A closed block under a water table gets ``∮ −p n dA =
   γ_w V_wet e_z`` (Archimedes); for a block wholly under water V_wet = V and
   the resultant acts at the centroid (no moment). Checked on boxes, on the
   polyhedra of a jointed rock mass (``ffdem.cut_blocks``), on a
   georeferenced grid and on a tetrahedron standing on its apex half under
   water (V_wet = V (d/h)³ about the apex, faces cut by the table), to 1e-10.
2. **Block on an incline** (angle α < φ; gravity tilted by α), uplift U on
   its base, a live down-slope force H: sliding when
   ``H λ + W sin α = (W cos α − U) tan φ + c A``, so
   ``λ = ((W cos α − U) tan φ + c A − W sin α) / H``.
3. **Concrete gravity dam** (trapezoid, heel at x = 0, base B) on a fixed
   foundation under a reservoir of depth h: horizontal thrust
   ``T = γ_w h²/2`` on the upstream face (the table crosses it when h is
   below the crest: the face is cut there and integrated exactly), and an
   uplift that drops linearly from γ_w h at the heel to zero at the toe (no
   drains, no tailwater; USBR practice): ``U = γ_w h B/2``. Classical
   sliding (shear friction) with a live horizontal force P at the base:
   ``λ = ((W − U) tan φ + c B − T) / P``; its factor of safety is
   ``F = ((W − U) tan φ + c B) / T``. Filling the reservoir stage by stage
   (``set_water(level=h2)``, then ``solve(model, initial=earlier)``) ramps
   the loads linearly from the earlier stage's, so the collapse load factor
   of the ramp from h₁ to h₂ is ``λ* = ((W − U₁) tan φ + c B − T₁) /
   ((T₂ − T₁) + (U₂ − U₁) tan φ)``.
4. **Hoek–Bray plane failure with a tension crack** (Wyllie & Mah, Rock
   Slope Engineering, 4th ed., 2004, ch. 6): a slope of height H and face
   angle ψ_f, a sliding plane dipping ψ_p from the toe to the foot of a
   vertical tension crack of depth z, water to depth z_w in the crack and
   draining along the plane to the toe: ``V = γ_w z_w²/2`` in the crack,
   ``U = γ_w z_w A/2`` on the plane (A = (H − z)/sin ψ_p). With a live force
   P down the dip, ``λ = (c A + (W cos ψ_p − U − V sin ψ_p) tan φ −
   W sin ψ_p − V cos ψ_p) / P``, and the factor of safety is
   ``F = (c A + (W cos ψ_p − U − V sin ψ_p) tan φ) / (W sin ψ_p + V cos ψ_p)``:
   with the strengths divided by that F the lower-bound program finds λ = 0.

Run ``python -m ffdem.validation.water --out validation/report/water``; it
writes ``report.md`` and ``metrics.json``. ``--quick`` runs the coarse
checks that the tests run.
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import ffdem
from ffdem.analyses.limit import limit_analysis

G = 9.81
GAMMA_W = 9810.0
#: Relative accuracy the issue asks of every closed form (Newton, explicit, LP).
TOL = 1e-3


def prism(polygons: list[np.ndarray], width: float = 1.0) -> ffdem.BlockSystem:
    """Blocks extruded along y over ``[0, width]`` from counter-clockwise (x, z) polygons."""
    verts: list[list[float]] = []
    faces: list[list[list[int]]] = []
    for poly in polygons:
        P = np.asarray(poly, dtype=float)
        k = len(P)
        base = len(verts)
        verts += [[x, 0.0, z] for x, z in P] + [[x, width, z] for x, z in P]
        # Seen from −y, (x to the right, z up) is the polygon's own plane.
        front = list(range(base, base + k))
        back = [base + k + i for i in reversed(range(k))]
        sides = [[base + i, base + (i + 1) % k, base + k + (i + 1) % k, base + k + i]
                 for i in range(k)]  # fmt: skip
        faces.append([front, back, *[s[::-1] for s in sides]])
    return ffdem.from_polyhedra(np.array(verts), faces)


def faces_facing(
    system: ffdem.BlockSystem, block: int, normal: Any, where: Callable[..., Any] | None = None
) -> np.ndarray:
    """Boundary faces of ``block`` with outward normal ``normal`` (centroids passing ``where``)."""
    b = system.boundary
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    ok = (b.blocks == block) & (b.normals @ n > 1.0 - 1e-9)
    if where is not None:
        ok &= np.asarray(where(b.centroids), dtype=bool)
    return np.flatnonzero(ok)


def mc(phi: float, c: float = 0.0, k: float = 1e10) -> ffdem.MohrCoulomb:
    """Mohr–Coulomb joint, ψ = φ, no tension, residual strengths equal to the peak ones."""
    return ffdem.MohrCoulomb(
        kn=k, ks=k, friction_angle=phi, cohesion=c, dilation_angle=phi, residual_cohesion=c
    )


@dataclass
class Case:
    """A closed-form case: its dead model (supports, laws, gravity, water) and live load.

    ``force`` (3,) N acts on block ``block`` at ``point`` (3,) m; ``exact`` is the
    collapse multiplier of that force; ``normal`` the effective normal force (N)
    that the sliding contacts ``contacts`` carry under the dead loads and water.
    """

    name: str
    dead: Callable[[], ffdem.Model]
    block: int
    force: np.ndarray
    point: np.ndarray
    exact: float
    contacts: np.ndarray
    normal: float
    closed: dict[str, float] = field(default_factory=dict)

    def with_live(self, factor: float, model: ffdem.Model | None = None) -> ffdem.Model:
        """The dead model (a fresh one unless given) plus ``factor`` times the live force."""
        m = self.dead() if model is None else model
        m.add_force([self.block], factor * self.force, point=self.point)
        return m

    def live(self) -> ffdem.Model:
        """The live load alone, on the dead model's blocks, laws and supports."""
        d = self.dead()
        m = ffdem.Model(d.system, d.laws[0])
        m.laws, m.law_index = list(d.laws), d.law_index.copy()
        m.kinds, m.kind_index = list(d.kinds), d.kind_index.copy()
        m.fixed = d.fixed.copy()
        return self.with_live(1.0, m)


def effective_normal_force(result: ffdem.Result, system: ffdem.BlockSystem, c: Any) -> float:
    """Compressive normal force (N) the springs of contacts ``c`` carry: σ'_n A summed."""
    return float(-(result.contact_normal_stress[c] * system.contacts.areas[c]).sum())


def incline(
    alpha: float = 15.0,
    phi: float = 35.0,
    c: float = 0.0,
    uplift: float = 0.3,
    push: float = 0.2,
    deformable: bool = False,
) -> Case:
    """Case 2: a 2 × 1 × 1 m block on a fixed base, gravity tilted by α, uplift U = uplift W."""
    rho = 2500.0
    s = ffdem.box_grid((1, 1, 2), (2.0, 1.0, 1.0), origin=(0.0, 0.0, -1.0))
    a, A = np.radians(alpha), 2.0
    W = rho * G * float(s.volumes[1])
    U, H = uplift * W, push * W
    tan = np.tan(np.radians(phi))

    def dead() -> ffdem.Model:
        m = ffdem.Model(s, mc(phi, c))
        m.fix([0])
        if deformable:
            m.set_deformable([1], E=3e10, nu=0.2)
        m.add_gravity(rho, g=(G * np.sin(a), 0.0, -G * np.cos(a)))
        if U > 0:
            m.set_water(pressure=U / A, contacts=[0])  # a uniform uplift on the base only
        return m

    exact = ((W * np.cos(a) - U) * tan + c * A - W * np.sin(a)) / H
    name = f"incline α = {alpha:g}°, φ = {phi:g}°, c = {c:g} Pa, U = {uplift:g} W"
    return Case(
        name + (", deformable" if deformable else ""),
        dead,
        1,
        np.array([H, 0.0, 0.0]),
        s.centroids[1].copy(),
        float(exact),
        np.array([0]),
        float(W * np.cos(a) - U),
        {"W": W, "U": U, "H": H},
    )


@dataclass(frozen=True)
class Dam:
    """A trapezoidal gravity dam on a foundation: sizes in m, densities in kg/m³."""

    height: float = 10.0
    base: float = 8.0
    crest: float = 3.0
    reservoir: float = 10.0
    rho: float = 2400.0
    phi: float = 35.0
    c: float = 0.0

    def system(self) -> ffdem.BlockSystem:
        """Foundation (block 0, 4 m beyond heel and toe, 3 m deep) and dam (block 1)."""
        return _system(self)

    def build(self) -> ffdem.BlockSystem:
        H, B, b = self.height, self.base, self.crest
        found = np.array([[-4.0, -3.0], [B + 4.0, -3.0], [B + 4.0, 0.0], [-4.0, 0.0]])
        dam = np.array([[0.0, 0.0], [B, 0.0], [b, H], [0.0, H]])
        return prism([found, dam])

    def closed(self, h: float | None = None) -> dict[str, float]:
        """W, T, U and the sliding resistance per metre of width, N."""
        h = self.reservoir if h is None else h
        H, B, b = self.height, self.base, self.crest
        W = self.rho * G * H * (B + b) / 2
        T, U = GAMMA_W * h**2 / 2, GAMMA_W * h * B / 2
        R = (W - U) * np.tan(np.radians(self.phi)) + self.c * B
        return {"W": W, "T": T, "U": U, "resistance": R, "F": R / T if T else np.inf}

    def water(self, m: ffdem.Model, h: float) -> None:
        """Reservoir of depth h: the table on the upstream faces, a linear uplift under the base."""
        s = m.system
        up = np.concatenate(
            [
                faces_facing(s, 1, (-1.0, 0.0, 0.0)),
                faces_facing(s, 0, (0.0, 0.0, 1.0), lambda x: x[:, 0] < 0.0),
            ]
        )
        m.set_water(level=h, boundary=up)
        B = self.base
        m.set_water(
            pressure=lambda p: GAMMA_W * h * np.clip(1.0 - p[:, 0] / B, 0.0, 1.0),
            contacts=[0],
        )

    def dead(self, deformable: bool = False, h: float | None = None) -> ffdem.Model:
        m = ffdem.Model(self.system(), mc(self.phi, self.c))
        m.fix([0])
        if deformable:
            m.set_deformable([1], E=3e10, nu=0.2)
        m.add_gravity(np.array([2600.0, self.rho]))
        self.water(m, self.reservoir if h is None else h)
        return m


def dam(d: Dam | None = None, deformable: bool = False) -> Case:
    """Case 3: sliding of the dam with a live horizontal force P = W/5 at its base."""
    d = Dam() if d is None else d
    cf = d.closed()
    P = cf["W"] / 5
    exact = (cf["resistance"] - cf["T"]) / P
    return Case(
        f"gravity dam h = {d.reservoir:g} m of {d.height:g} m, φ = {d.phi:g}°, c = {d.c:g} Pa"
        + (", deformable" if deformable else ""),
        lambda: d.dead(deformable),
        1,
        np.array([P, 0.0, 0.0]),
        np.array([d.base / 2, 0.5, 0.0]),
        float(exact),
        np.array([0]),
        float(cf["W"] - cf["U"]),
        {**cf, "P": P},
    )


@dataclass(frozen=True)
class HoekBray:
    """Plane failure with a tension crack: sizes in m, angles in degrees."""

    height: float = 12.0
    face: float = 60.0
    plane: float = 30.0
    crack: float = 5.0
    water: float = 3.0
    rho: float = 2600.0
    phi: float = 35.0
    c: float = 25e3

    def points(self) -> dict[str, np.ndarray]:
        H, z = self.height, self.crack
        xb = (H - z) / np.tan(np.radians(self.plane))
        return {
            "toe": np.array([0.0, 0.0]),
            "foot": np.array([xb, H - z]),
            "top": np.array([xb, H]),
            "crest": np.array([H / np.tan(np.radians(self.face)), H]),
        }

    def system(self) -> ffdem.BlockSystem:
        """Rock below the plane (block 0, fixed) and the sliding block (block 1)."""
        return _system(self)

    def build(self) -> ffdem.BlockSystem:
        p = self.points()
        xb, zb = p["foot"]
        base = np.array([[0.0, -3.0], [xb, -3.0], [xb, zb], [0.0, 0.0]])
        block = np.array([p["toe"], p["foot"], p["top"], p["crest"]])
        return prism([base, block])

    def closed(self, strength: float = 1.0) -> dict[str, float]:
        """W, U, V, A, N' and F per metre of width (Wyllie & Mah's plane failure)."""
        p = self.points()
        (x0, z0), (x1, z1), (x2, z2), (x3, z3) = p["toe"], p["foot"], p["top"], p["crest"]
        area = 0.5 * abs((x1 - x0) * (z2 - z0) - (x2 - x0) * (z1 - z0)) + 0.5 * abs(
            (x2 - x0) * (z3 - z0) - (x3 - x0) * (z2 - z0)
        )
        W = self.rho * G * area
        A = (self.height - self.crack) / np.sin(np.radians(self.plane))
        V, U = GAMMA_W * self.water**2 / 2, GAMMA_W * self.water * A / 2
        psi = np.radians(self.plane)
        N = W * np.cos(psi) - U - V * np.sin(psi)
        R = self.c * A + N * np.tan(np.radians(self.phi))
        D = W * np.sin(psi) + V * np.cos(psi)
        return {"W": W, "U": U, "V": V, "A": A, "N": N, "resistance": R, "driving": D,
                "F": R / D}  # fmt: skip

    def dead(self, strength: float = 1.0) -> ffdem.Model:
        """Gravity and water; ``strength`` divides tan φ and c (strength reduction)."""
        s = self.system()
        phi = np.degrees(np.arctan(np.tan(np.radians(self.phi)) / strength))
        m = ffdem.Model(s, mc(float(phi), self.c / strength))
        m.fix([0])
        m.add_gravity(np.array([self.rho, self.rho]))
        p = self.points()
        xb, zb = p["foot"]
        crack = faces_facing(s, 1, (1.0, 0.0, 0.0))
        m.set_water(level=zb + self.water, boundary=crack)
        zw = self.water
        m.set_water(pressure=lambda q: GAMMA_W * zw * np.clip(q[:, 0] / xb, 0.0, 1.0), contacts=[0])
        return m


def hoek_bray(hb: HoekBray | None = None) -> Case:
    """Case 4: the live force P = W/10 down the dip, at the middle of the sliding plane."""
    hb = HoekBray() if hb is None else hb
    cf = hb.closed()
    P = cf["W"] / 10
    psi = np.radians(hb.plane)
    dip = np.array([-np.cos(psi), 0.0, -np.sin(psi)])
    mid = 0.5 * (hb.points()["toe"] + hb.points()["foot"])
    exact = (cf["resistance"] - cf["driving"]) / P
    return Case(
        f"Hoek–Bray plane ψ_p = {hb.plane:g}°, crack z = {hb.crack:g} m, z_w = {hb.water:g} m",
        hb.dead,
        1,
        P * dip,
        np.array([mid[0], 0.5, mid[1]]),
        float(exact),
        np.array([0]),
        float(cf["N"]),
        {**cf, "P": P},
    )


@functools.lru_cache(maxsize=16)
def _system(spec: Dam | HoekBray) -> ffdem.BlockSystem:
    """The block system of a case's sizes, built once (a dead and a live model share it)."""
    return spec.build()


def run_limit(case: Case) -> dict[str, Any]:
    """The lower-bound λ of the live force, the water and gravity held."""
    t = time.perf_counter()
    r = limit_analysis(case.live(), case.dead())
    return {"load_factor": r.load_factor, "error": r.load_factor / case.exact - 1,
            "time": time.perf_counter() - t}  # fmt: skip


def run_newton(case: Case, scale: float = 1.3, steps: int = 5) -> dict[str, Any]:
    """Dead loads and water first, then ``scale`` times the live force ramped to collapse.

    ``scale`` puts the collapse inside the ramp, away from the load factors that the
    step bisection visits exactly (1/1.25 = 0.8 would be one of them).
    """
    t = time.perf_counter()
    m = case.dead()
    r0 = ffdem.solve(m, steps=2)
    normal = effective_normal_force(r0, m.system, case.contacts)
    case.with_live(scale * case.exact, m)
    out: dict[str, Any] = {"normal_error": normal / case.normal - 1}
    try:
        ffdem.solve(m, steps=steps, initial=r0)
        out.update(status="carried λ = 1 (no collapse found)", load_factor=np.inf)
    except ffdem.SolverError as exc:
        br = getattr(exc, "bracket", None)
        lam = 0.5 * (br[0] + br[1]) if br is not None else exc.result.load_factor
        out.update(
            status=type(exc).__name__,
            collapse=bool(getattr(exc, "collapse", False)),
            load_factor=float(lam * scale * case.exact),
            bracket=None if br is None else [float(b * scale * case.exact) for b in br],
        )
    out["error"] = out["load_factor"] / case.exact - 1
    out["time"] = time.perf_counter() - t
    return out


def run_explicit(
    case: Case, margin: float = TOL, maxiter: int = 20000, above: int = 6000
) -> dict[str, Any]:
    """Dynamic relaxation at (1 ∓ margin) λ: it settles below and keeps sliding above.

    Above the collapse load no equilibrium exists, so the run cannot settle: it
    is given ``above`` steps (the runs below settled in about 2000 here).
    """
    t = time.perf_counter()
    below = case.with_live((1 - margin) * case.exact)
    r = ffdem.solve(below, method="explicit", maxiter=maxiter)
    out: dict[str, Any] = {
        "below_converged": bool(r.converged),
        "normal_error": effective_normal_force(r, below.system, case.contacts) / case.normal - 1,
    }
    try:
        ffdem.solve(case.with_live((1 + margin) * case.exact), method="explicit", maxiter=above)
        out["above_converged"] = True
    except ffdem.ConvergenceError:
        out["above_converged"] = False
    out["time"] = time.perf_counter() - t
    return out


def buoyancy() -> dict[str, float]:
    """Case 1: the worst relative error of the water force against γ_w V_wet, and of the moment."""
    out: dict[str, float] = {}
    systems = {
        "boxes": ffdem.box_grid((2, 2, 2), (1.0, 2.0, 0.5)),
        "georeferenced grid": ffdem.box_grid((2, 2, 2), 1.0, origin=(6e5, 4.2e6, 150.0)),
        "jointed rock mass": ffdem.cut_blocks(
            ((0, 0, 0), (2, 1.5, 1)), [ffdem.JointSet(30, 60, 0.7), ffdem.JointSet(0, 0, 0.5)]
        ),
    }
    for name, s in systems.items():
        m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
        top = float(s.mesh_points[:, 2].max())
        m.set_water(level=top + 3.0)
        assert m.water is not None
        want = GAMMA_W * s.volumes
        F = m.water.loads
        out[name] = float(
            max(
                np.abs(F[:, 2] / want - 1).max(),
                np.abs(F[:, :2]).max() / want.max(),
                np.abs(F[:, 3:]).max() / (want.max() * s.length_scale),
            )
        )
    out["tetrahedron on its apex, half under water"] = tetrahedron_error()
    return out


def tetrahedron_error(h: float = 2.0, depth: float = 0.9) -> float:
    """A tetrahedron with its apex down, water to ``depth`` above it: force and moment."""
    verts = np.array([[0.0, 0.0, 0.0], [1.5, -0.4, h], [-0.3, 1.2, h], [-0.9, -1.0, h]])
    faces = [[0, 2, 1], [0, 3, 2], [0, 1, 3], [1, 2, 3]]
    s = ffdem.from_polyhedra(verts, [faces])
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    m.set_water(level=depth)
    assert m.water is not None
    k = depth / h
    V = float(s.volumes[0]) * k**3
    xc = verts.mean(axis=0)
    wet_centroid = verts[0] + k * (xc - verts[0])  # the wet part is the tetrahedron scaled by k
    F = np.array([0.0, 0.0, GAMMA_W * V])
    M = np.cross(wet_centroid - s.centroids[0], F)
    got = m.water.loads[0]
    return float(max(np.abs(got[:3] - F).max(), np.abs(got[3:] - M).max() / h) / F[2])


def filling(d: Dam | None = None, h1: float = 6.0, h2: float = 11.0) -> dict[str, Any]:
    """Case 3, staged: the reservoir filled from h₁ to h₂ ramps the loads linearly."""
    d = Dam(height=12.0, base=6.0, crest=2.0, phi=30.0) if d is None else d
    c1, c2 = d.closed(h1), d.closed(h2)
    tan = np.tan(np.radians(d.phi))
    exact = (c1["resistance"] - c1["T"]) / ((c2["T"] - c1["T"]) + (c2["U"] - c1["U"]) * tan)
    t = time.perf_counter()
    m = d.dead(h=h1)
    r1 = ffdem.solve(m, steps=2)
    d.water(m, h2)
    out: dict[str, Any] = {"exact": float(exact)}
    try:
        ffdem.solve(m, steps=5, initial=r1)
        out.update(load_factor=np.inf, status="carried")
    except ffdem.SolverError as exc:
        br = getattr(exc, "bracket", None)
        lam = 0.5 * (br[0] + br[1]) if br is not None else exc.result.load_factor
        out.update(load_factor=float(lam), status=type(exc).__name__)
    out["error"] = out["load_factor"] / exact - 1
    out["time"] = time.perf_counter() - t
    return out


def hoek_bray_factor(hb: HoekBray | None = None) -> dict[str, float]:
    """Case 4: with tan φ and c divided by the closed-form F, the LP's λ of P is 0."""
    hb = HoekBray() if hb is None else hb
    case = hoek_bray(hb)
    F = hb.closed()["F"]
    reduced = Case(**{**case.__dict__, "dead": lambda: hb.dead(strength=F)})
    r = limit_analysis(reduced.live(), reduced.dead())
    # λ P against the weight: the margin the reduced strengths leave (0 at F exactly).
    return {"F": float(F), "margin": float(r.load_factor * case.closed["P"] / case.closed["W"])}


def safety_cases(quick: bool) -> list[tuple[str, Callable[[], ffdem.Model], float]]:
    """(name, model, closed-form F) for ``factor_of_safety`` with water held.

    - Block on an incline (α = 25°, φ = 35°) with uplift U on its base:
      F = ((W cos α − U) tan φ + c A) / (W sin α), with c = 0 and c = 5 kPa.
    - The gravity dam under a full reservoir with the linear uplift:
      F = ((W − U) tan φ + c B) / T.
    - Hoek and Bray's plane failure with water in the tension crack and on the
      sliding plane (its F from the closed form of :class:`HoekBray`).
    """
    out = []
    for c in (0.0, 5e3):
        case = incline(alpha=25.0, phi=35.0, c=c, uplift=0.3)
        W, U, a = case.closed["W"], case.closed["U"], np.radians(25.0)
        F = ((W * np.cos(a) - U) * np.tan(np.radians(35.0)) + 2.0 * c) / (W * np.sin(a))
        out.append((f"incline α = 25°, φ = 35°, c = {c:g} Pa, U = 0.3 W", case.dead, float(F)))
    d = Dam()
    out.append(("gravity dam, full reservoir, linear uplift", d.dead, float(d.closed()["F"])))
    if not quick:
        hb = HoekBray(water=5.0)
        out.append(("Hoek–Bray plane, z_w = 5 m", hb.dead, float(hb.closed()["F"])))
    return out


def run_safety(quick: bool = False) -> list[dict[str, Any]]:
    """``factor_of_safety`` by the LP and by Newton against the closed forms."""
    rows = []
    for name, make, exact in safety_cases(quick):
        row: dict[str, Any] = {"case": name, "exact": exact}
        for method in ("limit", "incremental"):
            t0 = time.perf_counter()
            r = ffdem.factor_of_safety(make(), method=method)
            row[method] = {
                "factor": float(r.factor),
                "error": float(r.factor / exact - 1.0),
                "bracket": [float(b) for b in r.bracket],
                "certified": bool(r.certified),
                "trials": len(r.trials),
                "time": time.perf_counter() - t0,
            }
        rows.append(row)
    return rows


def cases(quick: bool) -> list[Case]:
    """The closed-form cases; ``quick``: one of each kind (what the tests run)."""
    if quick:
        return [incline(c=2e3, uplift=0.4), dam(), hoek_bray()]
    return [
        incline(),
        incline(c=2e3, uplift=0.4),
        incline(deformable=True),
        dam(),
        dam(Dam(reservoir=8.0, c=1e5)),
        dam(deformable=True),
        hoek_bray(),
        hoek_bray(HoekBray(water=5.0)),
    ]


def run_all(quick: bool = False) -> dict[str, Any]:
    """Every check, as the metrics of the report (``quick``: dynamic relaxation on the
    first case only, the slowest check)."""
    rows = []
    for i, case in enumerate(cases(quick)):
        row: dict[str, Any] = {"case": case.name, "exact": case.exact, **case.closed}
        row["limit"] = run_limit(case)
        row["newton"] = run_newton(case)
        if i == 0 or not quick:
            row["explicit"] = run_explicit(case)
        rows.append(row)
    return {
        "tolerance": TOL,
        "quick": quick,
        "buoyancy": buoyancy(),
        "rows": rows,
        "filling": filling(),
        "hoek_bray_factor": hoek_bray_factor(),
        "safety": run_safety(quick),
    }


def report(metrics: dict[str, Any]) -> str:
    """The metrics as Markdown."""
    lines = ["# Joint water against closed forms", "",
             "Relative errors; the issue asks for 1e-3 (buoyancy: 1e-10).", "",
             "## Buoyancy (force and moment against γ_w V_wet)", ""]  # fmt: skip
    for k, v in metrics["buoyancy"].items():
        lines.append(f"- {k}: {v:.2e}")
    lines += ["", "## Collapse load factor of the live load", "",
              "| case | exact λ | LP | Newton | explicit at (1 ∓ 1e-3) λ | N' (Newton, explicit) |",
              "|---|---|---|---|---|---|"]  # fmt: skip
    for r in metrics["rows"]:
        ex = r.get("explicit", {})
        exp = (
            f"settles {'yes' if ex.get('below_converged') else 'NO'}, "
            f"above {'settles (WRONG)' if ex.get('above_converged') else 'slides'}"
            if ex
            else "-"
        )
        lines.append(
            f"| {r['case']} | {r['exact']:.6g} | {r['limit']['error']:+.1e} | "
            f"{r['newton']['error']:+.1e} | {exp} | {r['newton']['normal_error']:+.1e}, "
            f"{ex.get('normal_error', float('nan')):+.1e} |"
        )
    f, hb = metrics["filling"], metrics["hoek_bray_factor"]
    lines += [
        "",
        "## Filling the reservoir (staged, Newton)",
        "",
        f"Collapse of the ramp: λ* = {f['load_factor']:.6g}, closed form {f['exact']:.6g} "
        f"(error {f['error']:+.1e}).",
        "",
        "## Hoek–Bray factor of safety",
        "",
        f"F = {hb['F']:.6g}; with tan φ and c divided by F the LP leaves λ P / W = "
        f"{hb['margin']:+.1e}.",
        "",
        "## Factor of safety with the water held (`ffdem.factor_of_safety`)",
        "",
        "| case | closed-form F | limit (error, trials) | incremental (error, trials) |",
        "|---|---|---|---|",
    ]
    for r in metrics.get("safety", []):
        cells = [
            f"{r[m]['factor']:.6g} ({r[m]['error']:+.1e}, {r[m]['trials']})"
            for m in ("limit", "incremental")
        ]
        lines.append(f"| {r['case']} | {r['exact']:.6g} | {cells[0]} | {cells[1]} |")
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the checks, write ``report.md`` and ``metrics.json`` to ``--out``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("validation/report/water"))
    ap.add_argument("--quick", action="store_true", help="the coarse set the tests run")
    args = ap.parse_args(argv)
    metrics = run_all(args.quick)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=2, default=float))
    text = report(metrics)
    (args.out / "report.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
