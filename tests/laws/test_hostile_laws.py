"""Hostile joint-law parameters: each refused by name, or warned about when legal.

Found by a hostile test run: ``Elastic("1e9", 1e9)`` was accepted (``float``
takes strings), ``Elastic(1e9, True)`` gave ks = 1 Pa/m, an angle of 0.6 (radians
by mistake) passed silently as 0.6 degrees, and a misspelled keyword was a plain
``TypeError`` that suggested nothing.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import ffdem
from ffdem.laws.joint_laws import RADIANS_SUSPECT


@pytest.mark.parametrize(
    ("make", "name"),
    [
        (lambda: ffdem.Elastic("1e9", 1e9), "kn"),  # type: ignore[arg-type]
        (lambda: ffdem.Elastic(1e9, True), "ks"),
        (lambda: ffdem.Elastic(np.bool_(True), 1e9), "kn"),
        (lambda: ffdem.NoTension(1e9, "1e9"), "ks"),  # type: ignore[arg-type]
        (lambda: ffdem.MohrCoulomb(1e9, 1e9, friction_angle="30"), "friction_angle"),  # type: ignore[arg-type]
        (lambda: ffdem.MohrCoulomb(1e9, 1e9, 30, cohesion=b"1"), "cohesion"),  # type: ignore[arg-type]
        (lambda: ffdem.MohrCoulomb(1e9, 1e9, 30, dilation_angle=False), "dilation_angle"),
        (lambda: ffdem.Elastic.from_continuum(1e9, "0.25", 1.0), "nu"),  # type: ignore[arg-type]
        (lambda: ffdem.Elastic.from_continuum("1e9", 0.25, 1.0), "E"),  # type: ignore[arg-type]
    ],
)
def test_non_numbers_are_refused_naming_the_parameter(make, name) -> None:
    """Would fail before the fix: ``float()`` turned "1e9" into 1e9 and True into 1.0,
    so no error was raised (and a bool stiffness silently became 1 Pa/m)."""
    with pytest.raises(ffdem.InputError, match=rf"^{name} must be a number"):
        make()


def test_numpy_numbers_are_still_accepted() -> None:
    """Guards the fix: numpy scalars (and 0-d arrays) are numbers, not strings or bools."""
    law = ffdem.Elastic(np.float64(1e9), np.int64(10**9))
    assert law.kn == law.ks == 1e9 and type(law.kn) is float
    mc = ffdem.MohrCoulomb(np.float32(1e9), np.array(2e9), np.int32(30), cohesion=np.float64(1))
    assert (mc.kn, mc.ks, mc.friction_angle, mc.cohesion) == (1e9, 2e9, 30.0, 1.0)
    assert ffdem.Elastic.from_continuum(np.float64(1e9), np.float64(0.25), 1).continuum is not None


@pytest.mark.parametrize("name", ["friction_angle", "dilation_angle"])
def test_an_angle_that_looks_like_radians_warns(name) -> None:
    """Would fail before the fix: friction_angle=0.6 (0.6 rad = 34°, meant) was taken as
    0.6 degrees without a word. Now any angle in (0, 1.6) degrees warns, naming it."""
    kw = {"friction_angle": 40.0, name: 0.6}
    with pytest.warns(UserWarning, match=rf"{name} = 0.6 degrees.*{name}=34.38") as rec:
        law = ffdem.MohrCoulomb(1e9, 1e9, **kw)
    assert getattr(law, name) == 0.6  # legal: kept as given
    assert rec[0].filename == __file__  # points at the caller's line
    assert math.pi / 2 < RADIANS_SUSPECT  # every angle of (0, π/2] rad is caught


@pytest.mark.parametrize("angle", [0, 0.0, 1.6, 5, 30.0, 89.9])
def test_ordinary_angles_do_not_warn(angle) -> None:
    """Guards the rule: zero and angles of 1.6 degrees and more are taken silently."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ffdem.MohrCoulomb(1e9, 1e9, friction_angle=angle)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: ffdem.MohrCoulomb(friction=30), r"\['friction'\]; did you mean 'friction_angle'"),
        (lambda: ffdem.MohrCoulomb(1e9, 1e9, 30, cohesoin=1), "did you mean 'cohesion'"),
        (lambda: ffdem.Elastic(kn=1e9, kss=1e9), "did you mean 'ks'"),
        (lambda: ffdem.NoTension(1e9, 1e9, k=3), r"unknown NoTension parameter \['k'\]"),
        (lambda: ffdem.MohrCoulomb(1e9, 1e9), r"missing parameter\(s\) \['friction_angle'\]"),
        (lambda: ffdem.Elastic(1e9, kn=1e9), r"\['kn'\] given by position and by name"),
        (lambda: ffdem.Elastic(1, 2, None, 4), "takes at most 3 parameters"),
    ],
)
def test_bad_keywords_are_input_errors_with_a_suggestion(make, match) -> None:
    """Would fail before the fix: the dataclass __init__ raised a plain TypeError
    ("unexpected keyword argument 'friction'"), not an InputError, and suggested nothing."""
    with pytest.raises(ffdem.InputError, match=match):
        make()


def test_checked_init_keeps_replace_and_pickle() -> None:
    """Guards the fix: the name-checking __init__ still serves replace() and pickle."""
    import dataclasses
    import pickle

    mc = ffdem.MohrCoulomb(1e9, 1e9, 30, cohesion=1e4, residual_cohesion=1e3)
    assert dataclasses.replace(mc, cohesion=2e4).cohesion == 2e4
    assert pickle.loads(pickle.dumps(mc)) == mc
    with pytest.raises(ffdem.InputError, match="did you mean 'cohesion'"):
        dataclasses.replace(mc, cohesoin=1.0)
