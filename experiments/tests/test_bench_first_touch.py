"""The first-touch benchmark runs at a small size and reports every phase.

Why: its rates are what docs/performance.md uses to explain the system time
of the large solves on a virtual machine, so the command must keep working.
"""

import json
import math

from experiments import bench_first_touch


def test_first_touch_small(tmp_path, capsys):
    out = tmp_path / "ft.json"
    args = ["--gib", "0.0625", "--chunk-mib", "16", "--pause", "0", "--repeat", "1"]
    result = bench_first_touch.main([*args, "--json", str(out)])
    assert json.loads(out.read_text())["gib"] == result["gib"] == 0.0625
    for phase in bench_first_touch.PHASES:
        for key in ("wall_s_per_gib", "system_s_per_gib"):
            value = result["median"][phase][key]
            assert math.isfinite(value) and value >= 0.0
        assert result["median"][phase]["wall_s_per_gib"] > 0.0
    assert "recycled at once" in capsys.readouterr().out
