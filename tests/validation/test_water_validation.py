"""The joint-water validation runs at its coarse size and reports computed numbers.

Why: the report's closed-form comparisons (docs/water.md quotes the command) must
come from a run, and each must meet the issue's accuracy: buoyancy to 1e-10, the
collapse load factors of the lower-bound program, Newton and dynamic relaxation to
1e-3, the staged filling of a reservoir and the Hoek–Bray factor of safety.
"""

from __future__ import annotations

import json

import pytest

from ffdem.validation import water


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("water")
    assert water.main(["--quick", "--out", str(out)]) == 0
    return out, json.loads((out / "metrics.json").read_text())


def test_files_are_written(report) -> None:
    """report.md has every case of metrics.json."""
    out, metrics = report
    text = (out / "report.md").read_text()
    assert all(r["case"] in text for r in metrics["rows"])


def test_buoyancy_is_exact(report) -> None:
    """Every submerged body: force and moment against γ_w V_wet to 1e-10."""
    _, metrics = report
    assert max(metrics["buoyancy"].values()) < 1e-10


def test_closed_forms(report) -> None:
    """LP to 1e-6, Newton to 1e-3 with N' = N − U to 1e-9, explicit brackets λ at ±1e-3."""
    _, metrics = report
    assert len(metrics["rows"]) == 3
    for r in metrics["rows"]:
        assert abs(r["limit"]["error"]) < 1e-6, r["case"]
        assert r["newton"]["collapse"] and abs(r["newton"]["error"]) < water.TOL, r["case"]
        assert abs(r["newton"]["normal_error"]) < 1e-9, r["case"]
        ex = r.get("explicit")
        if ex is not None:
            assert ex["below_converged"] and not ex["above_converged"], r["case"]
            assert abs(ex["normal_error"]) < 1e-6, r["case"]
    assert "explicit" in metrics["rows"][0]


def test_staged_filling_and_factor_of_safety(report) -> None:
    """The reservoir ramp collapses at its closed form (1e-3); at the Hoek–Bray F the
    reduced strengths leave no margin (1e-8 of the weight)."""
    _, metrics = report
    assert abs(metrics["filling"]["error"]) < water.TOL
    assert abs(metrics["hoek_bray_factor"]["margin"]) < 1e-8
