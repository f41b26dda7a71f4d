"""The memory profiler experiment (experiments/bench_memory.py) sees every stage.

Moved from tests/assembly/test_memory.py and tests/assembly/test_lean_build.py, which keep the
memory checks of the library itself.
"""

from __future__ import annotations


def test_bench_memory_stages() -> None:
    """The stage profiler sees every stage of an AMG solve, no stage above the process
    peak, and puts the wrapped functions back afterwards."""
    from experiments import bench_memory
    from ffdem.analyses import linear as static

    before = static.finish
    rec = bench_memory.measure("column", 300)
    assert static.finish is before
    names = [s["stage"] for s in rec["stages"]]
    for stage in ("scene build", "assembly", "K_ff", "AMG set-up", "CG", "post-processing"):
        assert stage in names
    assert all(s["peak_rss"] <= rec["peak_rss"] for s in rec["stages"])
    assert rec["iterations"] > 0 and rec["residual"] <= 1e-8
    assert "process peak" in bench_memory.table(rec)


def test_bench_memory_scene_only(capsys) -> None:
    """``bench_memory --scene-only`` builds the scene and reports its two stages, no solve."""
    from experiments import bench_memory

    assert bench_memory.main(["--scene", "seed", "--blocks", "1e3", "--scene-only"]) == 0
    out = capsys.readouterr().out
    assert "| scene build |" in out and "| model built |" in out
    assert "AMG set-up" not in out
    rec = bench_memory.measure_scene("seed", 1000)
    assert rec["blocks"] == 11**3
    assert all(0 < s["peak_rss"] <= rec["peak_rss"] for s in rec["stages"])
