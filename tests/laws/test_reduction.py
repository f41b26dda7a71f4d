"""Strength reduction of joint laws (ffdem.laws.reduction): the definition of 3DEC/UDEC/FLAC.

tan φ_F = tan φ / F, c_F = c / F, σ_t,F = σ_t / F, ψ_F = min(ψ, φ_F), residual
strengths alike, stiffnesses untouched (Dawson, Roth & Drescher 1999); below
F = 1 (a strengthening trial) the default rule scales tan ψ like tan φ, so that
associative joints stay associative.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import ffdem
from ffdem.laws.reduction import (
    PARTS,
    check_factor,
    check_parts,
    has_strength,
    reduce_law,
    reduced_groups,
)

LAW = ffdem.MohrCoulomb(
    kn=1e9,
    ks=4e8,
    friction_angle=35.0,
    cohesion=2e4,
    tensile_strength=1e4,
    dilation_angle=10.0,
    residual_cohesion=5e3,
    residual_tensile_strength=2e3,
)


def test_every_strength_is_divided_by_F() -> None:
    """The definition, term by term, and the stiffnesses are not strengths."""
    F = 1.7
    r = reduce_law(LAW, F)
    assert math.tan(math.radians(r.friction_angle)) == pytest.approx(
        math.tan(math.radians(35.0)) / F, rel=1e-13
    )
    assert r.cohesion == pytest.approx(2e4 / F, rel=1e-15)
    assert r.tensile_strength == pytest.approx(1e4 / F, rel=1e-15)
    assert r.residual_cohesion == pytest.approx(5e3 / F, rel=1e-15)
    assert r.residual_tensile_strength == pytest.approx(2e3 / F, rel=1e-15)
    assert (r.kn, r.ks) == (LAW.kn, LAW.ks)
    assert r.dilation_angle == 10.0  # ψ = 10° < φ_F = 22.4°: kept


def test_dilation_is_capped_at_the_reduced_friction() -> None:
    """ψ_F = min(ψ, φ_F): a strongly reduced joint may not dilate more than it rubs."""
    r = reduce_law(LAW, 5.0)  # φ_F = atan(tan 35° / 5) = 7.98° < ψ = 10°
    assert r.dilation_angle == r.friction_angle < 10.0
    strong = reduce_law(LAW, 0.5, dilation="cap")  # F < 1: φ_F = 54.5°, the cap keeps ψ = 10°
    assert strong.friction_angle > 35.0 and strong.dilation_angle == 10.0


def test_below_one_the_dilation_grows_with_the_friction() -> None:
    """dilation="auto" at F < 1: tan ψ_F = tan ψ / F. Reason: the cap alone would make an
    associative joint (ψ = φ) non-associative in a strengthening trial, where the LP
    route is no longer exact; scaled, ψ = φ stays ψ_F = φ_F, ψ = 0 stays 0, and the
    rule is continuous at F = 1 (the cap applies from there on)."""
    F = 0.5
    r = reduce_law(LAW, F)
    assert math.tan(math.radians(r.dilation_angle)) == pytest.approx(
        math.tan(math.radians(10.0)) / F, rel=1e-13
    )
    assert r.dilation_angle < r.friction_angle
    assoc = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=25.0, dilation_angle=25.0)
    for f in (0.3, 0.8, 1.0, 1.5):
        a = reduce_law(assoc, f)
        assert a.dilation_angle == pytest.approx(a.friction_angle, rel=1e-13)
    flat = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=25.0, dilation_angle=0.0)
    assert reduce_law(flat, 0.4).dilation_angle == 0.0
    below, above = reduce_law(LAW, 1 - 1e-9), reduce_law(LAW, 1 + 1e-9)
    assert below.dilation_angle == pytest.approx(above.dilation_angle, rel=1e-7)


def test_an_unknown_dilation_rule_is_refused() -> None:
    """The rule is named from DILATION; anything else is an InputError naming it, for
    reduce_law and for factor_of_safety's option."""
    with pytest.raises(ffdem.InputError, match="dilation"):
        reduce_law(LAW, 0.5, dilation="3dec")
    m = ffdem.Model(ffdem.box_grid((1, 1, 2), 1.0), LAW)
    m.fix(np.array([True, False]))
    m.add_gravity(2600.0)
    with pytest.raises(ffdem.InputError, match="dilation"):
        ffdem.factor_of_safety(m, dilation="scaled")


