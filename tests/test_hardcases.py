"""The hard-case suite runs at a coarse size and writes its report from computed numbers.

The limit-analysis references are checked against the closed forms; the
incremental λ is asserted only where today's Newton solve is known to be right
(marked below): the other rows are reported as they come, which is the point
of the suite.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from ffdem.validation import hardcases


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("hardcases")
    assert hardcases.main(["--out", str(out), "--seed-n", "3", "--steps", "5"]) == 0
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


def test_incremental_where_it_is_right(report) -> None:
    """Rows where today's solver is right (sliding and the wedge: each point fails at
    once, no hinge). The others (toppling, arches) are reported, not asserted."""
    _, metrics = report
    by = rows(metrics)
    for name in (
        "sliding block, ψ = φ = 20°",
        "sliding block, ψ = 0",
        "wedge on two planes, ψ = φ",
        "wedge on two planes, ψ = 0",
    ):
        assert abs(by[name]["incremental_error"]) < 0.01, name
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
