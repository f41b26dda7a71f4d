"""A tunnel in jointed rock, excavated in two stages: the crown wedge with and without bolts.

Physics. A 16 m × 14 m section (1 m thick, plane motion) of rock cut by three
joint sets (``ffdem.cut_blocks``): horizontal bedding every 2 m, and two
conjugate sets dipping 60° east and west every 3 m, which cut each bed into
triangles and hexagons. The joints are Mohr–Coulomb, φ = ψ = 25°, no cohesion
or tension (associative: the Newton solve can certify a collapse by its
incremental potential, docs/nonlinear.md). The rock (ρ = 2600 kg/m³) is in its
in-situ state, ``geostatic`` with K0 = 0.5 below the free surface at z = 14 m;
blocks on the sides and the base are held. The tunnel is excavated in two
stages (``Model.excavate``): the top heading (the hexagon at the crown and the
two triangles beside it, z = 4–6 m), then the bench below it.

The crown wedge. The heading exposes, on its roof, a triangular prism with
its apex up (block 39 of the cut: base 2.31 m on the roof, faces on the two
60° sets, i.e. at α = 30° from the vertical) and, beside it, two keystones
that lean on it. A wedge whose faces make α with the vertical and carry the
normal forces N (the rock's clamping) and friction ≤ N tan φ stays only if

    W + 2 N (sin α − tan φ cos α) ≤ 2 N · 0   (no bolt),

so with φ < α it falls whatever the clamping: the clamping itself drives it
down (sin α > tan φ cos α). Bolted by n bolts of capacity T_y along the
vertical, it stands while

    W + 2 N (sin α − tan φ cos α) ≤ n T_y.

Checks.

1. Without bolts the heading stage is a certified collapse (the potential
   unbounded below along the mechanism) before the excavation's tractions are
   fully released, and the blocks of the mechanism (``result.info
   ["mechanism_blocks"]``) are the crown wedge and its keystones.
2. With three grouted bolts (T_y = 200 kN, 5 cm² bars, vertical, from the
   roof 3.5 m into the rock) installed on the heading stage, both stages
   stand; the bolts carry a fraction of their capacity (their forces are
   reported), measured from the state in which they were installed.
3. Statics of the same section without the in-situ stress, by the
   lower-bound program (``ffdem.limit_analysis``, gravity scaled by λ): the
   unbolted crown has no equilibrium for any λ > 0, the bolted crown carries
   its gravity (λ ≥ 1) with the bolts' capacities in the program.
4. The factor of safety of the unsupported crown (``ffdem.factor_of_safety``
   of the unbolted heading stage, from its in-situ start). It is below 1:
   the strengths must *grow* (tan φ_F = tan φ / F) until the crown stands.
   With the surrounding rock held, the lower-bound program can clamp the
   wedge as hard as it needs, so by the inequality above the wedge stands
   once tan φ_F > tan α: F = tan φ / tan α = tan 25° / tan 30° = 0.80766. The
   incremental route clamps it with the in-situ stress only (finite N), so
   its F lies at or a little below that. The trials at F < 1 keep the joints
   associative (``dilation="auto"`` of :mod:`ffdem.laws.reduction`: tan ψ
   scaled with tan φ), the problem for which the program is exact; under
   3DEC's cap ψ_F = min(ψ, φ_F) they would be non-associative and the two
   routes would answer different questions (``experiments/tunnel_safety.py``).
   Checked: the LP route's F against the closed form (within its ``tol``),
   the incremental search's F against the LP's (within 1 %), and
   ``method="both"``'s check (incremental trials stand at F_LP (1 − 0.005) and
   collapse at F_LP (1 + 0.005)).

Run ``python -m ffdem.validation.tunnel --out validation/report/tunnel``; it
writes ``report.md``, ``metrics.json`` and ``tunnel.png``. ``--quick`` runs
the coarser load stepping the tests run.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

import ffdem
from ffdem.laws.insitu import geostatic

WIDTH, HEIGHT, THICK = 16.0, 14.0, 1.0
RHO, K0, PHI = 2600.0, 0.5, 25.0
KN = 1e10
#: Blocks of the cut (ffdem.cut_blocks of :func:`rock`): the heading (the crown hexagon and
#: the triangles beside it), the bench below it, the crown wedge and its two keystones.
HEADING = (28, 29, 32)
BENCH = (24, 27, 17)
WEDGE = (39, 40, 42)
#: The bolts: x positions (m) of three vertical grouted bolts from the roof (z = 6 m).
BOLT_X = (7.3, 7.9, 8.6)
BOLT_TOP, ROOF = 9.5, 6.0
CAPACITY, AREA = 2e5, 5e-4


def section() -> ffdem.BlockSystem:
    """The jointed section: bedding every 2 m and two conjugate 60° sets every 3 m."""
    sets = [
        ffdem.JointSet(dip=0.0, dip_direction=0.0, spacing=2.0, origin=(0.0, 0.0, 0.0)),
        ffdem.JointSet(dip=60.0, dip_direction=90.0, spacing=3.0, origin=(8.0, 0.0, 8.0)),
        ffdem.JointSet(dip=60.0, dip_direction=270.0, spacing=3.0, origin=(8.0, 0.0, 8.0)),
    ]
    return ffdem.cut_blocks(((0.0, 0.0, 0.0), (WIDTH, THICK, HEIGHT)), sets)


def rock(insitu: bool = True) -> ffdem.Model:
    """The section's model: joints, supports (sides and base), gravity, in-situ stress."""
    s = section()
    law = ffdem.MohrCoulomb(kn=KN, ks=KN, friction_angle=PHI, dilation_angle=PHI)
    m = ffdem.Model(s, law)
    b = s.boundary
    far = np.zeros(s.n_blocks, dtype=bool)
    side = (np.abs(b.normals[:, 0]) > 0.99) | (b.normals[:, 2] < -0.99)
    far[b.blocks[side]] = True
    m.fix(far)
    m.fix(~far, ["uy", "rx", "rz"])  # plane motion in x–z
    m.add_gravity(RHO)
    if insitu:
        m.set_initial_stress(geostatic(RHO, z_top=HEIGHT, K0=K0))
    return m


