"""Thin arches of 8 to 40 voussoirs: self-weight near the minimum thickness, lateral collapse.

The references are computed here, not typed in: the minimum thickness ratio of
each arch is the LP bisection of :func:`ffdem.validation.hardcases.arch_min_thickness`
on the same blocks, and the lateral collapse load factor is the LP of that arch
(docs/limit_analysis.md). Issue target: every arch of 8 to 40 voussoirs a few
percent above its minimum thickness carries its self-weight incrementally and
then reaches the LP collapse load within 1 %; below the minimum it is never
reported standing (physics in :mod:`ffdem.validation.arches`).
"""

from __future__ import annotations

from functools import cache
from typing import Any

import pytest

from ffdem.validation import arches
from ffdem.validation.hardcases import arch_min_thickness, arch_scene, limit


@cache
def t_min(n: int) -> float:
    return arch_min_thickness(n)


@pytest.mark.parametrize("n", [8, 16, 24, 40])
@pytest.mark.parametrize("factor", [1.01, 1.03])
def test_arch_just_above_its_minimum_thickness_carries_its_weight(n: int, factor: float) -> None:
    """Before the damped-correction ladder, 16 voussoirs at t/R = 0.13 (1.21 × the minimum)
    already stalled at a force ratio of 6e-2; here the weight must be carried to λ = 1."""
    sc, _ = arch_scene(n, factor * t_min(n), "self")
    out = arches.self_weight(sc)
    assert out["stands"] and out["load_factor"] == 1.0, out


@pytest.mark.parametrize("n", [8, 16, 24, 40])
def test_arch_below_its_minimum_thickness_is_not_reported_standing(n: int) -> None:
    """No thrust line fits: the LP does not carry the weight (not unbounded: self-weight
    scales with λ, so an arch that carries it carries every multiple, the criterion of
    ``arch_min_thickness``), and the Newton solve stops at once with a certified collapse."""
    sc, _ = arch_scene(n, 0.98 * t_min(n), "self")
    assert not limit(sc)["unbounded"]  # the LP carries no multiple of the weight either
    out = arches.self_weight(sc)
    assert not out["stands"] and out["load_factor"] < 1e-3
    assert out["collapse"] is True  # measured: certified for every count


@pytest.mark.parametrize("n", [8, 16, 24, 40])
@pytest.mark.parametrize("factor", [1.02, 1.05])
def test_thin_arch_reaches_its_lateral_collapse(n: int, factor: float) -> None:
    """Self-weight, then λ g sideways: the certified collapse is within 1 % of the LP
    (issue target), from below, and the bracket holds the LP value. Measured −0.009 %
    for every row (python -m ffdem.validation.arches)."""
    sc, _ = arch_scene(n, factor * t_min(n), "lateral")
    la = limit(sc)["load_factor"]
    out = arches.lateral(sc, la)
    assert -1e-2 < out["error"] <= 1e-9, out
    assert out["collapse"] is True, out
    lo, hi = out["bracket"]
    assert lo <= la * (1 + 1e-5) and la <= hi * (1 + 1e-5), (lo, la, hi)


@pytest.mark.parametrize(
    ("needs", "kw"),
    [(None, {"backend": "superlu"}), ("sksparse", {"backend": "cholmod"}),
     (None, {"method": "amg"}), ("petsc4py", {"method": "petsc"}), (None, {"tol": 1e-6}),
     (None, {"tol": 1e-10})],
    ids=["superlu", "cholmod", "amg", "petsc", "tol1e-6", "tol1e-10"],
)  # fmt: skip
def test_thin_arch_does_not_depend_on_backend_or_tol(needs: str | None, kw: dict[str, Any]) -> None:
    """40 voussoirs at 1.02 × the minimum: the same standing self-weight and the same
    certified lateral collapse (1e-3 relative) with every linear backend and tolerance."""
    if needs is not None:
        pytest.importorskip(needs)
    n = 40
    sw, _ = arch_scene(n, 1.02 * t_min(n), "self")
    assert arches.self_weight(sw, **kw)["stands"]
    sc, _ = arch_scene(n, 1.02 * t_min(n), "lateral")
    la = limit(sc)["load_factor"]
    ref = arches.lateral(sc, la)
    out = arches.lateral(sc, la, **kw)
    assert abs(out["load_factor"] - ref["load_factor"]) < 1e-3 * ref["load_factor"]
    assert out["collapse"] is ref["collapse"] is True


def test_script_table() -> None:
    """The validation script at coarse size: its table has a row per thickness."""
    rows = arches.run((8,), (1.02,))
    text = arches.table(rows)
    assert "| 8 | " in text and "(1.02)" in text and "(0.98)" in text
    assert rows[0]["above"][0]["self"]["stands"] and not rows[0]["below"]["self"]["stands"]
