"""The distributed Newton benchmark (ffdem/benchmarks/bench_newton_distributed.py) runs.

Why: its rows are what docs/scaling.md quotes for the nonlinear solve; this
checks at a coarse size that the worker runs on 2 ranks, that the ranks own
every block once, and that the P = 2 / P = 1 line compares the largest rank.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ffdem.benchmarks import bench_newton_distributed as bnd


def test_bench_newton_distributed_runs_on_two_ranks(petsc: None, tmp_path: Path) -> None:
    """Two ranks own the 7³ blocks once between them, each reports Newton's counts and
    its peaks in order, and the loaded block's rank reports the settlement."""
    assert bnd.main(["--n", "7", "--ranks", "2", "--dir", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "bench_newton_distributed_7.json").read_text())
    assert sorted(r["rank"] for r in rows) == [0, 1]
    assert sum(r["owned"] for r in rows) == 7**3
    for r in rows:
        assert r["steps"] == bnd.STEPS and r["newton_iterations"] >= 1
        assert 0 < r["rss_floor_gb"] <= r["rss_elastic_gb"] <= r["rss_end_gb"]
    settle = [r["settlement"] for r in rows if np.isfinite(r["settlement"])]
    assert settle and all(s > 0 for s in settle)


def test_ratio_line_takes_the_largest_rank() -> None:
    """Peak ratio of the largest rank, raw and above the per-process floor."""
    base = {"n_blocks": 1000, "rss_floor_gb": 0.5, "settlement": 1e-3}
    rows = [
        {**base, "ranks": 1, "rss_end_gb": 2.0, "newton_wall": 10.0, "wall": 20.0},
        {**base, "ranks": 2, "rss_end_gb": 1.1, "newton_wall": 6.0, "wall": 12.0},
        {**base, "ranks": 2, "rss_end_gb": 1.3, "newton_wall": 7.0, "wall": 12.0},
    ]
    (line,) = bnd.ratios(rows)
    assert "peak RSS 0.65×" in line and "0.53× above" in line
    assert "Newton wall 0.70×" in line and "mpiexec wall 0.60×" in line


def test_ffdem_bench_names_the_distributed_newton_benchmark(petsc: None, tmp_path: Path) -> None:
    """``ffdem bench newton-distributed ...`` runs this benchmark with its own options."""
    from ffdem import cli

    assert cli.main(["bench", "newton-distributed", "--n", "5", "--ranks", "1",
                     "--dir", str(tmp_path)]) == 0  # fmt: skip
    rows = json.loads((tmp_path / "bench_newton_distributed_5.json").read_text())
    assert [r["ranks"] for r in rows] == [1] and rows[0]["owned"] == 125
