"""The joint-set benchmark runs end to end at a tiny size."""

from __future__ import annotations

import json

from experiments import bench_cut


def test_bench_cut_small(tmp_path):
    """A ~150-block run: the spacing rule lands near the target count (the boundary
    fragments add blocks), every contact gets a joint set, the JSON is written."""
    (rec,) = bench_cut.main(["--blocks", "150", "--out", str(tmp_path)])
    assert 150 <= rec["blocks"] <= 4 * 150
    assert rec["untagged_contacts"] == 0 and rec["contacts"] > rec["blocks"]
    assert json.loads((tmp_path / "bench_cut.json").read_text())[0]["blocks"] == rec["blocks"]
