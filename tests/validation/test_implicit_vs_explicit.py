"""The implicit-against-explicit comparison runs end to end at tiny sizes."""

from __future__ import annotations

import json

import pytest

from ffdem.validation import implicit_vs_explicit as ive


@pytest.mark.slow  # several seconds: explicit runs to 1e-7 on two scenes
def test_time_to_error_at_tiny_sizes(tmp_path, capsys) -> None:
    argv = ["--n", "7", "--length", "6", "--every", "20", "--no-amg", "--out", str(tmp_path)]
    assert ive.main(argv) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert [r["blocks"] for r in results] == [343, 24]
    for res in results:
        for key in ("explicit", "explicit_scaled"):
            run = res[key]
            # The sampled error falls to the last level (the run stops there, uncapped).
            assert not run["capped"] and run["error"][-1] <= min(ive.LEVELS) / 10
            assert run["error"][0] == 1.0  # the first sample is the unloaded start
        for row in res["levels"].values():
            assert row["explicit"] is not None and row["explicit"] >= 0
    assert (tmp_path / "time_to_error.png").stat().st_size > 0
    assert "best explicit / direct" in capsys.readouterr().out
