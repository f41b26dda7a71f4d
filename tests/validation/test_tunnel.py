"""The tunnel validation runs at its coarse size (ffdem/validation/tunnel.py).

Why: its claims are the issue's: without bolts the crown wedge of a tunnel in
rock cut by three joint sets falls out of the heading (a certified collapse,
the wedge's blocks named); with bolts both excavation stages stand, the
bolts below their capacity; and the lower-bound program agrees on the statics
(no equilibrium without the bolts, the bolted crown carries its gravity); the
unsupported crown's factor of safety by the LP is the wedge's closed form, and
the incremental route agrees with it.
"""

from __future__ import annotations

import json

import pytest

from ffdem.validation import tunnel


@pytest.fixture(scope="module")
def metrics(tmp_path_factory):
    out = tmp_path_factory.mktemp("tunnel")
    assert tunnel.main(["--quick", "--out", str(out)]) == 0
    data = json.loads((out / "metrics.json").read_text())
    data["_out"] = out
    return data


def test_unbolted_crown_wedge_falls_certified(metrics) -> None:
    """The heading stage without bolts: a certified collapse before the excavation's
    tractions are released, and its blocks are the crown wedge and its keystones."""
    st = metrics["unbolted"]["stages"]
    assert len(st) == 1 and not st[0]["stands"]
    assert st[0]["certified"]
    assert st[0]["bracket"][1] < 1.0
    assert set(st[0]["collapse_blocks"]) == set(tunnel.WEDGE)


def test_bolted_tunnel_stands_in_both_stages(metrics) -> None:
    """With three grouted bolts installed on the heading, heading and bench stand and no
    bolt spring reaches its capacity."""
    st = metrics["bolted"]["stages"]
    assert [s["stage"] for s in st] == ["heading", "bench"]
    assert all(s["stands"] for s in st)
    assert all(s["bolt_at_capacity"] == 0 for s in st)
    assert 0 < st[-1]["bolt_max"] < tunnel.CAPACITY


def test_statics_agree(metrics) -> None:
    """The lower-bound program: no equilibrium of the unbolted crown for any λ > 0; the
    bolted crown carries at least its gravity."""
    sta = metrics["statics"]
    assert sta["unbolted_load_factor"] < 1e-6
    assert sta["bolted_load_factor"] >= 1.0


def test_crown_factor_of_safety_routes_agree(metrics) -> None:
    """The unsupported crown's F: the LP search's bracket (tol 1e-3) holds the closed form
    tan φ / tan α of the clamped wedge (the program can clamp it without limit), and
    method="both": incremental trials from the in-situ start stand at F_LP (1 − 0.005)
    and collapse (certified) at F_LP (1 + 0.005), so the incremental F is within 0.5 %
    of the LP's."""
    fs = metrics["crown_safety"]
    assert fs["closed_form"] == pytest.approx(0.8076686, rel=1e-6)
    lo, hi = fs["limit_bracket"]
    assert lo <= fs["closed_form"] <= hi and hi - lo <= 1e-3 * hi
    assert abs(fs["limit_factor"] / fs["closed_form"] - 1.0) <= 1e-3
    assert fs["both_agree"] and fs["certified"]


def test_report_and_figure_are_written(metrics) -> None:
    """The report quotes the computed numbers and the figure exists."""
    out = metrics["_out"]
    text = (out / "report.md").read_text()
    assert "certified collapse" in text and "stands" in text
    assert "Factor of safety of the unsupported crown" in text
    assert (out / metrics["figure"]).stat().st_size > 10_000
