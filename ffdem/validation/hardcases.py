"""Hard cases for rigid-block collapse: limit analysis against the incremental solve.

Every case is a rigid-block scene whose collapse load factor λ is known, from a
closed form or from :func:`ffdem.limit_analysis` (the lower-bound LP with
vertex forces, docs/limit_analysis.md). Loads are staged: dead loads first,
then the live loads scaled by λ. The incremental solve (``ffdem.solve``) ramps
``F_dead + λ s F_live`` from the converged dead-load state, with a scale ``s``
somewhat above the reference so that the collapse lies inside the ramp; its λ
is the last converged one when it raises, multiplied back by ``s``.

Physics of each case:

1. **Toppling block** b × h = 1 × 3 m on a fixed base, no-tension joint
   (unlimited friction), weight W and a lateral force λ W at the centroid. It
   rocks about the base edge when λ W h/2 = W b/2: ``λ = b/h``.
2. **Stack of three cubes** (side b) on a fixed base under a lateral body
   force λ g: the base joint governs (the resultant of the whole stack acts at
   H/2 = 3b/2), ``λ = b/H = 1/3``.
3. **Sliding block** (3 × 1 × 1 m, so that it slides before it topples) on a
   Mohr–Coulomb base with φ = 20°, c = 0, under a lateral body force:
   ``λ = tan φ``, with ψ = φ and with ψ = 0. The non-associative λ cannot
   exceed the associative one; for one plane they coincide.
4. **Tetrahedral wedge on two planes** (a V-groove whose line of intersection
   plunges at 40°, flanks rising at 45°, φ = 20°, c = 2 kPa, no tension)
   under a gravity multiplier λ. With ψ = φ the associative mechanism lifts
   out of the groove at φ to both planes, ``v·n₁ = v·n₂ = sin φ``; the work
   equation gives ``λ = Σ cᵢ Aᵢ cos φ / (W (−ẑ)·v)``. With ψ = 0 the wedge
   slides along the line of intersection (Hoek–Bray): the normal forces
   ``Nᵢ = λ W νᵢ`` balance the weight across the line, and
   ``λ = c ΣAᵢ / (W (sin β − tan φ Σνᵢ))``.
5. **Semicircular arch under self-weight**, no-tension joints with unlimited
   friction, fixed abutments. A thrust line fits inside the arch when t/R is
   above the minimum thickness ≈ 0.1075 (Milankovitch; the LP with many
   voussoirs gives 0.1075); self-weight scales the thrust line, so the arch
   stands for every multiple of its weight (λ unbounded) above the minimum,
   and not at all below. Checked just above and just below, by the LP and by
   the incremental solve.
6. **The arch (16 voussoirs, t/R = 0.15) under a lateral body force λ g**
   after its self-weight: a four-hinge sway mechanism; reference: LP.
7. **The same arch under a vertical point load** λ W (W the weight of the
   arch) on the extrados at quarter span, after the self-weight; reference: LP.
8. **Stack-bond dry wall push-over**: box_grid bricks (columns not
   interlocked) on a fixed foundation, Mohr–Coulomb joints (φ = 30°, c = 0),
   self-weight then a lateral body force; reference: LP.
9. **Rock block on a slope with zero-tension cross joints**: a slab on a
   35° slope (gravity tilted), cut by cross joints into blocks; Mohr–Coulomb
   joints φ = 40°, small cohesion, zero tensile strength, loaded after its
   weight by a down-slope body force λ g; reference: LP.
10. **Running-bond dry wall push-over** (``ffdem.masonry.wall``, bond
    "running"): the bed joints are non-conforming contacts (each brick on two
    below), φ = 37°, c = 0, fixed base block, self-weight then an in-plane
    lateral body force λ g; reference: LP on the same blocks.
11. **The seed cube with Mohr–Coulomb joints** (n³ blocks, outer blocks
    clamped, point load P on the top centre): the incremental solve must
    carry P (λ = 1) and the LP gives the collapse multiplier of P, which must
    exceed 1.

12. **The hard set** of :mod:`ffdem.validation.hardset` (its docstring gives the
    physics): stable scenes loaded from zero and staged, certified collapses
    against the LP, ψ = 0 and deformable variants; a section of its own in the
    report (``--hardset quick`` runs three small cases, ``none`` skips it).

Run ``python -m ffdem.validation.hardcases --out validation/report/hardcases``;
it writes ``report.md``, ``metrics.json`` and the push-over figures. The scenes'
shared machinery (:class:`Scene`, :func:`incremental`, :func:`limit`) lives in
:mod:`ffdem.validation.scenes`.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import ffdem
from ffdem.analyses.limit import limit_analysis
from ffdem.masonry import arch
from ffdem.masonry import wall as masonry_wall

from . import hardset
from .scenes import NT as NT
from .scenes import RHO as RHO
from .scenes import G as G
from .scenes import Scene as Scene
from .scenes import _json as _json
from .scenes import _mc as _mc
from .scenes import _rel as _rel
from .scenes import _scene as _scene
from .scenes import _twin as _twin
from .scenes import incremental as incremental
from .scenes import limit as limit

log = logging.getLogger(__name__)
#: Minimum thickness ratio of the semicircular arch (Milankovitch).
ARCH_MIN_TR = 0.1075


def toppling(n_stack: int = 1) -> tuple[Scene, float]:
    """Cases 1 and 2: a 1 × 1 × 3 m block, or a stack of three 1 m cubes."""
    if n_stack == 1:
        s = ffdem.box_grid((1, 1, 2), (1.0, 1.0, 3.0), origin=(0.0, 0.0, -3.0))
    else:
        s = ffdem.box_grid((1, 1, n_stack + 1), 1.0, origin=(0.0, 0.0, -1.0))
    sc = _scene(
        s,
        NT,
        [0],
        lambda m: m.add_gravity(RHO, g=(G, 0.0, 0.0)),
        lambda m: m.add_gravity(RHO),
        (s.n_blocks - 1, 0),
    )
    return sc, 1.0 / 3.0


def sliding(psi: float) -> tuple[Scene, float]:
    """Case 3: a 3 × 1 × 1 m block on a φ = 20° base."""
    s = ffdem.box_grid((1, 1, 2), (3.0, 1.0, 1.0), origin=(0.0, 0.0, -1.0))
    sc = _scene(
        s,
        _mc(20.0, psi=psi),
        [0],
        lambda m: m.add_gravity(RHO, g=(G, 0.0, 0.0)),
        lambda m: m.add_gravity(RHO),
        (1, 0),
    )
    return sc, float(np.tan(np.radians(20.0)))


def wedge_system(
    beta: float = 40.0, flank: float = 45.0, length: float = 2.0, half_width: float = 1.0
) -> tuple[ffdem.BlockSystem, np.ndarray, np.ndarray]:
    """A tetrahedral wedge (block 0) in a V-groove of two fixed tetrahedra (1, 2).

    The line of intersection runs from the origin up to ``(length, 0, length
    tan β)``; each flank rises sideways at ``flank`` degrees. Returns the
    system and the unit normals of the two planes pointing into the wedge.
    """
    import meshio

    tb, tf = np.tan(np.radians(beta)), np.tan(np.radians(flank))
    o0 = np.zeros(3)
    P = np.array([length, 0.0, length * tb])
    L = P + (0.0, -half_width, half_width * tf)
    R = P + (0.0, half_width, half_width * tf)
    mid = (o0 + P + L + R) / 4
    normals = []
    pts = [o0, P, L, R]
    for Q in (L, R):
        n = np.cross(P - o0, Q - o0)
        n /= np.linalg.norm(n)
        c = (o0 + P + Q) / 3
        n = n if n @ (mid - c) > 0 else -n
        normals.append(n)
        pts.append(c - 0.7 * n)  # apex of the support tetrahedron below the plane
    X = np.array(pts)

    def orient(q: list[int]) -> list[int]:
        a, b, c, d = X[q]
        return q if np.cross(b - a, c - a) @ (d - a) > 0 else [q[0], q[2], q[1], q[3]]

    cells = np.array([orient([0, 1, 2, 3]), orient([0, 1, 2, 4]), orient([0, 1, 3, 5])])
    return ffdem.from_meshio(meshio.Mesh(X, [("tetra", cells)])), normals[0], normals[1]


def wedge_closed_forms(phi: float, c: float, beta: float = 40.0) -> tuple[float, float]:
    """(associative λ, Hoek–Bray ψ = 0 λ) of the wedge of :func:`wedge_system`."""
    s, n1, n2 = wedge_system(beta)
    W = RHO * G * s.volumes[0]
    A = s.contacts.areas  # the two planes
    sp, mu = np.sin(np.radians(phi)), np.tan(np.radians(phi))
    v0 = np.linalg.lstsq(np.stack([n1, n2]), np.array([sp, sp]), rcond=None)[0]
    e = np.cross(n1, n2)
    e /= np.linalg.norm(e)
    h = np.sqrt(1.0 - v0 @ v0)
    v = max((v0 + h * e, v0 - h * e), key=lambda x: -x[2])  # the one going down
    lam_assoc = float(c * A.sum() * np.cos(np.radians(phi)) / (W * -v[2]))
    ell = e if e[2] < 0 else -e  # down the line of intersection
    g = np.array([0.0, 0.0, -W])
    g_perp = g - (g @ ell) * ell
    nu = np.linalg.lstsq(np.stack([n1, n2], axis=1), -g_perp, rcond=None)[0] / W
    lam_hb = float(c * A.sum() / (W * ((g @ ell) / W - mu * nu.sum())))
    return lam_assoc, lam_hb


def wedge(psi_zero: bool) -> tuple[Scene, float]:
    """Case 4: the wedge under a gravity multiplier, φ = 20°, c = 2 kPa."""
    s, _, _ = wedge_system()
    sc = _scene(
        s,
        _mc(20.0, 2e3, psi=0.0 if psi_zero else None),
        [1, 2],
        lambda m: m.add_gravity(RHO),
        None,
        (0, 2),
    )
    assoc, hb = wedge_closed_forms(20.0, 2e3)
    return sc, hb if psi_zero else assoc


def arch_scene(n: int, tr: float, load: str, law: Any = NT) -> tuple[Scene, float]:
    """Cases 5–7: semicircular arch of ``n`` voussoirs (R = 1 m, depth 0.5 m)."""
    s = arch(n, 1.0, tr, 0.5, abutment_height=0.2)
    vous = s.cell_sets["voussoirs"]
    rho = np.zeros(s.n_blocks)
    rho[vous] = RHO
    W = float(RHO * G * s.volumes[vous].sum())
    if load == "self":
        live: Callable[[ffdem.Model], None] = lambda m: m.add_gravity(rho)  # noqa: E731
        dead = None
        mon = (int(vous[n // 2]), 2)
    elif load == "lateral":
        live = lambda m: m.add_gravity(rho, g=(G, 0.0, 0.0))  # noqa: E731
        dead = lambda m: m.add_gravity(rho)  # noqa: E731
        mon = (int(vous[n // 2]), 0)
    else:  # a point load on the extrados at quarter span, x = R/2
        x = 0.5
        k = int(vous[np.argmin(np.abs(s.centroids[vous, 0] - x))])
        z = float(np.sqrt((1.0 + tr / 2) ** 2 - x**2))
        live = lambda m: m.add_force([k], (0.0, 0.0, -W), point=(x, 0.25, z))  # noqa: E731
        dead = lambda m: m.add_gravity(rho)  # noqa: E731
        mon = (k, 2)
    return _scene(s, law, s.cell_sets["abutments"], live, dead, mon), np.nan


def arch_min_thickness(n: int, lo: float = 0.09, hi: float = 0.13, tol: float = 1e-5) -> float:
    """Smallest t/R for which the LP carries the self-weight (bisection)."""
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        sc, _ = arch_scene(n, mid, "self")
        r = limit_analysis(sc.live)
        lo, hi = (lo, mid) if r.unbounded else (mid, hi)
    return 0.5 * (lo + hi)


def wall(nx: int = 4, nz: int = 4) -> tuple[Scene, float]:
    """Case 8: stack-bond wall of 0.4 × 0.2 × 0.1 m bricks on a foundation row."""
    s = ffdem.box_grid((nx, 1, nz + 1), (0.4, 0.2, 0.1), origin=(0.0, 0.0, -0.1))
    base = np.flatnonzero(s.centroids[:, 2] < 0)
    top = int(np.argmax(s.centroids[:, 2] + 1e-3 * s.centroids[:, 0]))
    sc = _scene(
        s,
        _mc(30.0),
        base,
        lambda m: m.add_gravity(RHO, g=(G, 0.0, 0.0)),
        lambda m: m.add_gravity(RHO),
        (top, 0),
    )
    return sc, np.nan


def running_wall(n_courses: int = 10, n_bricks: int = 2, phi: float = 37.0) -> tuple[Scene, float]:
    """Case 10: running-bond wall (``ffdem.masonry.wall``) on a fixed base block.

    Every second course is offset by half a brick, so each brick rests on two
    bricks below: the bed joints are non-conforming contacts (the overlap of
    two faces). Mohr–Coulomb joints (φ = 37°, c = 0), self-weight as dead load,
    then an in-plane lateral body force λ g; reference: LP on the same blocks.
    The default 10 × 2 wall (1.0 m high, 0.8 m long) collapses by a mixed
    rocking–sliding mechanism of the interlocked bricks below both simple
    bounds, rocking as one piece (L/H = 0.8) and sliding on the base
    (tan φ = 0.754).
    """
    s = masonry_wall(n_courses, n_bricks, (0.4, 0.2, 0.1), bond="running")
    bricks = s.cell_sets["bricks"]
    top = s.cell_sets["top"]
    mon = int(top[np.argmax(s.centroids[top, 0])])
    rho = np.zeros(s.n_blocks)
    rho[bricks] = RHO
    sc = _scene(
        s,
        _mc(phi),
        s.cell_sets["base"],
        lambda m: m.add_gravity(rho, g=(G, 0.0, 0.0)),
        lambda m: m.add_gravity(rho),
        (mon, 0),
    )
    return sc, np.nan


def slope(n: int = 3) -> tuple[Scene, float]:
    """Case 9: a 35° slope: n × 1 blocks over a fixed base row, gravity tilted."""
    s = ffdem.box_grid((n, 1, 2), (1.0, 1.0, 0.5), origin=(0.0, 0.0, -0.5))
    th = np.radians(35.0)
    down = (G * np.sin(th), 0.0, 0.0)
    sc = _scene(
        s,
        _mc(40.0, 500.0),
        np.arange(n),
        lambda m: m.add_gravity(RHO, g=down),
        lambda m: m.add_gravity(RHO, g=(G * np.sin(th), 0.0, -G * np.cos(th))),
        (s.n_blocks - 1, 0),
    )
    return sc, np.nan


def seed_cube(n: int = 5) -> tuple[Scene, float]:
    """Case 11: the seed cube with Mohr–Coulomb joints (φ = 30°, c = T = 1 kPa)."""
    from .boussinesq import Case

    case = Case(n=n, nu=0.3)
    s = ffdem.box_grid((n, n, n), case.h)
    el = ffdem.Elastic.from_continuum(case.E, case.nu, case.h)
    x = s.centroids
    lo, hi = case.h, case.size - case.h
    outer = (x[:, 0] < lo) | (x[:, 0] > hi) | (x[:, 1] < lo) | (x[:, 1] > hi) | (x[:, 2] < lo)
    top = np.flatnonzero(
        np.all(np.abs(x[:, :2] - case.load_point[:2]) < case.h / 2, axis=1) & (x[:, 2] > hi)
    )
    law = ffdem.MohrCoulomb(
        kn=el.kn,
        ks=el.ks,
        friction_angle=30.0,
        cohesion=1e3,
        tensile_strength=1e3,
        residual_cohesion=1e3,
        residual_tensile_strength=1e3,
    )
    sc = _scene(
        s,
        law,
        outer,
        lambda m: m.add_force(top, (0.0, 0.0, -case.P), point=case.load_point),
        None,
        (int(top[0]), 2),
    )
    return sc, np.nan


def run_all(
    arch_n: int = 40,
    seed_n: int = 5,
    steps: int = 10,
    wall_courses: int = 10,
    wall_bricks: int = 2,
    hard_set: str = "none",
    case_timeout: float | None = 600.0,
) -> dict[str, Any]:
    """Run every case; returns the metrics (rows, curves, arch bracket).

    ``hard_set``: ``"full"`` or ``"quick"`` adds the rows of
    :func:`ffdem.validation.hardset.run_set` under ``"hardset"`` (each
    incremental solve limited to ``case_timeout`` s); ``"none"`` leaves it out.
    """
    t0 = time.perf_counter()
    cases: list[tuple[str, str, Callable[[], tuple[Scene, float]], dict[str, Any]]] = [
        ("toppling block, b/h = 1/3", "closed form b/h", lambda: toppling(1), {}),
        ("stack of three cubes", "closed form b/H", lambda: toppling(3), {}),
        ("sliding block, ψ = φ = 20°", "closed form tan φ", lambda: sliding(20.0), {}),
        (
            "sliding block, ψ = 0",
            "closed form tan φ",
            lambda: sliding(0.0),
            {"flow": "non-associative"},
        ),
        ("wedge on two planes, ψ = φ", "closed form (lifting)", lambda: wedge(False), {}),
        (
            "wedge on two planes, ψ = 0",
            "closed form (Hoek–Bray)",
            lambda: wedge(True),
            {"flow": "non-associative"},
        ),
        (
            "arch 16 voussoirs, t/R = 0.15, lateral g",
            "LP",
            lambda: arch_scene(16, 0.15, "lateral"),
            {},
        ),
        (
            "arch 16 voussoirs, t/R = 0.15, quarter-span load",
            "LP",
            lambda: arch_scene(16, 0.15, "point"),
            {},
        ),
        ("stack-bond dry wall 4 × 4, push-over", "LP", wall, {}),
        (
            f"running-bond dry wall {wall_courses} × {wall_bricks} (non-conforming), push-over",
            "LP",
            lambda: running_wall(wall_courses, wall_bricks),
            {},
        ),
        ("block on a 35° slope, zero-tension cross joints", "LP", slope, {}),
        (
            f"seed cube n = {seed_n}, Mohr–Coulomb, point load",
            "LP (must exceed 1)",
            lambda: seed_cube(seed_n),
            {},
        ),
    ]
    rows = []
    for name, ref_kind, build, kw in cases:
        log.info("case: %s", name)
        sc, closed = build()
        la = limit(sc, **kw)
        ref = closed if np.isfinite(closed) else la["load_factor"]
        scale = 1.0 if "seed" in name else 1.25 * ref
        inc = incremental(sc, scale, steps)
        target = min(ref, 1.0) if "seed" in name else ref
        rows.append(
            {
                "case": name,
                "reference_kind": ref_kind,
                "reference": float(ref),
                "limit_analysis": la,
                "la_error": _rel(la["load_factor"], ref),
                "incremental": inc,
                "incremental_error": _rel(inc["load_factor"], target),
            }
        )
    bracket = arch_bracket(arch_n, steps)
    out: dict[str, Any] = {"rows": rows, "arch_bracket": bracket, "la_timing": la_timing()}
    if hard_set != "none":
        out["hardset"] = hardset.run_set(hard_set == "quick", case_timeout)
    out["wall_time"] = time.perf_counter() - t0
    return out


def la_timing(nx: int = 10, nz: int = 9) -> dict[str, Any]:
    """LP time of a push-over of an nx × (nz + 1) brick wall (100 blocks by default)."""
    sc, _ = wall(nx, nz)
    r = limit_analysis(sc.live, sc.dead)
    return {
        "blocks": int(sc.live.system.n_blocks),
        "contacts": int(sc.live.system.contacts.n_contacts),
        "load_factor": r.load_factor,
        "lp_solves": r.iterations,
        "cone": r.info["cone"],
        "time": r.timings["total"],
    }


def arch_bracket(n: int, steps: int) -> dict[str, Any]:
    """Case 5: t/R just above and below the minimum, by the LP and incrementally."""
    tr_min = arch_min_thickness(n)
    out: dict[str, Any] = {"n": n, "tr_min_lp": tr_min, "tr_min_reference": ARCH_MIN_TR}
    for key, tr in (("above", ARCH_MIN_TR * 1.01), ("below", ARCH_MIN_TR * 0.99)):
        sc, _ = arch_scene(n, tr, "self")
        la = limit(sc)
        inc = incremental(sc, 1.0, steps)
        out[key] = {
            "tr": tr,
            "la_stands": bool(la["unbounded"]),
            "la": la,
            "incremental_stands": inc["status"] == "reached λ = 1",
            "incremental": inc,
        }
    return out


def curves_figure(metrics: dict[str, Any], path: Path) -> None:
    """Push-over curves (λ against the monitored displacement), one panel per case (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in metrics["rows"] if len(r["incremental"]["curve"]) > 1]
    k = max(len(rows), 1)
    cols = 3
    fig, axes = plt.subplots((k + cols - 1) // cols, cols, figsize=(12, 3.0 * ((k + 2) // 3)))
    axes = np.atleast_1d(axes).ravel()
    for ax, r in zip(axes, rows, strict=False):
        lam, u = np.array(r["incremental"]["curve"]).T
        ax.plot(1e3 * u, lam, "o-", ms=3, label="incremental")
        ax.axhline(r["reference"], ls="--", c="k", lw=0.8, label="reference")
        ax.set_title(r["case"], fontsize=8)
        ax.set_xlabel("monitored displacement (mm)", fontsize=8)
        ax.set_ylabel("λ", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes[len(rows) :]:
        ax.axis("off")
    if rows:
        axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _flag(inc: dict[str, Any]) -> str:
    """The solver's own collapse verdict, where its exception carries one."""
    c = inc.get("collapse")
    return "" if c is None else f" (collapse = {c})"


def _fmt(x: float) -> str:
    return "∞" if x == np.inf else f"{x:.6g}"


def report_markdown(metrics: dict[str, Any]) -> str:
    """report.md from the computed numbers."""
    lines = [
        "# Hard cases: rigid-block collapse",
        "",
        "Generated by `python -m ffdem.validation.hardcases`; the physics of every case is in "
        "that module's docstring. Reference: a closed form where one exists, otherwise "
        "`ffdem.limit_analysis` (lower-bound LP). *Incremental*: `ffdem.solve` with default "
        "settings, staged (dead loads, then the live ramp); when it raises, the λ of its last "
        "converged state. Times are wall-clock seconds on the machine that ran the report.",
        "",
        "| case | reference | limit analysis λ | its error | incremental λ | incremental error "
        "| outcome "
        "| steps | iterations | time (s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in metrics["rows"]:
        la, inc = r["limit_analysis"], r["incremental"]
        approx = " (approx.)" if la.get("approximate") else ""
        lines.append(
            f"| {r['case']} | {_fmt(r['reference'])} ({r['reference_kind']}) | "
            f"{_fmt(la['load_factor'])}{approx} | {r['la_error']:.1e} | "
            f"{_fmt(inc['load_factor'])} | {100 * r['incremental_error']:+.2f} % | "
            f"{inc['status']}{_flag(inc)} | {inc['steps']} | {inc['iterations']} | "
            f"{inc['time']:.2f} |"
        )
    b = metrics["arch_bracket"]
    lines += [
        "",
        "The seed-cube row compares the incremental λ with min(LP λ, 1): the solve must carry "
        "the load, and the LP says how far the load is from collapse.",
        "",
        "The incremental solves run with the defaults, so the limit analysis's bound ends "
        "each collapse search (`collapse_bound`, docs/nonlinear.md): the incremental λ is "
        "the last equilibrium Newton reached on its way to it, within `min_step` (1e-4 of "
        "the load factor) below. Newton alone (`collapse_bound='none'`), certifying by its "
        "own potential, is checked against the same references in "
        "`tests/analyses/test_hinges.py` and `tests/analyses/test_nonassociative.py`.",
        "",
        f"## Semicircular arch under self-weight ({b['n']} voussoirs, no-tension joints)",
        "",
        f"- Minimum thickness by bisection on the LP: t/R = {b['tr_min_lp']:.5f} "
        f"(reference {b['tr_min_reference']}, Milankovitch).",
    ]
    for key in ("above", "below"):
        e = b[key]
        lines.append(
            f"- t/R = {e['tr']:.5f} ({key} the reference): LP "
            f"{'stands (λ unbounded)' if e['la_stands'] else 'does not stand'}; incremental "
            f"{'stands' if e['incremental_stands'] else 'fails'} ({e['incremental']['status']}, "
            f"{e['incremental']['iterations']} iterations, {e['incremental']['time']:.2f} s)."
        )
    lines += [
        "",
        "![push-over curves](pushover.png)",
        "",
        f"Limit analysis size and time: a {metrics['la_timing']['blocks']}-block wall "
        f"({metrics['la_timing']['contacts']} contacts) takes {metrics['la_timing']['time']:.2f} s "
        f"in {metrics['la_timing']['lp_solves']} solve(s) (λ = "
        f"{metrics['la_timing']['load_factor']:.6g}; cone: {metrics['la_timing']['cone']}).",
        "",
        f"Total wall time {metrics['wall_time']:.1f} s.",
        "",
    ]
    if "hardset" in metrics:
        lines += hardset.section_markdown(metrics["hardset"])
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the suite and write ``report.md``, ``metrics.json`` and ``pushover.png``."""
    p = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("validation/report/hardcases"))
    p.add_argument("--arch-n", type=int, default=40, help="voussoirs of the minimum-thickness arch")
    p.add_argument("--seed-n", type=int, default=5, help="blocks per side of the seed cube")
    p.add_argument("--steps", type=int, default=10, help="initial load steps of the solves")
    p.add_argument(
        "--wall",
        type=int,
        nargs=2,
        default=(10, 2),
        metavar=("COURSES", "BRICKS"),
        help="size of the running-bond wall",
    )
    p.add_argument(
        "--hardset",
        choices=("full", "quick", "none"),
        default="full",
        help="the hard set of ffdem.validation.hardset: all of it, three small cases, or none",
    )
    p.add_argument(
        "--case-timeout",
        type=float,
        default=600.0,
        help="seconds per incremental solve of the hard set (0: no limit)",
    )
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    args.out.mkdir(parents=True, exist_ok=True)
    # The solves' step logs would drown the case list; quiet them for this run only.
    quiet = logging.getLogger("ffdem.analyses")
    level = quiet.level
    quiet.setLevel(logging.WARNING)
    try:
        metrics = run_all(
            args.arch_n,
            args.seed_n,
            args.steps,
            args.wall[0],
            args.wall[1],
            hard_set=args.hardset,
            case_timeout=args.case_timeout or None,
        )
    finally:
        quiet.setLevel(level)
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=2, default=_json))
    curves_figure(metrics, args.out / "pushover.png")
    (args.out / "report.md").write_text(report_markdown(metrics))
    print(report_markdown(metrics))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
