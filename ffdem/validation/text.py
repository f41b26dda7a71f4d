"""The prose of the Boussinesq report, generated from the metrics of one run.

Nothing in ``report.md`` is typed by hand: the sentences are templates filled
with the measured numbers, and those that judge a result (a target met or
not, the lateral motion much smaller or not) choose their words from the
numbers.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from . import equal_error
from .boussinesq import FIXED_RADIUS, fitted_rate

#: Targets of issue 3 for ν = 0, traction BCs, at 35³ (fractions; order in h).
TARGETS = {"displacement": 0.003, "sigma_z": 0.015, "order": 1.0}
TARGET_N = 35

Rec = dict[str, Any]


def _pct(x: float | None, digits: int = 2) -> str:
    return "–" if x is None else f"{100 * x:.{digits}f} %"


def _l2(rec: Rec, key: str, region: str = "errors") -> float:
    return float(rec[region][key]["l2"])


def _find(records: Sequence[Rec], **kw: Any) -> Rec | None:
    for r in records:
        if all(r.get(k) == v for k, v in kw.items()):
            return r
    return None


def ladder(records: Sequence[Rec], nu: float, order: Sequence[str]) -> list[Rec]:
    """One traction-ladder record per n for ν, by increasing n.

    The errors do not depend on the solver (each solves to a relative residual
    of 1e-8), so each n takes the record of the first solver in ``order``.
    """
    rank = {s: i for i, s in enumerate(order)}
    best: dict[int, Rec] = {}
    for r in records:
        if r["role"] in ("speed", "convergence") and r["nu"] == nu:
            old = best.get(r["n"])
            if old is None or rank.get(r["solver"], 99) < rank.get(old["solver"], 99):
                best[r["n"]] = r
    return [best[n] for n in sorted(best)]


def rates(rows: Sequence[Rec], region: str = "errors") -> dict[str, float]:
    """Fitted orders of displacement, w and σ_z over the rows (empty for < 2 sizes)."""
    if len(rows) < 2:
        return {}
    h = np.array([r["h"] for r in rows])
    return {
        k: fitted_rate(h, np.array([_l2(r, k, region) for r in rows]))
        for k in ("displacement", "w", "sigma_z")
    }


def family_rows(
    records: Sequence[Rec], family: str, nu: float, order: Sequence[str] = ("direct", "amg")
) -> list[Rec]:
    """Traction-ladder records of one family for ν, by increasing n.

    ``family`` is ``"rigid"`` (the rigid ladder, :func:`ladder`, with the solver
    ``order`` of the plan), ``"deformable"`` or ``"fe-<element>"``.
    """
    if family == "rigid":
        return ladder(records, nu, order)
    rows = [r for r in records if r.get("family") == family and r["nu"] == nu]
    return sorted(rows, key=lambda r: r["n"])


def families(records: Sequence[Rec]) -> list[str]:
    """The families present: rigid first, then deformable, then the FE elements."""
    out = ["rigid"] if any(r["role"] in ("speed", "convergence") for r in records) else []
    fam = sorted({r["family"] for r in records if "family" in r})
    return out + [f for f in fam if f == "deformable"] + [f for f in fam if f != "deformable"]


def family_rates(records: Sequence[Rec], nus: Sequence[float]) -> dict[str, dict[str, Any]]:
    """Fitted orders per non-rigid family and ν (``metrics.json``'s ``family_rates``)."""
    out: dict[str, dict[str, Any]] = {}
    for fam in families(records):
        if fam == "rigid":
            continue
        out[fam] = {
            f"{nu:g}": {
                region: rates(family_rows(records, fam, nu), region)
                for region in ("errors", "errors_fixed")
            }
            for nu in nus
        }
    return out


def _dofs(r: Rec) -> Any:
    return r.get("n_free_dofs", "–")


def _families_section(records: Sequence[Rec], plan: dict[str, Any]) -> list[str]:
    """Rigid blocks, deformable blocks and the FE peer side by side, with judged sentences."""
    fams = families(records)
    if len(fams) < 2:
        return []
    out = [
        "## Three model families: rigid blocks, deformable blocks, finite elements",
        "",
        "The same cube, loads (traction BCs), evaluation points (the n³ block centroids) and"
        " metric for every family: *rigid* is the faithful rigid-block model above;"
        " *deformable* gives every block six strain DOFs, with the continuum calibration of"
        " `model.set_deformable()`; *fe-hex1* / *fe-tet1* is the scikit-fem peer"
        " (`ffdem/validation/fe_peer.py`: n³ trilinear hexahedra, or six linear tetrahedra"
        " per cube, CHOLMOD), its displacement taken at the cube centres and its stress"
        " averaged over each cube. DOFs are the free unknowns of the solve. Wall time covers"
        " build, solve and measurement of that run.",
        "",
        "| family | ν | n | DOFs | displacement R ≥ 5h | σ_z R ≥ 5h | σ_z recovered R ≥ 5h "
        f"| displacement R ≥ {FIXED_RADIUS:g} m | σ_z R ≥ {FIXED_RADIUS:g} m "
        f"| σ_z recovered R ≥ {FIXED_RADIUS:g} m | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for nu in plan["nus"]:
        for fam in fams:
            rows = family_rows(records, fam, nu, plan["ladder_solvers"])
            for r in rows:
                out.append(
                    f"| {fam} | {nu:g} | {r['n']} | {_dofs(r)} | {_pct(_l2(r, 'displacement'))} "
                    f"| {_pct(_l2(r, 'sigma_z'))} | {_recovered(r, 'errors_recovered')} "
                    f"| {_pct(_l2(r, 'displacement', 'errors_fixed'))} "
                    f"| {_pct(_l2(r, 'sigma_z', 'errors_fixed'))} "
                    f"| {_recovered(r, 'errors_fixed_recovered')} | {r['wall_time']:.1f} |"
                )
            b = rates(rows, "errors_fixed")
            if b:
                rr = _recovered_rates(rows)
                out.append(
                    f"| {fam} | {nu:g} | fitted order | | {rates(rows)['displacement']:.2f} "
                    f"| {rates(rows)['sigma_z']:.2f} | {rr[0]} | {b['displacement']:.2f} "
                    f"| {b['sigma_z']:.2f} | {rr[1]} | |"
                )
    out += [
        "",
        "*σ_z recovered* is `Result.recovered_stress`, the face-traction read-out of the"
        " deformable blocks (each face's traction as its resultant at the face centroid;"
        ' docs/theory.md §13, "Stress recovery"); *σ_z* is the raw block average C : ε.',
        "",
    ]
    out += _families_judged(records, plan, fams)
    out += equal_error.section(records, plan["nus"])
    return out


def _recovered(r: Rec, region: str) -> str:
    return _pct(r[region]["sigma_z"]["l2"]) if region in r else "–"


def _recovered_rates(rows: Sequence[Rec]) -> tuple[str, str]:
    """Fitted orders of the recovered σ_z (R ≥ 5h, fixed region), or dashes."""
    if len(rows) < 2 or any("errors_recovered" not in r for r in rows):
        return "–", "–"
    h = np.array([r["h"] for r in rows])
    return tuple(  # type: ignore[return-value]
        f"{fitted_rate(h, np.array([r[reg]['sigma_z']['l2'] for r in rows])):.2f}"
        for reg in ("errors_recovered", "errors_fixed_recovered")
    )


def _families_judged(records: Sequence[Rec], plan: dict[str, Any], fams: list[str]) -> list[str]:
    """Sentences comparing the families at the largest size all of them ran, per ν."""
    out = []
    for nu in plan["nus"]:
        order = plan["ladder_solvers"]
        by = {f: {r["n"]: r for r in family_rows(records, f, nu, order)} for f in fams}
        common = set.intersection(*(set(v) for v in by.values())) if by else set()
        if not common:
            continue
        n = max(common)
        parts = [
            f"{f} {_pct(_l2(by[f][n], 'displacement'))} (σ_z {_pct(_l2(by[f][n], 'sigma_z'))},"
            f" {_dofs(by[f][n])} DOFs)"
            for f in fams
        ]
        best = min(fams, key=lambda f: _l2(by[f][n], "displacement"))
        para = (
            f"At ν = {nu:g} and {n}³ the displacement error over R ≥ 5h is "
            + ", ".join(parts)
            + f"; the smallest is {best}'s."
        )
        if "rigid" in by and "deformable" in by:
            r, d = by["rigid"][n], by["deformable"][n]
            ratio = _l2(r, "displacement") / max(_l2(d, "displacement"), 1e-300)
            word = "smaller" if ratio > 1 else "larger"
            para += (
                f" The deformable blocks' error is {max(ratio, 1 / ratio):.1f} times {word}"
                " than the rigid blocks'."
            )
        out += [para, ""]
    return out


def _setup(plan: dict[str, Any], env: dict[str, Any]) -> list[str]:
    return [
        "# Boussinesq validation: the seed case of Guo & Li (2002)",
        "",
        f"Generated by `{env['command']}` on {env['date']}, on {env['cpus']} CPUs "
        f"({env['machine']}, Python {env['python']}, BLAS {env['blas']}, ffdem {env['ffdem']}). "
        f"Total wall time {env['wall_time_total']:.0f} s, of which figures "
        f"{env['wall_time_figures']:.0f} s; load average at the end"
        f" {env['load_average_at_end'][0]:.1f} (1 min) on {env['cpus']} CPUs. Every number"
        " below is in `metrics.json` of the same run; nothing in this file is typed by hand.",
        "",
        "## Set-up",
        "",
        "- A 70 m cube of n³ rigid blocks (h = 70 m / n; the paper: 35³ = 42,875 blocks of 2 m),"
        " free top face, P = 100 kN downwards at the centre of the top face, G = 3·10⁷ Pa.",
        "- Springs from `Elastic.from_continuum(E, ν, h)`: kn = E/h, ks = 2G/h. The lattice has"
        " the continuum's E and G, and an effective Poisson ratio of 0 (docs/theory.md §12.2).",
        "- `traction` (the paper's set-up): the Boussinesq tractions σ·n on x = 0, x = 70,"
        " y = 0, y = 70 and z = 0, integrated with the face quadrature (2 × 2 Gauss). The model"
        " has no support: it floats, and the solver removes its rigid motion.",
        "- `displacement`: the Boussinesq displacement prescribed at the centroid of every block"
        " that touches those five faces (translations; the rotations stay free).",
        "- Errors are taken on the block centroids against the analytic field at the same"
        " points, over the interior R ≥ 5h from the load (blocks with a prescribed displacement"
        " left out). *L2* is ‖e‖/‖a‖ over those blocks; *max* is max |e| / max |a| (pointwise"
        " vector norms). The displacement is compared after a least-squares rigid-motion fit"
        " (*fit*) and relative to the z = 0 plane as the paper does (*z0*: each block minus the"
        " bottom block of its column, for both fields). σ_z is the Love–Weber block stress.",
        "",
    ]


def _targets(records: Sequence[Rec], rows0: Sequence[Rec], plan: dict[str, Any]) -> list[str]:
    ref = _find(records, role="main", n=TARGET_N, nu=0.0, bc="traction") or _find(
        records, n=TARGET_N, nu=0.0, bc="traction"
    )
    out = ["## Targets (ν = 0, traction BCs)", ""]
    if ref is None:
        return out + [
            f"This run has no {TARGET_N}³ ν = 0 traction case, so the targets, stated for "
            f"{TARGET_N}³, are not checked here; `make validate` checks them.",
            "",
        ]
    r5 = rates(rows0).get("displacement")
    rf = rates(rows0, "errors_fixed").get("displacement")
    sizes = ", ".join(f"{r['n']}" for r in rows0)

    def ok(flag: bool | None) -> str:
        return "–" if flag is None else ("met" if flag else "**not met**")

    out += [
        "| quantity | target | measured | |",
        "|---|---|---|---|",
        f"| displacement, rigid fit, {TARGET_N}³, R ≥ 5h | ≤ {_pct(TARGETS['displacement'], 1)} "
        f"| {_pct(_l2(ref, 'displacement'))} | "
        f"{ok(_l2(ref, 'displacement') <= TARGETS['displacement'])} |",
        f"| σ_z, {TARGET_N}³, R ≥ 5h | ≤ {_pct(TARGETS['sigma_z'], 1)} "
        f"| {_pct(_l2(ref, 'sigma_z'))} | {ok(_l2(ref, 'sigma_z') <= TARGETS['sigma_z'])} |",
    ]
    for what, rate in (("R ≥ 5h", r5), (f"R ≥ {FIXED_RADIUS:g} m", rf)):
        shown = "–" if rate is None else f"{rate:.2f}"
        out.append(
            f"| observed order of the displacement error, {what} (n = {sizes}) "
            f"| ≥ {TARGETS['order']:g} | {shown} "
            f"| {ok(None if rate is None else rate >= TARGETS['order'])} |"
        )
    out += [""]
    if r5 is not None and rf is not None and r5 < TARGETS["order"] <= rf:
        out += [
            "The order over R ≥ 5h is below one while the order at fixed points is above it."
            " The region R ≥ 5h grows towards the load as h falls. Near the load the Boussinesq"
            " field is self-similar (u ∝ 1/R), so the relative error of the blocks a few h from"
            " the load does not fall with h. A scaling argument gives a contribution of order"
            " h^½ to the relative L2 error over R ≥ 5h, which takes over as h → 0. Over a fixed"
            f" set of points (R ≥ {FIXED_RADIUS:g} m) the error falls faster than first order.",
            "",
        ]
        first, last = rows0[0], rows0[-1]
        out += [
            "The largest pointwise displacement error over R ≥ 5h bears this out: it is"
            f" {_pct(first['errors']['displacement']['max'])} at {first['n']}³ and"
            f" {_pct(last['errors']['displacement']['max'])} at {last['n']}³, while over"
            f" R ≥ {FIXED_RADIUS:g} m it falls from"
            f" {_pct(first['errors_fixed']['displacement']['max'])} to"
            f" {_pct(last['errors_fixed']['displacement']['max'])}.",
            "",
        ]
    return out


CASE_HEAD = [
    "| case | solver | displacement fit | w fit | displacement z0 | w z0 | lateral fit | σ_z "
    "| stress tensor | max displ. | max σ_z | wall (s) |",
    "|---|---|---|---|---|---|---|---|---|---|---|---|",
]


def _case_row(r: Rec) -> str:
    e = r["errors"]
    solver = r["solver"] if r["solver"] == r["method"] else f"{r['solver']} ({r['method']})"
    return (
        f"| {r['n']}³ ν = {r['nu']:g} {r['bc']} | {solver} | {_pct(e['displacement']['l2'])} "
        f"| {_pct(e['w']['l2'])} | {_pct(e['displacement_z0']['l2'])} | {_pct(e['w_z0']['l2'])} "
        f"| {_pct(e['lateral']['l2'], 1)} | {_pct(e['sigma_z']['l2'])} "
        f"| {_pct(e['stress']['l2'], 1)} | {_pct(e['displacement']['max'], 1)} "
        f"| {_pct(e['sigma_z']['max'], 1)} | {r['wall_time']:.1f} |"
    )


def _poisson(mains: Sequence[Rec], rows: dict[float, list[Rec]]) -> list[str]:
    """The ν ≠ 0 lateral deficit, with the ν = 0 run as the evidence.

    ``rows`` maps ν to its traction ladder (for the orders quoted).
    """
    t0 = next((r for r in mains if r["bc"] == "traction" and r["nu"] == 0.0), None)
    tn = next((r for r in mains if r["bc"] == "traction" and r["nu"] != 0.0), None)
    if t0 is None or tn is None:
        return []
    nu = tn["nu"]
    o0, on = t0["outward"], tn["outward"]
    out = [f"## The lateral deficit at ν = {nu:g}: the missing Poisson effect", ""]
    para = (
        f"At ν = {nu:g} (the paper's case) the vertical displacement is within"
        f" {_pct(_l2(tn, 'w'))} of Boussinesq after the rigid fit ({_pct(_l2(tn, 'w_z0'))}"
        f" relative to z = 0) and σ_z within {_pct(_l2(tn, 'sigma_z'))}, but the displacement"
        f" vector is off by {_pct(_l2(tn, 'displacement'), 1)}, its horizontal part alone by"
        f" {_pct(_l2(tn, 'lateral'), 0)}. The same lattice at ν = 0 gives"
        f" {_pct(_l2(t0, 'displacement'))} for the vector and {_pct(_l2(t0, 'lateral'), 1)} for"
        " the horizontal part."
    )
    if _l2(tn, "lateral") > 1.0:
        para += (
            " A horizontal error above 100 % means that after the fit the lattice's horizontal"
            " field is not a scaled-down copy of the continuum's but a different one: the side"
            f" tractions of the ν = {nu:g} field act on a lattice without Poisson coupling."
        )
    out.append(para)
    out.append("")
    if on["analytic"] is not None and o0["analytic"] is not None:
        ratio_n = on["ffdem"] / on["analytic"]
        ratio_0 = o0["ffdem"] / o0["analytic"]
        judged = "much smaller than" if abs(ratio_n) < 0.5 else "comparable to"
        out.append(
            "Under the load the compressed soil bulges outwards through Poisson's effect. The"
            " mean outward (radial) displacement at depths 12–25 m and radii 4–20 m, after the"
            f" rigid fit, is {on['ffdem']:.3g} m in ffdem against {on['analytic']:.3g} m in"
            f" Boussinesq at ν = {nu:g} ({100 * ratio_n:.0f} %), {judged} the analytic value"
            + (", as the paper found" if abs(ratio_n) < 0.5 else "")
            + f". At ν = 0 it is {o0['ffdem']:.3g} m against {o0['analytic']:.3g} m"
            f" ({100 * ratio_0:.0f} %)."
        )
        out.append("")
    r0, rn = rates(rows.get(0.0, [])), rates(rows.get(nu, []))
    trend = ""
    if r0 and rn:
        trend = (
            f" On the traction ladder the ν = 0 displacement error falls with an observed order"
            f" of {r0['displacement']:.2f} in h, while at ν = {nu:g} its order is"
            f" {rn['displacement']:.2f} (w {rn['w']:.2f}, σ_z {rn['sigma_z']:.2f}): refining"
            f" the blocks does not remove the ν = {nu:g} error, so it is not discretisation error."
        )
    out += [
        "The two runs differ only in ν, which enters the springs through E = 2G(1 + ν) and the"
        " reference field through its Poisson coupling. A block is rigid and each of its six"
        " faces is an independent set of springs, so a vertical squeeze of a block loads no"
        " spring on its side faces: the lattice's C₁₂ is 0 and its effective Poisson ratio is 0"
        " (docs/theory.md §12.2). It can represent the ν = 0 continuum; it cannot represent"
        " the lateral"
        f" expansion of a ν = {nu:g} continuum.{trend} The deficit is a property of the"
        " rigid-block model, the one the seed paper reports, and is left in the faithful model"
        " on purpose.",
        "",
    ]
    d0 = next((r for r in mains if r["bc"] == "displacement" and r["nu"] == 0.0), None)
    dn = next((r for r in mains if r["bc"] == "displacement" and r["nu"] == nu), None)
    if d0 is not None and dn is not None:
        out += [
            "With the analytic displacement prescribed on the five faces instead of the"
            f" tractions, ν = 0 gives {_pct(_l2(d0, 'displacement'))} (displacement) and"
            f" {_pct(_l2(d0, 'sigma_z'))} (σ_z), against {_pct(_l2(t0, 'displacement'))} and"
            f" {_pct(_l2(t0, 'sigma_z'))} with tractions. At ν = {nu:g} the faces are held on the"
            " continuum's lateral expansion, which the lattice does not continue inside:"
            f" {_pct(_l2(dn, 'displacement'), 1)} (displacement), {_pct(_l2(dn, 'w'))} (w),"
            f" {_pct(_l2(dn, 'sigma_z'))} (σ_z).",
            "",
        ]
    return out


def _convergence(rows_by_nu: dict[float, list[Rec]]) -> list[str]:
    cols = [(nu, rows) for nu, rows in rows_by_nu.items() if rows]
    if not cols:
        return []
    out = [
        "## Convergence (traction BCs)",
        "",
        "Relative L2 errors against block size. *R ≥ 5h* is the interior of the targets;"
        f" *R ≥ {FIXED_RADIUS:g} m* is one region for every n. The fitted order is the"
        " least-squares slope of log(error) against log(h). Each row names the solver of its"
        " run; every solve reaches a relative residual of 1e-8, far below these errors.",
        "",
        "| ν | n | h (m) | solver | displacement R ≥ 5h | w R ≥ 5h | σ_z R ≥ 5h "
        f"| displacement R ≥ {FIXED_RADIUS:g} m | σ_z R ≥ {FIXED_RADIUS:g} m |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for nu, rows in cols:
        for r in rows:
            out.append(
                f"| {nu:g} | {r['n']} | {r['h']:.3g} | {r['method']} "
                f"| {_pct(_l2(r, 'displacement'))} "
                f"| {_pct(_l2(r, 'w'))} | {_pct(_l2(r, 'sigma_z'))} "
                f"| {_pct(_l2(r, 'displacement', 'errors_fixed'))} "
                f"| {_pct(_l2(r, 'sigma_z', 'errors_fixed'))} |"
            )
        a, b = rates(rows), rates(rows, "errors_fixed")
        if a:
            out.append(
                f"| {nu:g} | fitted order | | | {a['displacement']:.2f} | {a['w']:.2f} "
                f"| {a['sigma_z']:.2f} | {b['displacement']:.2f} | {b['sigma_z']:.2f} |"
            )
    out += [""]
    return out


def _speed(
    records: Sequence[Rec], plan: dict[str, Any], skipped: Sequence[dict[str, Any]]
) -> list[str]:
    rows = sorted(
        (r for r in records if r["role"] == "speed"),
        key=lambda r: (r["n"], r["solver"]),
    )
    if not rows:
        return []
    out = [
        "## Speed against error (ν = 0, traction BCs)",
        "",
        "Wall time of one case: model build, solve (factorisation or preconditioner set-up and"
        " the solve) and error measurement; CPU time is the process's over the same span, all"
        " threads. Where other work shares the machine, wall times carry its noise.",
        "",
        "| n | blocks | free DOFs | solver | wall (s) | CPU (s) | factor / setup (s) "
        "| solve (s) | iterations | displacement R ≥ 5h | σ_z R ≥ 5h |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        t = r["timings"]
        out.append(
            f"| {r['n']} | {r['n_blocks']} | {r['n_free_dofs']} | {r['solver']} "
            f"| {r['wall_time']:.2f} | {r['cpu_time']:.2f} | {t.get('factor', float('nan')):.2f} "
            f"| {t.get('solve', float('nan')):.2f} | {r.get('iterations', '–')} "
            f"| {_pct(_l2(r, 'displacement'))} "
            f"| {_pct(_l2(r, 'sigma_z'))} |"
        )
    above = [n for n in plan["ladder"] if n > plan["direct_max_n"]]
    if above and "direct" in plan["ladder_solvers"]:
        out += [
            "",
            f"The direct solver is not run above {plan['direct_max_n']}³ (sizes "
            f"{', '.join(map(str, above))}): its flops grow as about n⁶ (docs/theory.md §12.4),"
            " which"
            " would overrun the time budget of `make validate`.",
        ]
    for sk in skipped:
        left = (
            f"the {sk['left_s']:.0f} s left of the budget of {plan['budget']:g} s"
            if sk["left_s"] > 0
            else f"the budget of {plan['budget']:g} s, already spent"
        )
        out += [
            "",
            f"{sk['n']}³ with {sk['solver']} was left out: its predicted time,"
            f" {sk['predicted_s']:.0f} s (scaled from the largest run of that solver),"
            f" exceeded {left}.",
        ]
    out += [""]
    return out


CAPTIONS = {
    "vectors.png": "Displacement vectors on the vertical section through the load, relative to"
    " z = 0: ffdem (left) and Boussinesq (right), same scale (paper Fig. 3).",
    "w_depth.png": "Vertical displacement against depth under the load, relative to z = 0"
    " (paper Fig. 4); squares: the displacement-BC variant.",
    "w_lines.png": "Vertical displacement along horizontal lines at three depths (paper Fig. 5).",
    "sigma_z.png": "σ_z against depth under the load, and against horizontal distance at three"
    " depths (paper Figs 6–7).",
    "sigma_maps.png": "σ_z on the section: ffdem | Boussinesq | relative error (paper Fig. 8).",
    "lateral.png": "Horizontal displacement u_x on the block row nearest 16 m depth, after the"
    " fit:"
    " the missing Poisson effect at ν ≠ 0, and its absence at ν = 0.",
    "convergence.png": "Interior errors against block size with the fitted order (legend);"
    " solid ν = 0, dotted ν ≠ 0.",
    "speed.png": "Displacement error (R ≥ 5h) against wall time for every family and solver:"
    " rigid blocks (direct, AMG), deformable blocks and the FE peer, one panel per ν; the"
    " labels give n; a cross marks the FE time at the largest deformable run's error"
    " (log–log interpolation along the FE ladder of the same run), labelled with the ratio"
    " of the deformable run's wall time to it.",
}


def markdown(
    records: Sequence[Rec],
    plan: dict[str, Any],
    figs: Sequence[str],
    env: dict[str, Any],
    skipped: Sequence[dict[str, Any]] = (),
    skipped_families: Sequence[dict[str, Any]] = (),
) -> str:
    """The whole ``report.md`` from the run's metrics records and environment."""
    mains = [r for r in records if r["role"] == "main"]
    by_nu = {nu: ladder(records, nu, plan["ladder_solvers"]) for nu in plan["nus"]}
    rows0 = by_nu.get(0.0, [])
    lines = _setup(plan, env)
    lines += _targets(records, rows0, plan)
    if mains:
        lines += [f"## Errors at {plan['n']}³", "", *CASE_HEAD]
        lines += [_case_row(r) for r in mains]
        lines += [""]
    lines += _poisson(mains, by_nu)
    lines += _convergence(by_nu)
    lines += _speed(records, plan, skipped)
    lines += _families_section(records, plan)
    for sk in skipped_families:
        if "reason" in sk:
            lines += [f"The {sk['family']} family was not run: {sk['reason']}.", ""]
        else:
            lines += [
                f"{sk['family']} at {sk['n']}³ ν = {sk['nu']:g} was left out: its predicted"
                f" time, {sk['predicted_s']:.0f} s, exceeded the {max(sk['left_s'], 0):.0f} s"
                " left of the family budget.",
                "",
            ]
    if figs:
        lines += ["## Figures", ""]
        for f in figs:
            lines += [f"![{f}]({f})", "", CAPTIONS.get(f, f), ""]
    lines += [
        "## Nonlinear joints",
        "",
        "`make validate` also runs `python -m ffdem.validation.nonlinear`, whose closed-form "
        "checks (friction on an incline, a no-tension column, direct shear) and the seed "
        "cube with Mohr–Coulomb joints are in [nonlinear/nonlinear.md](nonlinear/nonlinear.md).",
        "",
        "## Reproduce",
        "",
        "```bash",
        "make validate                                          # this report",
        "python -m ffdem validate boussinesq --n 15 --nu 0 --bc traction --ladder none "
        "--out out/b15",
        "```",
        "",
    ]
    return "\n".join(lines)