def add_bolts(stage: ffdem.Model) -> None:
    """Three vertical grouted bolts through the crown wedge, installed on ``stage``."""
    for x in BOLT_X:
        stage.add_bolt((x, 0.5 * THICK, ROOF), (x, 0.5 * THICK, BOLT_TOP), capacity=CAPACITY,
                       area=AREA)  # fmt: skip


def _ids(model: ffdem.Model) -> np.ndarray:
    """Each block's number in the first model of the sequence."""
    n = model.system.n_blocks
    return np.asarray(model.system.cell_data.get("original_block_id", np.arange(n)))


def _stage(model: ffdem.Model, original: tuple[int, ...]) -> ffdem.Model:
    """``model.excavate`` of the blocks given by their numbers in the first model."""
    return model.excavate(np.flatnonzero(np.isin(_ids(model), original)))


def _solve_stage(name: str, stage: ffdem.Model, earlier: Any, steps: int,
                 min_step: float) -> tuple[dict[str, Any], Any]:  # fmt: skip
    """Solve one stage from ``earlier``: what it did, and its (last converged) Result."""
    rec: dict[str, Any] = {"stage": name, "blocks": stage.system.n_blocks}
    try:
        r = ffdem.solve(stage, initial=earlier, steps=steps, min_step=min_step)
        rec.update(stands=True, load_factor=r.load_factor)
    except ffdem.ConvergenceError as err:
        r = err.result
        moving = r.info.get("mechanism_blocks")  # of the certified mechanism
        named = [] if moving is None else sorted(int(b) for b in _ids(stage)[moving])
        bracket = [float(x) for x in (err.bracket or ())]
        rec.update(stands=False, certified=bool(err.collapse), load_factor=r.load_factor,
                   bracket=bracket, collapse_blocks=named)  # fmt: skip
    rec["max_displacement"] = float(np.abs(r.displacement).max())
    if "bolts" in r.info:
        b = r.info["bolts"]
        rec["bolt_forces"] = [float(x) for x in b["axial_force"]]
        rec["bolt_max"] = float(np.abs(b["axial_force"]).max())
        rec["bolt_at_capacity"] = int(np.sum(b["state"] != 0))
    return rec, r


def sequence(bolts: bool, steps: int, min_step: float) -> dict[str, Any]:
    """The in-situ state, the heading (bolted or not), then the bench if the heading stands."""
    t0 = time.perf_counter()
    m = rock()
    r0 = ffdem.solve(m, steps=1)  # the in-situ state: balanced, nothing moves
    heading = _stage(m, HEADING)
    if bolts:
        add_bolts(heading)  # installed on the heading: they measure from its start
    rec, r1 = _solve_stage("heading", heading, r0, steps, min_step)
    stages, models, results = [rec], [heading], [r1]
    if rec["stands"]:
        bench = _stage(heading, BENCH)
        rec2, r2 = _solve_stage("bench", bench, r1, steps, min_step)
        stages.append(rec2)
        models.append(bench)
        results.append(r2)
    return {
        "bolts": bolts,
        "insitu_max_displacement": float(np.abs(r0.displacement).max()),
        "stages": stages,
        "time": time.perf_counter() - t0,
        "_models": models,
        "_results": results,
    }


