"""The SLP experiment (experiments/bench_slp.py) runs and its two compilations agree.

Moved from tests/solvers/test_slp.py, which keeps the tests of ffdem.solvers._slp itself.
"""

from __future__ import annotations


def test_bench_slp_runs_and_checks_the_bits(tmp_path) -> None:
    """The SLP benchmark runs at 10³ blocks and its two copies give the same bits."""
    from experiments import bench_slp

    out = tmp_path / "slp.json"
    result = bench_slp.main(["--blocks", "1e3", "--repeat", "2", "--json", str(out)])
    assert out.exists() and result["kernels"]
    for name, r in result["kernels"].items():
        assert r["same_bits"], name
        assert r["slp"] > 0 and r["plain"] > 0
