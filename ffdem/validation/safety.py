"""Factor of safety by strength reduction: closed forms, and the LP against the incremental route.

:func:`ffdem.factor_of_safety` divides the joint strengths by F (tan φ / F,
c / F, σ_t / F, ψ_F = min(ψ, φ_F)) and finds the largest F at which the model
still stands under its full loads. Physics of each case:

1. **Block on an incline (dry).** A 2 × 1 × 1 m block on a fixed base block;
   gravity is tilted by α = 20°, so the joint is a plane dipping at α under the
   block's weight W. Coulomb friction φ = 30° on the area A = 2 m². With the
   strengths divided by F the block slides when the shear strength equals the
   driving force: ``F = tan φ / tan α`` (c = 0) and
   ``F = (c A + W cos α tan φ) / (W sin α)`` with c = 1 kPa
   (:func:`ffdem.analytic.incline_factor_of_safety`). The normal force on one
   plane is fixed by equilibrium, so dilation does not matter: checked with
   ψ = φ (associative) and ψ = 0.
2. **Hoek–Bray wedge (dry).** The tetrahedral wedge of
   :func:`ffdem.validation.hardcases.wedge_system` (line of intersection
   plunging 40°, flanks rising at 45°) on two fixed blocks, φ = 20°, ψ = 0,
   c = 2 kPa. Hoek & Bray's wedge slides along the line of intersection with
   the normal forces given by the equilibrium across it, ``F = (Σ cᵢ Aᵢ + Σ Nᵢ
   tan φᵢ) / (W · e)`` (:func:`ffdem.analytic.wedge_factor_of_safety`). That is
   the non-dilatant wedge: with ψ = φ the associative wedge lifts out of its
   groove and is stronger, so the case is run with ψ = 0.
3. **Jointed slope.** :func:`ffdem.cut_blocks` of a 45° slope prism (8 m
   long, 6 m high, 1 m wide) by two joint sets, bedding dipping 30° out of the
   face every 1.5 m and cross joints dipping 70° into the slope every 2 m;
   φ = ψ = 40°, c = 30 kPa (residual equal to peak), base row fixed, self
   weight. No closed form: for associative joints the lower-bound program is
   the exact rigid–plastic answer and the incremental solve tends to it, so
   the two routes must agree within 0.5 %. Also each joint set reduced alone
   (the other keeps its strength), whose F cannot be below that of both.

Targets: closed forms within 1e-3 by both routes; the slope's routes within
0.5 %; at most 30 LP trials per ``method="limit"`` search to ``tol = 1e-3``.

Run ``python -m ffdem.validation.safety --out validation/report/safety``
(``--quick``: the closed forms with c = 0 and c > 0 once each and the slope by
``method="both"``); it writes ``safety.json`` and ``safety.txt``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

import ffdem
from ffdem.analytic import incline_factor_of_safety, wedge_factor_of_safety

from .hardcases import wedge_system
from .scenes import section_prism

RHO, G = 2500.0, 9.81
#: Targets (fractions).
CLOSED_FORM_TOL = 1e-3
ROUTES_TOL = 5e-3
MAX_LP_TRIALS = 30


def _mc(phi: float, c: float = 0.0, psi: float | None = None, kn: float = 1e9) -> ffdem.MohrCoulomb:
    return ffdem.MohrCoulomb(
        kn=kn,
        ks=0.4 * kn,
        friction_angle=phi,
        cohesion=c,
        dilation_angle=phi if psi is None else psi,
        residual_cohesion=c,
    )


def incline(
    alpha: float = 20.0, phi: float = 30.0, c: float = 0.0, psi: float | None = None
) -> tuple[ffdem.Model, float]:
    """Case 1: the block on a plane dipping at ``alpha``; (model, closed-form F)."""
    s = ffdem.box_grid((1, 1, 2), (2.0, 1.0, 1.0), origin=(0.0, 0.0, -1.0))
    m = ffdem.Model(s, _mc(phi, c, psi))
    m.fix([0])
    a = np.radians(alpha)
    m.add_gravity(RHO, g=(G * np.sin(a), 0.0, -G * np.cos(a)))
    W = RHO * G * float(s.volumes[1])
    return m, incline_factor_of_safety(alpha, phi, c, float(s.contacts.areas[0]), W)


def wedge(phi: float = 20.0, c: float = 2e3, psi: float = 0.0) -> tuple[ffdem.Model, float]:
    """Case 2: the Hoek–Bray wedge; (model, closed-form F)."""
    s, n1, n2 = wedge_system()
    m = ffdem.Model(s, _mc(phi, c, psi))
    m.fix([1, 2])
    m.add_gravity(RHO)
    W = RHO * G * float(s.volumes[0])
    ref = wedge_factor_of_safety([n1, n2], s.contacts.areas, (0.0, 0.0, -W), (phi, phi), (c, c))
    return m, ref


def slope_system(width: float = 1.0) -> ffdem.BlockSystem:
    """Case 3: the 45° slope prism cut by two joint sets (22 blocks, 33 contacts)."""
    verts, faces = section_prism([(0, 0), (8, 0), (8, 2), (4, 6), (0, 6)], width)
    sets = [ffdem.JointSet(30, 90, 1.5), ffdem.JointSet(70, 270, 2.0)]
    return ffdem.cut_blocks((verts, faces), sets)


def jointed_slope(phi: float = 35.0, c: float = 1e4, psi: float | None = None) -> ffdem.Model:
    """Case 3: the jointed slope under its weight, base row fixed."""
    s = slope_system()
    m = ffdem.Model(s, _mc(phi, c, psi, kn=1e10))
    m.fix((s.centroids[:, 2] < 1.0) | (s.centroids[:, 0] < 1.0))  # base row and back wall
    m.add_gravity(RHO)
    return m


#: The phreatic surface of the wet slope: from z = 5 m at the back (x = 0) down to
#: z = 1 m at the toe (x = 8 m), m.
WATER_BACK, WATER_TOE = 5.0, 1.0


def water_table(xy: np.ndarray) -> np.ndarray:
    """Height (m) of the sloping water table at plan points ``xy`` (k, 2)."""
    return WATER_BACK + (WATER_TOE - WATER_BACK) * np.asarray(xy)[:, 0] / 8.0


def wet_slope() -> ffdem.Model:
    """Case 4: the jointed slope with the sloping water table of :func:`water_table`
    (hydrostatic below it, γ_w = 9810 N/m³, in every joint and on the faces)."""
    m = jointed_slope()
    m.set_water(level=lambda x, y: water_table(np.column_stack([x, y])))
    return m


def wet_case(quick: bool, out: Path | None = None) -> dict[str, Any]:
    """The slope dry and with its water table: F by both routes, the trials' figure
    and the pressures for ParaView (``out``)."""
    wet = wet_slope()
    res: dict[str, Any] = {"case": "jointed slope, sloping water table (z = 5 m to 1 m)"}
    lp = ffdem.factor_of_safety(wet, "limit")
    res["limit"] = _row(lp)
    if quick:
        both = ffdem.factor_of_safety(wet, "both", check=ROUTES_TOL)
        res["both"], res["agree"] = _row(both), bool(both.info.get("agree"))
    else:
        inc = ffdem.factor_of_safety(wet, "incremental")
        res["incremental"] = _row(inc)
        res["difference"] = inc.factor / lp.factor - 1.0
        res["agree"] = abs(res["difference"]) <= ROUTES_TOL
    if out is not None:
        import matplotlib

        matplotlib.use("Agg")
        from ffdem import plot

        axes = plot.safety(lp, wet)
        axes[0].figure.savefig(out / "wet_slope_trials.png", dpi=120, bbox_inches="tight")
        state = ffdem.solve(wet, steps=5)  # the slope as it stands, F = 1
        ffdem.write_vtu(out / "wet_slope", wet, state)
        res["files"] = ["wet_slope_trials.png", "wet_slope.vtu", "wet_slope_contacts.vtu",
                        "wet_slope_points.vtu"]  # fmt: skip
    return res


def hard_set_slope() -> ffdem.Model:
    """Case 5: the 92-block slope of the hard set (``ffdem.validation.hardset_scenes``,
    three joint sets, φ = ψ = 40°, c = 0, base row fixed) under its weight and a
    pseudo-static lateral 0.25 g towards the face."""
    from .hardset_scenes import slope_system as hard_slope

    sys_ = hard_slope()
    m = ffdem.Model(sys_, ffdem.MohrCoulomb(kn=1e10, ks=4e9, friction_angle=40.0,
                                            dilation_angle=40.0))  # fmt: skip
    m.fix(sys_.centroids[:, 2] < 1.0)
    m.add_gravity(RHO, g=(0.25 * 9.81, 0.0, -9.81))
    return m


def hard_set_case() -> dict[str, Any]:
    """Case 5 by both routes (full runs only: about 7 s)."""
    m = hard_set_slope()
    lp = ffdem.factor_of_safety(m, "limit")
    inc = ffdem.factor_of_safety(m, "incremental")
    diff = inc.factor / lp.factor - 1.0
    return {"case": "hard-set slope (92 blocks, c = 0), weight + 0.25 g lateral",
            "limit": _row(lp), "incremental": _row(inc), "difference": diff,
            "agree": abs(diff) <= ROUTES_TOL}  # fmt: skip


def _row(r: ffdem.SafetyResult) -> dict[str, Any]:
    return {
        "factor": r.factor,
        "bracket": list(r.bracket),
        "certified": r.certified,
        "trials": len(r.trials),
        "lp_solves": r.info.get("lp_solves", 0),
        "flow": r.info.get("flow", ""),
        "time": r.timings["total"],
        "outcomes": [(t.route, t.factor, t.outcome) for t in r.trials],
    }


def closed_form_case(
    name: str, model: ffdem.Model, ref: float, methods: tuple[str, ...]
) -> dict[str, Any]:
    """One closed-form case by each route: F, relative error, trials."""
    out: dict[str, Any] = {"case": name, "reference": ref}
    for method in methods:
        row = _row(ffdem.factor_of_safety(model, method))
        row["error"] = row["factor"] / ref - 1.0
        out[method] = row
    return out


def slope_case(quick: bool) -> dict[str, Any]:
    """The jointed slope: LP against incremental, and each joint set alone (LP)."""
    m = jointed_slope()
    out: dict[str, Any] = {
        "case": "jointed slope (cut_blocks, 2 sets)",
        "blocks": m.system.n_blocks,
    }
    lp = ffdem.factor_of_safety(m, "limit")
    out["limit"] = _row(lp)
    if quick:  # two incremental trials at F_LP (1 ∓ 0.5 %)
        both = ffdem.factor_of_safety(m, "both", check=ROUTES_TOL)
        out["both"] = _row(both)
        out["agree"] = bool(both.info.get("agree"))
    else:
        inc = ffdem.factor_of_safety(m, "incremental")
        out["incremental"] = _row(inc)
        out["difference"] = inc.factor / lp.factor - 1.0
        out["agree"] = abs(out["difference"]) <= ROUTES_TOL
    tags = m.system.contact_data["joint_set"]
    out["sets"] = {
        int(k): ffdem.factor_of_safety(m, "limit", joint_sets=[int(k)]).factor
        for k in np.unique(tags[tags >= 0])
    }
    return out


def run(quick: bool = False, out: Path | None = None) -> dict[str, Any]:
    """Every case; the metrics that the report and the targets read (figures to ``out``)."""
    t0 = time.perf_counter()
    both = ("limit", "incremental")
    if quick:
        cases = [
            ("incline, c = 0, ψ = φ", *incline(), both),
            ("incline, c = 1 kPa, ψ = 0", *incline(c=1e3, psi=0.0), both),
            ("Hoek–Bray wedge, c = 2 kPa, ψ = 0", *wedge(), ("limit",)),
        ]
    else:
        cases = [
            ("incline, c = 0, ψ = φ", *incline(), both),
            ("incline, c = 0, ψ = 0", *incline(psi=0.0), both),
            ("incline, c = 1 kPa, ψ = φ", *incline(c=1e3), both),
            ("incline, c = 1 kPa, ψ = 0", *incline(c=1e3, psi=0.0), both),
            ("Hoek–Bray wedge, c = 2 kPa, ψ = 0", *wedge(), both),
            ("Hoek–Bray wedge, φ = 35°, c = 0, ψ = 0", *wedge(phi=35.0, c=0.0), both),
        ]
    rows = [closed_form_case(name, m, ref, methods) for name, m, ref, methods in cases]
    slope = slope_case(quick)
    wet = wet_case(quick, out)
    hard = None if quick else hard_set_case()
    errors = [abs(r[k]["error"]) for r in rows for k in both if k in r]
    lp_trials = [r["limit"]["trials"] for r in rows] + [slope["limit"]["trials"]]
    targets = {
        "closed_forms": max(errors) <= CLOSED_FORM_TOL,
        "routes_agree": bool(slope["agree"])
        and bool(wet["agree"])
        and (hard is None or bool(hard["agree"])),
        "water_lowers_f": wet["limit"]["factor"] < slope["limit"]["factor"],
        "lp_trials": max(lp_trials) <= MAX_LP_TRIALS,
        "sets_not_below_all": all(
            f >= slope["limit"]["factor"] * (1 - 1e-3) for f in slope["sets"].values()
        ),
    }
    return {
        "quick": quick,
        "closed_forms": rows,
        "slope": slope,
        "wet_slope": wet,
        "hard_set_slope": hard,
        "worst_closed_form_error": max(errors),
        "most_lp_trials": max(lp_trials),
        "targets": targets,
        "time": time.perf_counter() - t0,
    }


def report(d: dict[str, Any]) -> str:
    """The metrics as text: one line per case and route, then the slope and the targets."""
    lines = ["Factor of safety by strength reduction" + (" (quick)" if d["quick"] else ""), ""]
    lines.append(f"{'case':42s} {'route':12s} {'closed form':>11s} {'F':>9s} {'error':>9s} "
                 f"{'trials':>6s} {'LPs':>4s}")  # fmt: skip
    for r in d["closed_forms"]:
        for k in ("limit", "incremental"):
            if k in r:
                x = r[k]
                lines.append(
                    f"{r['case']:42s} {k:12s} {r['reference']:11.5f} {x['factor']:9.5f} "
                    f"{x['error']:+9.1e} {x['trials']:6d} {x['lp_solves']:4d}"
                )
    s = d["slope"]
    lines += ["", f"{s['case']}, {s['blocks']} blocks:"]
    lines.append(f"  limit: F = {s['limit']['factor']:.5f} in {s['limit']['trials']} trials")
    if "incremental" in s:
        lines.append(
            f"  incremental: F = {s['incremental']['factor']:.5f} in "
            f"{s['incremental']['trials']} trials; difference {100 * s['difference']:+.3f} %"
        )
    if "both" in s:
        lines.append(
            f"  incremental check at F_LP (1 ∓ 0.5 %): {'agrees' if s['agree'] else 'DISAGREES'}"
        )
    for k, f in s["sets"].items():
        lines.append(f"  joint set {k} reduced alone: F = {f:.5f}")
    w = d["wet_slope"]
    lines += ["", f"{w['case']}:"]
    lines.append(f"  limit: F = {w['limit']['factor']:.5f} in {w['limit']['trials']} trials "
                 f"(dry {s['limit']['factor']:.5f})")  # fmt: skip
    if "incremental" in w:
        lines.append(
            f"  incremental: F = {w['incremental']['factor']:.5f} in "
            f"{w['incremental']['trials']} trials; difference {100 * w['difference']:+.3f} %"
        )
    if "both" in w:
        lines.append(
            f"  incremental check at F_LP (1 ∓ 0.5 %): {'agrees' if w['agree'] else 'DISAGREES'}"
        )
    h = d.get("hard_set_slope")
    if h:
        lines += ["", f"{h['case']}:"]
        lines.append(
            f"  limit: F = {h['limit']['factor']:.5f} in {h['limit']['trials']} trials; "
            f"incremental: F = {h['incremental']['factor']:.5f} in "
            f"{h['incremental']['trials']} trials; difference {100 * h['difference']:+.3f} %"
        )
    lines += [
        "",
        "targets: " + ", ".join(f"{k} {'met' if v else 'MISSED'}" for k, v in d["targets"].items()),
    ]
    lines.append(f"total {d['time']:.1f} s")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the cases, print the report; ``--out DIR`` writes safety.json and safety.txt."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--quick", action="store_true", help="fewer cases; the slope by method='both'")
    args = p.parse_args(argv)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
    d = run(args.quick, args.out)
    text = report(d)
    print(text)
    if args.out is not None:
        (args.out / "safety.json").write_text(json.dumps(d, indent=1))
        (args.out / "safety.txt").write_text(text + "\n")
    return 0 if all(d["targets"].values()) else 1


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