def test_only_the_named_strengths_change() -> None:
    """``reduce`` picks strengths: engineers reduce cohesion alone, or friction alone."""
    c_only = reduce_law(LAW, 2.0, ("cohesion",))
    assert c_only.friction_angle == 35.0 and c_only.tensile_strength == 1e4
    assert c_only.cohesion == 1e4 and c_only.residual_cohesion == 2.5e3
    phi_only = reduce_law(LAW, 2.0, ("friction",))
    assert phi_only.cohesion == 2e4 and phi_only.friction_angle < 35.0
    t_only = reduce_law(LAW, 2.0, ("tension",))
    assert t_only.tensile_strength == 5e3 and t_only.residual_tensile_strength == 1e3
    assert t_only.friction_angle == 35.0 and t_only.cohesion == 2e4


def test_F_equal_to_one_gives_the_law_back() -> None:
    """F = 1 is the model as given (the angle to its atan(tan) round-off)."""
    r = reduce_law(LAW, 1.0)
    assert r.friction_angle == pytest.approx(35.0, rel=1e-14)
    assert (r.cohesion, r.tensile_strength, r.dilation_angle) == (2e4, 1e4, 10.0)


def test_laws_without_strength_are_returned_as_they_are() -> None:
    """Elastic bonds and NoTension shear are unlimited: nothing to divide."""
    for law in (ffdem.Elastic(1e9, 1e9), ffdem.NoTension(1e9, 1e9)):
        assert reduce_law(law, 3.0) is law
        assert not has_strength(law)
    assert has_strength(LAW)
    frictionless = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=0.0, cohesion=1e3)
    assert not has_strength(frictionless, ("friction",))
    assert has_strength(frictionless, ("cohesion",))


def test_a_small_reduced_angle_is_not_taken_for_radians() -> None:
    """φ_F below 1.6° is a strong reduction, not a unit slip: no warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = reduce_law(LAW, 50.0)
    assert 0.0 < r.friction_angle < 1.6


def test_reduced_groups_follow_the_selection_and_the_laws() -> None:
    """One (contacts, law) pair per law with strength; unselected and strengthless left out."""
    laws = [LAW, ffdem.Elastic(1e9, 1e9), ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=20.0)]
    law_index = np.array([0, 0, 1, 2, 2, 0])
    selected = np.array([True, False, True, True, True, True])
    before = law_index.copy()
    groups = reduced_groups(laws, law_index, selected, 2.0)
    assert [g[0].tolist() for g in groups] == [[0, 5], [3, 4]]
    assert groups[0][1] == reduce_law(LAW, 2.0) and groups[1][1] == reduce_law(laws[2], 2.0)
    np.testing.assert_array_equal(law_index, before)  # pure: the inputs are untouched


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), True, "2"])
def test_bad_factors_are_refused_by_name(bad: object) -> None:
    """A factor must be a finite positive number."""
    with pytest.raises(ffdem.InputError, match="reduction factor"):
        check_factor(bad)


def test_bad_strength_names_are_refused() -> None:
    """Unknown or empty selections of strengths."""
    assert check_parts("cohesion") == ("cohesion",)
    assert check_parts(["tension", "friction"]) == ("friction", "tension")
    assert check_parts(PARTS) == PARTS
    with pytest.raises(ffdem.InputError, match="'cohesian'"):
        check_parts(["cohesian"])
    with pytest.raises(ffdem.InputError, match="empty"):
        check_parts([])
    with pytest.raises(ffdem.InputError, match="reduce"):
        check_parts(3)
