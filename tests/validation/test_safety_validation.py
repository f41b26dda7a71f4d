"""The factor-of-safety validation script (ffdem.validation.safety) at its coarse size.

The script compares ffdem.factor_of_safety with the closed forms of a block on an
incline and the Hoek–Bray wedge, and the LP route with the incremental one on a
jointed slope; its exit status says whether every target is met.
"""

from __future__ import annotations

import json

from ffdem.validation import safety


def test_quick_validation_meets_its_targets(tmp_path) -> None:
    """--quick runs every kind of case once and writes its JSON and text report."""
    assert safety.main(["--quick", "--out", str(tmp_path)]) == 0
    d = json.loads((tmp_path / "safety.json").read_text())
    assert all(d["targets"].values()) and d["quick"] is True
    assert d["worst_closed_form_error"] < safety.CLOSED_FORM_TOL
    assert d["slope"]["agree"] is True
    text = (tmp_path / "safety.txt").read_text()
    assert "Hoek–Bray wedge" in text and "jointed slope" in text
