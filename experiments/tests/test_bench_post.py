"""The post-processing experiment (experiments/bench_post.py) runs at a coarse size.

Moved from tests/assembly/test_post_kernels.py, which checks every post-processing kernel
against its numpy reference itself.
"""

from __future__ import annotations


def test_bench_post_runs_at_coarse_size(tmp_path) -> None:
    """The post-processing benchmark runs end to end, and its old and new paths agree."""
    import json

    from experiments import bench_post

    assert (
        bench_post.main(["--n", "9", "--rounds", "1", "--repeat", "1", "--out", str(tmp_path)]) == 0
    )
    (row,) = json.loads((tmp_path / "bench_post.json").read_text())
    assert row["n_blocks"] == 729
    assert row["max_rel_diff"] <= 1e-13
    assert row["old_s"] > 0 and row["new_s"] > 0