def statics() -> dict[str, Any]:
    """The lower-bound program on the excavated section, gravity scaled by λ, no in-situ."""
    m = rock(insitu=False)
    bench = _stage(_stage(m, HEADING), BENCH)
    plain = ffdem.limit_analysis(bench)
    add_bolts(bench)
    bolted = ffdem.limit_analysis(bench)
    b = bolted.info["bolts"]
    return {
        "unbolted_load_factor": float(plain.load_factor),
        "bolted_load_factor": float(bolted.load_factor),
        "bolted_at_capacity": int(np.sum(b["at_capacity"])),
        "bolt_capacity": CAPACITY,
    }


def crown_safety(quick: bool) -> tuple[dict[str, Any], Any, ffdem.Model]:
    """Check 4: the unsupported crown's factor of safety by both routes and in closed form:
    the metrics, the last SafetyResult (for the figure) and the heading stage's model."""
    heading = _stage(rock(), HEADING)
    closed = float(np.tan(np.radians(PHI)) / np.tan(np.radians(30.0)))
    t0 = time.perf_counter()
    both = ffdem.factor_of_safety(heading, method="both")  # the LP search, then its check
    out: dict[str, Any] = {
        "closed_form": closed,
        "limit_factor": float(both.info["limit_factor"]),
        "limit_bracket": [float(x) for x in both.info["limit_bracket"]],
        "certified": bool(both.certified),
        "both_agree": bool(both.info["agree"]),
        "both_time": time.perf_counter() - t0,
        "dilation": "auto",
    }
    if not quick:  # the incremental route's own search (about a dozen Newton trials)
        t0 = time.perf_counter()
        inc = ffdem.factor_of_safety(heading, method="incremental", start=0.5)
        out.update(incremental_factor=float(inc.factor), incremental_certified=bool(inc.certified),
                   incremental_bracket=[float(x) for x in inc.bracket],
                   incremental_trials=len(inc.trials),
                   incremental_time=time.perf_counter() - t0)  # fmt: skip
        out["relative_difference"] = abs(out["incremental_factor"] / out["limit_factor"] - 1.0)
        return out, inc, heading
    return out, both, heading


def safety_figure(result: Any, model: ffdem.Model, out: Path) -> str:
    """The crown's factor-of-safety trials and the LP mechanism (``ffdem.plot.safety``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ffdem import plot

    axes = plot.safety(result, model)
    fig = axes[0].figure
    name = "crown_safety.png"
    fig.savefig(out / name, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return name


def figure(runs: dict[str, dict[str, Any]], out: Path) -> str:
    """Two panels: the unbolted heading at its last converged state, its collapse blocks
    shaded; the bolted section after the bench, the bolts coloured by their force."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    from ffdem import plot

    fig, axes = plt.subplots(1, 2, figsize=(13, 6))
    for ax, key in zip(axes, ("unbolted", "bolted"), strict=True):
        run = runs[key]
        model, result = run["_models"][-1], run["_results"][-1]
        plot.section(model, result, (0.0, 0.5 * THICK, 0.0), (0.0, 1.0, 0.0), ax=ax)
        s = model.system
        last = run["stages"][-1]
        ids = np.asarray(s.cell_data["original_block_id"])
        shade = np.isin(ids, last.get("collapse_blocks", []))
        bnd = s.boundary
        for f in np.flatnonzero(bnd.normals[:, 1] < -0.99):
            if shade[bnd.blocks[f]]:
                v = bnd.vertex_coords[bnd.vertex_offsets[f] : bnd.vertex_offsets[f + 1]]
                ax.fill(v[:, 0], v[:, 2], color="tab:red", alpha=0.35, lw=0)
        if model.bolts:
            seg = [[(b.start[0], b.start[2]), (b.end[0], b.end[2])] for b in model.bolts]
            ax.add_collection(LineCollection(seg, colors="k", linewidths=2.0))
            sp = result.info["bolts"]
            for p, n in zip(sp["points_a"], sp["axial_force"], strict=True):
                ax.annotate(f"{n / 1e3:.0f} kN", (p[0], p[2]), fontsize=6, xytext=(3, 2),
                            textcoords="offset points")  # fmt: skip
        what = "collapse (certified)" if not last["stands"] else "stands"
        ax.set_title(f"{key}: {last['stage']} {what}", loc="left", fontsize=10)
        ax.set_xlim(3.0, 13.0)
        ax.set_ylim(1.0, 11.0)
    fig.tight_layout()
    name = "tunnel.png"
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def run_all(quick: bool) -> dict[str, Any]:
    """Every check (``quick``: coarser load steps and min_step)."""
    steps, min_step = (4, 2e-2) if quick else (4, 1e-4)
    runs = {
        "unbolted": sequence(False, steps, min_step),
        "bolted": sequence(True, steps, min_step),
    }
    metrics: dict[str, Any] = {"quick": quick, "wedge": list(WEDGE), "statics": statics()}
    metrics["crown_safety"], *metrics["_safety"] = crown_safety(quick)
    metrics.update(
        {k: {kk: vv for kk, vv in v.items() if not kk.startswith("_")} for k, v in runs.items()}
    )
    metrics["_runs"] = runs
    return metrics


