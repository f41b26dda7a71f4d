"""The V-cycle experiment (experiments/bench_vcycle.py) runs at a coarse size.

Moved from tests/solvers/test_vcycle.py, which checks that ffdem's cycle gives pyamg's
bits itself.
"""

from __future__ import annotations


def test_bench_vcycle_runs_and_checks_the_bits(tmp_path) -> None:
    """The benchmark behind docs/performance.md's V-cycle figures runs at coarse size."""
    import json

    from experiments import bench_vcycle

    out = tmp_path / "v.json"
    assert bench_vcycle.main(["--blocks", "1e3", "--repeat", "2", "--json", str(out)]) == 0
    rec = json.loads(out.read_text())
    assert rec["same_bits"] and rec["cg_numba_iterations"] == rec["cg_plain_iterations"]
    assert rec["vcycle_numba_s"] > 0 and rec["levels"] >= 2
