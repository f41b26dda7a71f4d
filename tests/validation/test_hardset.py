"""The hard set: its scenes, their LP references, and a few incremental solves.

The whole set takes minutes and several of its cases fail today (that is what
it is for: ``python -m ffdem.validation.hardset``); here every builder is
checked at full size, every LP against what its docstring says (unbounded,
``1 / fraction``, the closed form), the pass/fail rules against brackets made
to miss, and the quick cases (small columns that Newton solves) end to end.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from ffdem.validation import hardset as hs
from ffdem.validation import hardset_scenes as hsc
from ffdem.validation.scenes import limit

CASES = hs.cases()


def test_at_least_twelve_cases_and_names_unique() -> None:
    """The issue asks for at least 12 new scenes; rows are keyed by name."""
    assert len(CASES) >= 12
    assert len({c.name for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_builder_makes_a_valid_scene(case: hs.Case) -> None:
    """Every scene has supports, loads on free blocks, a dead model exactly when staged,
    a monitored DOF inside the model, and deformable blocks exactly in the deformable
    variants (the supports stay rigid)."""
    fam = case.family()
    sc, scale = hs._scene_and_scale(case, fam)
    n = fam.system.n_blocks
    assert sc.live.fixed[:, :6].all(axis=1).sum() == len(fam.fixed) > 0
    assert np.abs(sc.live.loads).sum() > 0
    assert (sc.dead is None) == (case.mode == "zero")
    assert 0 <= sc.monitor[0] < n and 0 <= sc.monitor[1] < 6
    assert not sc.live.fixed[sc.monitor[0]].any()
    assert np.isfinite(scale) and scale > 0
    free = ~np.isin(np.arange(n), fam.fixed)
    assert np.array_equal(sc.live.deformable, free & fam.deformable)


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_lp_is_finite_or_unbounded_as_documented(case: hs.Case) -> None:
    """From zero with c = 0 the loads are proportional, so a stable scene's LP is
    unbounded; staged at a fraction f of k_c it is k_A / (f k_c), k_A the associative
    LP's collapse factor (1 / f where k_c is k_A; more for the ψ = 0 slope's stable
    rows, whose k_c is the non-associative LP's); a push-over's LP is k_c,
    equal to the closed form where the docstring gives one (Coulomb sliding,
    toppling on the incline); the thin arch carries none of its weight."""
    fam = case.family()
    sc, _ = hs._scene_and_scale(case, fam)
    lp = limit(sc)
    if case.expected == "stable" and case.mode == "zero":
        assert lp["unbounded"], lp
    elif case.mode == "staged":
        k_a, k_c = hs.unit_lp(fam)["load_factor"], hs.collapse_factor(fam)["k_c"]
        assert lp["load_factor"] == pytest.approx(k_a / (case.fraction * k_c), rel=1e-6)
    elif case.mode == "zero":  # collapses under its weight
        if fam.psi_zero:  # the ψ = 0 lintel: the associative LP carries any multiple
            assert lp["unbounded"]
            # ... and with no finite load level the frozen-bound iteration is not run:
            # its answer is the associative one, flagged (frozen at zero normal forces
            # it used to call the weight infeasible, for any scene without dead loads).
            na = limit(sc, flow="non-associative")
            assert na["unbounded"] and na["flow_converged"] is False
        else:
            assert abs(lp["load_factor"]) < 1e-6, lp
    else:
        assert np.isfinite(lp["load_factor"]) and lp["load_factor"] > 0, lp
        if np.isfinite(fam.closed_form):
            assert lp["load_factor"] == pytest.approx(fam.closed_form, rel=1e-6)


def test_measured_references_are_the_psi_zero_pushovers_only() -> None:
    """The dynamic-relaxation brackets replace the LP bracket of the ψ = 0 slope and
    window-wall push-overs only; each lies below the associative LP (a proven upper
    bound for every ψ ≤ φ), and the other families keep their LP or closed form."""
    by_name = {c.name: c for c in CASES}
    for name in ("jointed slope, push-over, ψ = 0", "window wall, push-over, ψ = 0"):
        case = by_name[name]
        fam = case.family()
        ref = hs._reference(case, fam)
        assert ref["kind"] == hs.MEASURED and ref["value"] < ref["hi"]
        assert ref["hi"] < hs.unit_lp(fam)["load_factor"]
    for fam in (hsc.jointed_slope(), hsc.window_wall(), hsc.wall_4_10(0.0),
                hsc.window_wall(0.0, window=(0.6, 1.0)), hsc.sliding_column(0.0)):  # fmt: skip
        assert fam.measured is None


def test_closed_forms_of_the_columns() -> None:
    """Coulomb sliding cos β tan φ − sin β for the wide column (it slides before it
    topples) and (b/H) cos β − sin β for the slender one (it topples first)."""
    b = np.radians(hsc.BETA)
    assert hsc.sliding_column().closed_form == pytest.approx(
        np.cos(b) * np.tan(np.radians(30.0)) - np.sin(b), rel=1e-12
    )
    assert hsc.slender_column().closed_form == pytest.approx(
        0.25 * np.cos(b) - np.sin(b), rel=1e-12
    )


def test_arch_minimum_thickness_brackets_standing() -> None:
    """The bisected t_min: the LP arch stands 1 % above it and not 1 % below."""
    t = hsc.arch_min_thickness(24)
    assert hsc._arch_stands(24, 1.01 * t) and not hsc._arch_stands(24, 0.99 * t)


def _row(expect: str, psi_zero: bool, bracket, collapse=True, status="ConvergenceError"):
    fam = hsc.wall_4_10(0.0) if psi_zero else hsc.window_wall()
    case = hs.Case("x", lambda: fam, "pushover" if expect == "collapse" else "zero")
    inc = {"status": status, "collapse": collapse}
    if bracket is not None:
        inc["bracket"] = list(bracket)
    ref = {"kind": "LP", "value": 0.5}
    return hs._verdict(case, fam, ref, {"load_factor": 0.5}, {"load_factor": 0.4}, inc)


def _measured_row(bracket, collapse=True):
    fam = hsc.window_wall(0.0)  # measured by dynamic relaxation: (0.634, 0.636)
    case = hs.Case("x", lambda: fam, "pushover")
    ref = hs._reference(case, fam)
    inc = {"status": "ConvergenceError", "collapse": collapse, "bracket": list(bracket)}
    return hs._verdict(case, fam, ref, {"load_factor": 0.689}, {"load_factor": 0.602}, inc)


def test_verdict_rules_can_fail() -> None:
    """ψ = φ: the bracket must hold the LP within 1e-3; ψ = 0: it must lie inside
    [non-associative, associative] within 1e-3, or overlap the bracket measured by
    dynamic relaxation within 1e-3 where there is one; an uncertified stop never passes."""
    assert _row("collapse", False, (0.4999, 0.5001))["ok"]
    assert _row("collapse", False, (0.50049, 0.6))["ok"]  # within 1e-3 above
    assert not _row("collapse", False, (0.501, 0.6))["bracket_ok"]
    assert not _row("collapse", False, (0.3, 0.499))["bracket_ok"]
    assert not _row("collapse", False, (0.4999, 0.5001), collapse=False)["ok"]
    assert not _row("collapse", False, None)["ok"]
    assert _row("collapse", True, (0.45, 0.46))["ok"]
    assert not _row("collapse", True, (0.39, 0.46))["bracket_ok"]
    assert not _row("collapse", True, (0.45, 0.51))["bracket_ok"]
    # ψ = 0 with a measured bracket [0.634, 0.636]: Newton's bracket must overlap it.
    assert _measured_row((0.6357, 0.66))["ok"]
    assert _measured_row((0.62, 0.6341))["ok"]
    assert not _measured_row((0.6375, 0.66))["bracket_ok"]  # starts above a runaway
    assert not _measured_row((0.60, 0.633))["bracket_ok"]  # ends below a load that stood
    assert not _measured_row((0.6357, 0.66), collapse=False)["ok"]
    assert _row("stable", False, None, None, "reached λ = 1")["ok"]
    assert not _row("stable", False, None, None, "ConvergenceError")["ok"]


def test_time_limit_interrupts() -> None:
    """A case past its limit is stopped (recorded as timed out, not left running)."""
    t0 = time.perf_counter()
    with pytest.raises(hs.CaseTimeout), hs._time_limit(0.05):
        while time.perf_counter() - t0 < 5.0:
            pass
    assert time.perf_counter() - t0 < 1.0


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("hardset")
    assert hs.main(["--out", str(out), "--quick"]) == 0
    return out, json.loads((out / "metrics.json").read_text())


def test_quick_cases_agree_with_the_lp(quick) -> None:
    """The three quick cases pass: the slender column's toppling and the 3-slab column's
    ψ = 0 sliding are certified collapses whose brackets hold the closed form to 1e-3
    (the LP equals it), and the 3-slab column carries its weight from zero."""
    _, metrics = quick
    rows = {r["case"]: r for r in metrics["rows"]}
    assert len(rows) == 3
    for r in rows.values():
        assert r["ok"], (r["case"], r["incremental"]["message"])
    for name in ("slender column, toppling push-over", "3-slab column, sliding push-over, ψ = 0"):
        r = rows[name]
        lo, hi = r["incremental"]["bracket"]
        k = r["reference"]["value"]
        assert r["certified"] is True
        assert lo <= k * (1 + 1e-3) and hi >= k * (1 - 1e-3) and hi - lo < 1e-3 * k, (lo, hi)
        assert r["lp_associative"]["load_factor"] == pytest.approx(k, rel=1e-6)
        assert r["lp_non_associative"]["load_factor"] == pytest.approx(k, rel=1e-6)


def test_quick_report_has_every_row_and_the_run_figures(quick) -> None:
    """Per row the report gives steps, iterations, wall time and failed-step time;
    the failed-step time lies within the solve time, which lies within the wall time."""
    out, metrics = quick
    text = (out / "report.md").read_text()
    for r in metrics["rows"]:
        inc = r["incremental"]
        assert r["case"] in text
        assert inc["steps"] >= 1 and inc["iterations"] >= 1
        assert 0.0 <= inc["failed_step_time"] <= inc["solve_time"] <= inc["time"]
        if r["expect"] == "collapse":
            # A search that Newton ends fails its steps past the collapse; one that the
            # limit analysis's bound ends may have no failed step at all.
            assert inc["failed_step_time"] > 0.0 or inc["certificate"] == "limit analysis"


def test_only_runs_the_named_cases() -> None:
    """``--only`` (run_set's ``only``) keeps the cases whose name contains the text, so
    one row's collapse search can be rerun with its step log (``--log``)."""
    name = hs.cases(True)[0].name
    out = hs.run_set(True, None, only=name)
    assert [r["case"] for r in out["rows"]] == [name]
    assert hs.run_set(True, None, only="no such case")["rows"] == []
