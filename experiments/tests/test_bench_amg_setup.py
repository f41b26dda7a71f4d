"""The AMG set-up experiments (experiments/bench_amg_setup.py, bench_amg_levels.py) run.

Moved from tests/solvers/test_amg_setup.py, which keeps the library's checks (the fused
Galerkin pass on every level of real hierarchies among them).
"""

from __future__ import annotations

import pytest

from ffdem.solvers import amg_setup

numba_or_skip = pytest.mark.skipif(
    not amg_setup.use_numba_default(None), reason="numba is not installed"
)


def test_bench_amg_setup_case_runs() -> None:
    """The benchmark's child measurement runs and reports what it measured."""
    from experiments import bench_amg_setup as bench

    recs = {p: bench.run_case("seed", 1000, p, repeat=1) for p in ("pyamg", "fast32")}
    for rec in recs.values():
        assert rec["residual"] <= rec["tol"] and rec["setup_s"] > 0 and rec["peak_rss_per_dof"] > 0
    assert recs["fast32"]["iterations"] <= recs["pyamg"]["iterations"] + 1
    assert recs["fast32"]["hierarchy_bytes"] < recs["pyamg"]["hierarchy_bytes"]
    table = bench.markdown([])
    assert table.startswith("| scene |")


@numba_or_skip
def test_bench_amg_levels_reports_every_level() -> None:
    """The per-level profile runs, and its two Galerkin paths agree to round-off.

    Why: the profile is how issue 17's superlinear set-up was traced (docs/
    performance.md); the fused Galerkin pass it times must equal scipy's
    ``R (A P)`` on every level of a real hierarchy, not only on random blocks.
    """
    from experiments import bench_amg_levels

    rows = bench_amg_levels.profile("column", 2000)
    assert len(rows) >= 2 and rows[0]["iterations"] > 0
    for r in rows[:-1]:
        assert r["galerkin_rel_diff"] <= 1e-14
        assert r["galerkin_s"] > 0 and r["rho_s"] > 0 and r["restrict_from_P_ms"] > 0
    assert bench_amg_levels.markdown(rows).startswith("| level |")
