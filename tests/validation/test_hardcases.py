"""The hard-case suite runs at a coarse size and writes its report from computed numbers.

The limit-analysis references are checked against the closed forms, and the
incremental λ of every row against its reference, to the accuracy measured
with the hinge-capable contact rules and the robust Newton solve
(docs/nonlinear.md). What is still wrong is asserted as a strict xfail, so
that a fix shows up; none is left (the slope and the thin arch now pass).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from ffdem.validation import hardcases


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("hardcases")
    assert (
        hardcases.main(
            ["--out", str(out), "--seed-n", "3", "--steps", "5", "--wall", "10", "2"]
            + ["--hardset", "quick"]  # its three small cases: the section's wiring
        )
        == 0
    )
    return out, json.loads((out / "metrics.json").read_text())


def rows(metrics):
    return {r["case"]: r for r in metrics["rows"]}


def test_files_are_written(report) -> None:
    out, metrics = report
    assert (out / "pushover.png").stat().st_size > 0
    text = (out / "report.md").read_text()
    for r in metrics["rows"]:
        assert r["case"] in text  # every row of the metrics is in the report
    assert f"{metrics['arch_bracket']['tr_min_lp']:.5f}" in text
    assert "## Hard set" in text  # the hard set's section (tests/validation/test_hardset.py)
    for r in metrics["hardset"]["rows"]:
        assert r["case"] in text


def test_limit_analysis_matches_closed_forms(report) -> None:
    """LP λ of every closed-form row to 1e-6 (the ψ = 0 wedge iteration is approximate)."""
    _, metrics = report
    for r in metrics["rows"]:
        if not r["reference_kind"].startswith("closed form"):
            continue
        tol = 1e-4 if r["limit_analysis"].get("approximate") and "wedge" in r["case"] else 1e-6
        assert abs(r["la_error"]) < tol, r["case"]


def test_arch_bracket(report) -> None:
    """Just above the minimum thickness the LP arch stands; just below it does not, and the
    bisected minimum lies in the bracket."""
    _, metrics = report
    b = metrics["arch_bracket"]
    assert b["above"]["la_stands"] and not b["below"]["la_stands"]
    assert b["below"]["tr"] < b["tr_min_lp"] < b["above"]["tr"]


#: Rows and the measured accuracy of their incremental λ (relative; measured at the
#: report size, 10 steps, and at the coarse size here, 5 steps: toppling −0.003 %,
#: arches ≤ 0.013 %, stack-bond wall −0.007 %, running-bond wall −0.33 % / −0.65 %).
ACCURACY = {
    "toppling block, b/h = 1/3": 1e-3,
    "stack of three cubes": 1e-3,
    "sliding block, ψ = φ = 20°": 1e-3,
    "sliding block, ψ = 0": 1e-3,
    "wedge on two planes, ψ = φ": 1e-3,
    "wedge on two planes, ψ = 0": 1e-3,
    "arch 16 voussoirs, t/R = 0.15, lateral g": 1e-3,
    "arch 16 voussoirs, t/R = 0.15, quarter-span load": 1e-3,
    "stack-bond dry wall 4 × 4, push-over": 1e-3,
    # Issue target: within 1 % of the limit analysis (non-conforming bed joints).
    "running-bond dry wall 10 × 2 (non-conforming), push-over": 1e-2,
}
SLOPE = "block on a 35° slope, zero-tension cross joints"


def test_incremental_matches_the_reference(report) -> None:
    """Every hinge, sliding and wedge row: the incremental λ (last converged) is within the
    measured accuracy of the reference, from below (a lower bound of collapse)."""
    _, metrics = report
    by = rows(metrics)
    for name, tol in ACCURACY.items():
        err = by[name]["incremental_error"]
        assert -tol < err <= 1e-9, (name, err)


def test_certified_collapses_bracket_the_reference(report) -> None:
    """Where the solver certifies a collapse (ConvergenceError.collapse, shown in the row's
    outcome), the reference lies in the reported bracket; associative rows are certified."""
    out, metrics = report
    text = (out / "report.md").read_text()
    by = rows(metrics)
    for name in ACCURACY:
        inc = by[name]["incremental"]
        assert f"{inc['status']} (collapse = {inc['collapse']})" in text  # the row shows it
        if inc["collapse"]:
            lo, hi = inc["bracket"]
            # 1e-5: the certificate's resolution (a step at the exact collapse λ may be the
            # one found unbounded; the wedge's upper end measured 1e-6 below its closed form).
            ref = by[name]["reference"]
            assert lo <= ref * (1 + 1e-5) and ref <= hi * (1 + 1e-5), (name, lo, hi, ref)
    for name in (
        "toppling block, b/h = 1/3",
        "sliding block, ψ = φ = 20°",
        "wedge on two planes, ψ = φ",
        "arch 16 voussoirs, t/R = 0.15, lateral g",
        # ψ = 0: certified as the collapse of the frozen-normal-bound problem (the normal
        # tractions on these mechanisms are fixed by equilibrium, docs/nonlinear.md).
        "sliding block, ψ = 0",
        "wedge on two planes, ψ = 0",
    ):
        assert by[name]["incremental"]["collapse"] is True, name


def test_slope_incremental_matches_lp(report) -> None:
    """Zero-tension cross joints with cohesion on the slope. Open points keep their
    residual cohesion on the tension cut-off (the convex Mohr–Coulomb set the LP uses),
    so the incremental λ matches the LP and the certified bracket holds it; with the
    earlier law (an open point carried nothing) λ was −2.9 % and the certificate, of a
    potential that was not convex there, missed the LP (docs/nonlinear.md, "Cohesion at
    the tension cut-off")."""
    _, metrics = report
    inc = rows(metrics)[SLOPE]["incremental"]
    ref = rows(metrics)[SLOPE]["reference"]
    assert -1e-3 < rows(metrics)[SLOPE]["incremental_error"] <= 1e-9
    assert inc["collapse"] is True
    lo, hi = inc["bracket"]
    assert lo <= ref * (1 + 1e-5) and ref <= hi * (1 + 1e-5), (lo, hi, ref)


def test_arch_just_above_minimum_thickness_stands_incrementally(report) -> None:
    """The LP arch (40 voussoirs) stands at t/R = 1.01 × 0.1075, and so must the
    incremental solve (it failed at its first step before the damped corrections of
    docs/nonlinear.md; more counts and thicknesses in tests/validation/test_arches.py)."""
    _, metrics = report
    assert metrics["arch_bracket"]["above"]["incremental_stands"]


def test_incremental_arch_below_minimum_does_not_stand(report) -> None:
    """Below the minimum thickness no solve may report the arch standing, and the failure
    is not called a certified collapse at a positive λ."""
    _, metrics = report
    below = metrics["arch_bracket"]["below"]
    assert not below["incremental_stands"]
    assert below["incremental"]["load_factor"] < 1e-3


def test_incremental_seed_cube(report) -> None:
    _, metrics = report
    seed = next(r for r in metrics["rows"] if r["case"].startswith("seed"))
    assert seed["incremental"]["load_factor"] == pytest.approx(1.0)
    assert seed["limit_analysis"]["load_factor"] > 1.0


def test_non_associative_not_above_associative(report) -> None:
    _, metrics = report
    by = rows(metrics)
    for a, n in (
        ("sliding block, ψ = φ = 20°", "sliding block, ψ = 0"),
        ("wedge on two planes, ψ = φ", "wedge on two planes, ψ = 0"),
    ):
        la_a, la_n = by[a]["limit_analysis"]["load_factor"], by[n]["limit_analysis"]["load_factor"]
        assert la_n <= la_a * (1 + 1e-9)
        assert np.isfinite(la_n)
        # Incrementally too: the non-associative λ reached lies below the associative
        # bracket's upper end (for the flat block both collapse at tan φ).
        inc_a, inc_n = by[a]["incremental"], by[n]["incremental"]
        assert inc_n["load_factor"] <= inc_a["bracket"][1] * (1 + 1e-9), (a, n)
