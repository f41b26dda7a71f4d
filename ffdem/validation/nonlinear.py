"""Nonlinear joints against closed forms: friction, no-tension, peak/residual shear.

Physics of each case (rigid blocks, joints per unit area kn, ks):

1. **Block on an inclined base** under a gravity ramp λ g. Tilting gravity by
   θ is the same as tilting the base. With friction φ and cohesion c over the
   base area A, the block of weight W slides when
   ``λ W sin θ = c A + λ W cos θ tan φ``, so a block with θ < φ (and c = 0)
   carries λ = 1, and one with θ > φ collapses at
   ``λ_c = c A / (W (sin θ − cos θ tan φ))``. The total holds whatever the
   traction distribution, so the Newton solve's last converged λ must match it.
2. **Column on a no-tension base** under a vertical load P at eccentricity e
   (no lateral load). Every joint carries P and the moment P e. For
   e > b/6 a rigid block on no-tension springs keeps contact over
   ``a = 3 (b/2 − e)`` and rotates by ``θ = 2 P / (k_n w a²)`` per joint
   (triangular pressure of resultant P at a/3 from the edge).
3. **Direct shear** of a joint under normal stress σ: the upper block is
   displaced horizontally, rotations held. Every point of the joint fails
   together at the peak ``τ_p = c + σ tan φ`` and then carries the residual
   ``τ_r = c_r + σ tan φ``; with dilation ψ the block rises by
   ``tan ψ`` per unit of slip.
4. **The seed scene** (Boussinesq cube, with its outer blocks clamped) with
   Mohr–Coulomb joints: the zone of slipping points under the load.

Run ``python -m ffdem.validation.nonlinear [--out DIR]``; the figures and
``nonlinear.json`` land in ``validation/report/nonlinear/`` by default.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

import ffdem
from ffdem.assembly import gather_point_forces, relative_displacement
from ffdem.laws.constitutive import OPEN

log = logging.getLogger(__name__)
G = 9.81


def incline(theta: float, phi: float = 30.0, c: float = 0.0, steps: int = 5) -> dict[str, Any]:
    """Case 1: a 2 × 2 × 0.5 m block on a fixed base, gravity tilted by ``theta`` degrees."""
    s = ffdem.box_grid((1, 1, 2), (2.0, 2.0, 0.5))
    law = ffdem.MohrCoulomb(
        kn=1e9,
        ks=1e9,
        friction_angle=phi,
        cohesion=c,
        tensile_strength=1e6,
        residual_cohesion=c,
        residual_tensile_strength=1e6,
    )
    m = ffdem.Model(s, law)
    m.fix([0])
    rho = 2500.0
    t = np.radians(theta)
    m.add_gravity(np.array([0.0, rho]), g=(G * np.sin(t), 0.0, -G * np.cos(t)))
    W, A = rho * s.volumes[1] * G, 4.0
    drive = np.sin(t) - np.cos(t) * np.tan(np.radians(phi))
    exact = c * A / (W * drive) if drive > 0 else np.inf
    try:
        r = ffdem.solve(m, steps=steps, tangent="full", min_step=1e-5)
        lam, collapsed = r.load_factor, False
    except ffdem.ConvergenceError as err:
        r, lam, collapsed = err.result, err.result.load_factor, True
    return {
        "theta": theta,
        "phi": phi,
        "cohesion": c,
        "collapse_exact": float(exact),
        "load_factor": float(lam),
        "collapsed": collapsed,
        "rel_error": float((lam - exact) / exact) if np.isfinite(exact) else None,
        "steps": len(r.history),
    }


def no_tension_column(
    e_over_b: float = 0.25, n_blocks: int = 3, face_points: int = 24, steps: int = 4
) -> dict[str, Any]:
    """Case 2: a column of ``n_blocks`` 1 m cubes on a fixed base, eccentric load P."""
    b, P = 1.0, 1e5
    s = ffdem.box_grid((1, 1, n_blocks + 1), b, face_points=face_points)
    kn = 1e9
    m = ffdem.Model(s, ffdem.NoTension(kn=kn, ks=kn))
    m.fix([0])
    top = n_blocks
    e = e_over_b * b
    x = s.centroids[top] + np.array([e, 0.0, b / 2])
    m.add_force([top], (0.0, 0.0, -P), point=x)
    r = ffdem.solve(m, steps=steps, tangent="full")
    c = s.contacts
    base = 0  # contacts are sorted by pair; (0, 1) is the base joint
    pts = np.arange(c.qp_offsets[base], c.qp_offsets[base + 1])
    delta = relative_displacement(s, r.dofs)[pts]
    dn = delta @ c.normals[base]
    # δ_n is affine in x over a joint between rigid blocks: its zero is the
    # edge of the contact, resolved between points, not only at them.
    xs = c.qp_points[pts, 0]
    slope, icpt = np.polyfit(xs, dn, 1)
    x_edge = s.centroids[top, 0] + b / 2  # compressed edge (load side)
    a_num = x_edge - (-icpt / slope)
    a_exact = 3.0 * (b / 2 - e)
    theta_exact = 2 * P / (kn * b * a_exact**2)
    rot = r.rotation[1:, 1] - r.rotation[:-1, 1]  # per joint, about y
    assert r.point_state is not None  # a nonlinear solve
    open_pts = int(np.sum(r.point_state[pts] == OPEN))
    return {
        "e_over_b": e_over_b,
        "contact_length": float(a_num),
        "contact_length_exact": float(a_exact),
        "contact_length_rel_error": float((a_num - a_exact) / a_exact),
        "point_spacing": b / face_points,
        "rotation_per_joint": [float(v) for v in np.abs(rot)],
        "rotation_exact": float(theta_exact),
        "rotation_rel_error": float(np.max(np.abs(np.abs(rot) - theta_exact)) / theta_exact),
        "open_points_base": open_pts,
        "points_base": len(pts),
    }


def direct_shear(
    sigma: float = 1e5,
    phi: float = 35.0,
    c: float = 5e4,
    c_res: float = 0.0,
    psi: float = 5.0,
    u_max: float = 2e-3,
    steps: int = 20,
) -> dict[str, Any]:
    """Case 3: shear box, 1 m² joint under normal stress ``sigma`` (Pa), displacement driven."""
    s = ffdem.box_grid((1, 1, 2), 1.0)
    law = ffdem.MohrCoulomb(
        kn=1e10,
        ks=1e9,
        friction_angle=phi,
        cohesion=c,
        tensile_strength=c,
        dilation_angle=psi,
        residual_cohesion=c_res,
    )
    m = ffdem.Model(s, law)
    m.fix([0])
    m.fix([1], ["uy", "rx", "ry", "rz"])
    m.add_force([1], (0.0, 0.0, -sigma * 1.0))
    # Stage 1: the normal load alone; stage 2 shears from that state with σ kept.
    consolidated = ffdem.solve(m, steps=1, tangent="full")
    m.prescribe([1], (u_max, 0.0, 0.0), dofs=["ux"])
    curve: list[tuple[float, float, float]] = []

    def record(step: dict[str, Any], dofs: np.ndarray, tau: np.ndarray) -> None:
        f = gather_point_forces(s, tau)
        curve.append((step["load_factor"] * u_max, float(f[1, 0]), float(dofs[1, 2])))

    r = ffdem.solve(
        m,
        steps=steps,
        tangent="full",
        callback=record,
        max_step=1.0 / steps,
        initial=consolidated,
    )
    u, tau, w = (np.array(v) for v in zip(*curve, strict=True))
    tau_peak_exact = c + sigma * np.tan(np.radians(phi))
    tau_res_exact = c_res + sigma * np.tan(np.radians(phi))
    # Peak strength under load control: the shear force that the joint cannot
    # carry (every point fails at once, so the collapse load is the peak).
    mf = ffdem.Model(s, law)
    mf.fix([0])
    mf.fix([1], ["uy", "rx", "ry", "rz"])
    mf.add_force([1], (0.0, 0.0, -sigma * 1.0))
    first = ffdem.solve(mf, steps=1, tangent="full")
    F_s = 2.0 * tau_peak_exact
    mf.add_force([1], (F_s, 0.0, 0.0))
    try:
        ffdem.solve(mf, steps=8, tangent="full", initial=first, min_step=1e-5)
        peak = np.inf
    except ffdem.ConvergenceError as err:
        peak = err.result.load_factor * F_s
    slip = u - tau / 1e9
    plateau = slip > slip.max() / 4
    dilation = np.polyfit(slip[plateau], w[plateau], 1)[0]
    return {
        "u": u.tolist(),
        "shear_stress": tau.tolist(),
        "normal_disp": w.tolist(),
        "peak": float(peak),
        "peak_exact": float(tau_peak_exact),
        "peak_rel_error": float((peak - tau_peak_exact) / tau_peak_exact),
        "residual": float(tau[-1]),
        "residual_exact": float(tau_res_exact),
        "residual_rel_error": float((tau[-1] - tau_res_exact) / tau_res_exact),
        "dilation_rate": float(dilation),
        "dilation_rate_exact": float(np.tan(np.radians(psi))),
        "converged": r.converged,
    }


def seed_scene(
    system: ffdem.BlockSystem, case: Any
) -> tuple[ffdem.Model, ffdem.Elastic, np.ndarray]:
    """The seed cube's elastic model on ``system`` (the n³ grid of ``case.h``, whole or one
    rank's piece): outer blocks (sides, bottom) clamped, ``case.P`` down at the top
    centre. Returns the model, its elastic law and the loaded blocks (local indices)."""
    el = ffdem.Elastic.from_continuum(case.E, case.nu, case.h)
    m = ffdem.Model(system, el)
    x = system.centroids
    lo, hi = case.h, case.size - case.h
    outer = (x[:, 0] < lo) | (x[:, 0] > hi) | (x[:, 1] < lo) | (x[:, 1] > hi) | (x[:, 2] < lo)
    m.fix(outer)
    top = np.flatnonzero(
        np.all(np.abs(x[:, :2] - case.load_point[:2]) < case.h / 2, axis=1) & (x[:, 2] > hi)
    )
    if top.size:  # a rank's piece may hold none of the loaded blocks
        m.add_force(top, (0.0, 0.0, -case.P), point=case.load_point)
    return m, el, top


def seed_law(el: ffdem.Elastic, phi: float, c: float, dilation: float = 0.0) -> ffdem.MohrCoulomb:
    """The seed cube's Mohr–Coulomb joints: ``el``'s stiffness, friction ``phi`` and
    dilation ``dilation`` (degrees), cohesion and tensile strength ``c`` (Pa) kept after
    failure."""
    return ffdem.MohrCoulomb(
        kn=el.kn,
        ks=el.ks,
        friction_angle=phi,
        dilation_angle=dilation,
        cohesion=c,
        tensile_strength=c,
        residual_cohesion=c,
        residual_tensile_strength=c,
    )


def seed_mohr_coulomb(
    n: int = 35,
    phi: float = 30.0,
    c: float = 1e3,
    steps: int = 10,
    method: str = "auto",
    warm_up: bool = True,
) -> tuple[dict[str, Any], ffdem.Model, ffdem.Result]:
    """Case 4: the seed cube (n³ blocks, P at the top centre), outer blocks clamped.

    Joints are Mohr–Coulomb with the seed's elastic stiffness (ν = 0.3,
    G = 3e7 Pa), friction ``phi``, cohesion and tensile strength ``c`` (kept
    after failure). Returns the key numbers, the model and the result.

    Timings: the elastic solve with ``method``, the elastic solve with
    ``method="amg"`` (the reference of the Newton-time target), and the
    Newton solve, one after the other in this process; ``warm_up`` first
    solves a 5³ model both ways so that numba's compilation or cache load is
    in none of them. ``time_ratio_amg`` is Newton time over the elastic AMG
    time (the target: ≤ 4 at 35³).
    """
    from .boussinesq import Case

    if warm_up:
        seed_mohr_coulomb(5, phi, c, 2, method, warm_up=False)
        seed_mohr_coulomb(5, phi, c, 2, "amg", warm_up=False)

    case = Case(n=n, nu=0.3)
    s = ffdem.box_grid((n, n, n), case.h)
    m, el, top = seed_scene(s, case)
    t = time.perf_counter()
    elastic = ffdem.solve(m, method=method)
    t_el = time.perf_counter() - t
    t = time.perf_counter()
    ffdem.solve(m, method="amg")
    t_el_amg = time.perf_counter() - t
    m.set_law(np.arange(s.contacts.n_contacts), seed_law(el, phi, c))
    t = time.perf_counter()
    # Exactly `steps` equal load steps (no growth), as the benchmark target states.
    r = ffdem.solve(m, method=method, steps=steps, max_step=1.0 / steps)
    t_nl = time.perf_counter() - t
    st = r.contact_state
    key = {
        "n": n,
        "phi": phi,
        "cohesion": c,
        "steps": len(r.history),
        "newton_iterations": r.iterations,
        "slipping_contacts": int(np.sum(st == 1)),
        "open_contacts": int(np.sum(st == 2)),
        "max_settlement_elastic": float(-elastic.displacement[top, 2].min()),
        "max_settlement": float(-r.displacement[top, 2].min()),
        "time_elastic": t_el,
        "time_newton": t_nl,
        "time_ratio": t_nl / t_el,
        "time_elastic_amg": t_el_amg,
        "time_ratio_amg": t_nl / t_el_amg,
        "method": str(r.info.get("auto", {}).get("method", method)),
        "tangent_backend": str(r.info.get("tangent_backend", "scipy")),
        "krylov_iterations": int(sum(h.get("krylov_iterations", 0) for h in r.history)),
        "residuals_per_step": [h["residuals"] for h in r.history],
    }
    return key, m, r


def seed_figure(model: ffdem.Model, result: ffdem.Result, path: Path) -> None:
    """Contact states on the vertical section through the load (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = model.system
    c = s.contacts
    y0 = s.centroids[:, 1].mean()
    h = float(np.ptp(s.centroids[:, 0])) / max(round(s.n_blocks ** (1 / 3)) - 1, 1)
    near = np.abs(c.centroids[:, 1] - y0) < 0.6 * h
    fig, ax = plt.subplots(figsize=(6, 5))
    colors = {0: "#d0d0d0", 1: "#d62728", 2: "#1f77b4"}
    labels = {0: "stick", 1: "slip", 2: "open"}
    for k in (0, 1, 2):
        sel = near & (result.contact_state == k)
        ax.scatter(c.centroids[sel, 0], c.centroids[sel, 2], s=6, c=colors[k], label=labels[k])
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_aspect("equal")
    ax.legend(loc="lower right")
    ax.set_title("Mohr–Coulomb joints under the point load: contact states")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def shear_figure(shear: dict[str, Any], path: Path) -> None:
    """Shear stress and normal displacement against shear displacement (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    u = 1e3 * np.asarray(shear["u"])
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.5))
    a1.plot(u, 1e-3 * np.asarray(shear["shear_stress"]), "o-", ms=3, label="ffdem")
    a1.axhline(1e-3 * shear["peak_exact"], ls="--", c="k", lw=0.8, label="peak c + σ tan φ")
    a1.axhline(1e-3 * shear["residual_exact"], ls=":", c="k", lw=0.8, label="residual")
    a1.set_xlabel("shear displacement (mm)")
    a1.set_ylabel("shear stress (kPa)")
    a1.legend(fontsize=8)
    a2.plot(u, 1e3 * np.asarray(shear["normal_disp"]), "o-", ms=3)
    a2.set_xlabel("shear displacement (mm)")
    a2.set_ylabel("normal displacement (mm)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def report_markdown(out: dict[str, Any]) -> str:
    """The nonlinear section of the validation report, from the computed numbers."""
    inc, col, sh = out["incline_collapse"], out["no_tension_column"], out["direct_shear"]
    seed = out["seed_mohr_coulomb"]
    pct = "{:.3f} %".format
    col_err = f"{pct(100 * col['contact_length_rel_error'])} (point spacing "
    col_err += f"{col['point_spacing']:.3g} m)"
    dil_err = 100 * (sh["dilation_rate"] / sh["dilation_rate_exact"] - 1)
    rows = [
        (
            "incline θ=25° < φ=30°, c=0: λ reached",
            "1 (stable)",
            f"{out['incline_stable']['load_factor']:.6g}",
            "–",
        ),
        (
            "incline θ=40°, φ=30°, c=2 kPa: collapse λ",
            f"{inc['collapse_exact']:.6g}",
            f"{inc['load_factor']:.6g}",
            pct(100 * inc["rel_error"]),
        ),
        (
            "no-tension column, e=b/4: contact length (m)",
            f"{col['contact_length_exact']:.4g}",
            f"{col['contact_length']:.4g}",
            col_err,
        ),
        (
            "no-tension column: rotation per joint (rad)",
            f"{col['rotation_exact']:.4g}",
            f"{max(col['rotation_per_joint']):.4g}",
            pct(100 * col["rotation_rel_error"]),
        ),
        (
            "direct shear: peak τ (kPa)",
            f"{sh['peak_exact'] / 1e3:.4g}",
            f"{sh['peak'] / 1e3:.4g}",
            pct(100 * sh["peak_rel_error"]),
        ),
        (
            "direct shear: residual τ (kPa)",
            f"{sh['residual_exact'] / 1e3:.4g}",
            f"{sh['residual'] / 1e3:.4g}",
            f"{100 * sh['residual_rel_error']:.2g} %",
        ),
        (
            "direct shear: dilation rate dw/du_s",
            f"{sh['dilation_rate_exact']:.4g}",
            f"{sh['dilation_rate']:.4g}",
            f"{dil_err:.2g} %",
        ),
    ]
    lines = [
        "## Nonlinear joints against closed forms",
        "",
        "Generated by `python -m ffdem.validation.nonlinear`; physics in that module's docstring.",
        "",
        "| case | closed form | ffdem | error |",
        "|---|---|---|---|",
        *[f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows],
        "",
        "![direct shear](direct_shear.png)",
        "",
        f"### The seed cube with Mohr–Coulomb joints (n = {seed['n']}, φ = {seed['phi']}°, "
        f"c = T = {seed['cohesion']:g} Pa, outer blocks clamped)",
        "",
        f"- {seed['slipping_contacts']} contacts slip and {seed['open_contacts']} open at λ = 1;",
        f"  {seed['steps']} load steps, {seed['newton_iterations']} Newton iterations.",
        f"- settlement under the load: {1e3 * seed['max_settlement']:.4g} mm "
        f"(elastic {1e3 * seed['max_settlement_elastic']:.4g} mm).",
        f"- wall time {seed['time_newton']:.3g} s against {seed['time_elastic']:.3g} s for the "
        f"elastic solve of the same scene: {seed['time_ratio']:.2f}× (method "
        f"{seed['method']!r}, tangent solver {seed['tangent_backend']!r}, "
        f"{seed['krylov_iterations']} Krylov iterations); against the elastic AMG solve "
        f"({seed['time_elastic_amg']:.3g} s): {seed['time_ratio_amg']:.2f}× (target ≤ 4 at 35³; "
        "timings of one run, numba warmed up).",
        "- Newton residual ratios per step (the force ratio before and after each iteration):",
        "",
        *["  - " + ", ".join(f"{x:.1e}" for x in res) for res in seed["residuals_per_step"]],
        "",
        "![contact states](seed_contact_states.png)",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the cases, print their key numbers and write ``nonlinear.json``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("validation/report/nonlinear"))
    p.add_argument("--n", type=int, default=35, help="blocks per side of the seed case")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    out: dict[str, Any] = {
        "incline_stable": incline(25.0, 30.0, 0.0),
        "incline_collapse": incline(40.0, 30.0, 2e3),
        "no_tension_column": no_tension_column(),
        "direct_shear": direct_shear(),
    }
    seed, model, result = seed_mohr_coulomb(args.n)
    seed_figure(model, result, args.out / "seed_contact_states.png")
    out["seed_mohr_coulomb"] = seed
    out["wall_time"] = time.perf_counter() - t0
    (args.out / "nonlinear.json").write_text(json.dumps(out, indent=2))
    shear_figure(out["direct_shear"], args.out / "direct_shear.png")
    (args.out / "nonlinear.md").write_text(report_markdown(out))
    for k, v in out.items():
        print(k, v if not isinstance(v, dict) else {a: b for a, b in v.items() if a[0] != "u"})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