def report(metrics: dict[str, Any]) -> str:
    """The Markdown report."""
    lines = ["# Tunnel in jointed rock: the crown wedge with and without bolts", ""]
    for key in ("unbolted", "bolted"):
        run = metrics[key]
        lines.append(f"## {key} ({run['time']:.1f} s)")
        for st in run["stages"]:
            if st["stands"]:
                extra = ""
                if "bolt_max" in st:
                    extra = (f"; bolt forces up to {st['bolt_max'] / 1e3:.1f} kN of "
                             f"{CAPACITY / 1e3:.0f} kN, {st['bolt_at_capacity']} springs at "
                             "capacity")  # fmt: skip
                lines.append(
                    f"- {st['stage']}: stands, max |u| {st['max_displacement']:.3g} m{extra}"
                )
            else:
                what = "certified collapse" if st["certified"] else "solver failure"
                lines.append(
                    f"- {st['stage']}: {what} at release λ in {st['bracket']}, blocks "
                    f"{st['collapse_blocks']}"
                )
        lines.append("")
    sta = metrics["statics"]
    lines += [
        "## Statics (lower-bound program, gravity × λ, no in-situ stress)",
        f"- unbolted: λ = {sta['unbolted_load_factor']:.4g}",
        f"- bolted: λ = {sta['bolted_load_factor']:.4g} ({sta['bolted_at_capacity']} bolt springs "
        "at capacity)",
        "",
    ]
    lines += _safety_lines(metrics["crown_safety"])
    if metrics.get("safety_figure"):
        lines += [f"![crown factor of safety]({metrics['safety_figure']})", ""]
    if "figure" in metrics:
        lines += [f"![tunnel]({metrics['figure']})", ""]
    return "\n".join(lines)


def _safety_lines(fs: dict[str, Any]) -> list[str]:
    """The report's section on the unsupported crown's factor of safety."""
    lo, hi = fs["limit_bracket"]
    agree = (
        "stand and collapse: the routes agree within 0.5 %"
        if fs["both_agree"]
        else "do not bracket F_LP"
    )
    lines = [
        "## Factor of safety of the unsupported crown (heading stage, in-situ start)",
        f"- closed form, wedge clamped without limit: tan φ / tan α = {fs['closed_form']:.5f}",
        f"- limit route: F = {fs['limit_factor']:.5f}, bracket [{lo:.5f}, {hi:.5f}] "
        f"(error against the closed form {fs['limit_factor'] / fs['closed_form'] - 1:+.2e})",
        f"- `method='both'`: the incremental trials at F_LP (1 ∓ 0.005) {agree} "
        f"({fs['both_time']:.1f} s)",
    ]
    if "incremental_factor" in fs:
        lo, hi = fs["incremental_bracket"]
        lines.append(
            f"- incremental route: F = {fs['incremental_factor']:.5f}, bracket [{lo:.5f}, "
            f"{hi:.5f}], {fs['incremental_trials']} trials, {fs['incremental_time']:.1f} s; "
            f"{100 * fs['relative_difference']:.2f} % from the limit route"
        )
    lines += [
        "- trials at F < 1 keep the joints associative (tan ψ scaled with tan φ, "
        '`dilation="auto"`); with 3DEC\'s cap ψ_F = min(ψ, φ_F) they are non-associative '
        "and the routes part (`python -m experiments.tunnel_safety`)",
        "",
    ]
    return lines


def main(argv: list[str] | None = None) -> int:
    """Run the checks, write ``report.md``, ``metrics.json`` and the figure to ``--out``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("validation/report/tunnel"))
    ap.add_argument("--quick", action="store_true", help="the coarse set the tests run")
    args = ap.parse_args(argv)
    metrics = run_all(args.quick)
    args.out.mkdir(parents=True, exist_ok=True)
    runs, (fos, heading) = metrics.pop("_runs"), metrics.pop("_safety")
    try:
        metrics["figure"] = figure(runs, args.out)
        metrics["safety_figure"] = safety_figure(fos, heading, args.out)
    except ImportError:  # matplotlib is optional
        metrics["figure"] = metrics["safety_figure"] = None
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=2, default=float))
    text = report(metrics)
    (args.out / "report.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
