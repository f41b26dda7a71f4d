"""``steps`` and the step bounds of the Newton solve: what a user asks for is what runs.

Why: ``steps=30`` used to end in 10 steps (the step control grew the increments to
4/steps), so a push-over curve had a third of the points asked for; ``steps=10**9``
hung (every increment lay below ``min_step`` and was cut at once, for ever).
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest

import ffdem


def _model() -> ffdem.Model:
    """A 3 × 2 × 3 Mohr–Coulomb grid under gravity and a top push (no collapse)."""
    s = ffdem.box_grid((3, 2, 3), 1.0)
    law = ffdem.MohrCoulomb(kn=1e9, ks=5e8, friction_angle=35.0, cohesion=1e4,
                            tensile_strength=5e3)  # fmt: skip
    m = ffdem.Model(s, law)
    z = s.centroids[:, 2]
    m.fix(z < z.min() + 1e-9)
    m.add_gravity(2500.0)
    m.add_force(z > z.max() - 1e-9, (1.2e4, 0.0, -2e4))
    return m


@pytest.mark.parametrize("steps", [3, 12])
def test_steps_means_at_least_that_many_steps(steps: int) -> None:
    """Every converged step is at most 1/steps, so there are at least ``steps`` of them
    and the recorded load factors include the ones asked for."""
    r = ffdem.solve(_model(), steps=steps)
    lam = np.array([h["load_factor"] for h in r.history])
    assert len(r.history) >= steps
    assert np.all(np.diff(np.r_[0.0, lam]) <= 1.0 / steps * (1 + 1e-12))
    assert lam[-1] == 1.0


def test_impossible_steps_fail_before_any_work() -> None:
    """``steps=10**9`` (increments below min_step) is an InputError at once, naming both."""
    t = time.perf_counter()
    with pytest.raises(ffdem.InputError, match="min_step"):
        ffdem.solve(_model(), steps=10**9)
    assert time.perf_counter() - t < 5.0


def test_collapse_search_leaks_no_overflow_warning() -> None:
    """A certified collapse (the potential evaluated far along the mechanism) must not
    leak numpy's overflow RuntimeWarning to the user (it came from a norm outside its
    errstate)."""
    s = ffdem.box_grid((1, 1, 2), (2.0, 2.0, 0.5))
    law = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=30.0, cohesion=2e3,
                            tensile_strength=1e4, residual_cohesion=2e3,
                            residual_tensile_strength=1e4)  # fmt: skip
    m = ffdem.Model(s, law)
    m.fix([0])
    t = np.radians(40.0)
    m.add_gravity(np.array([0.0, 2500.0]), g=(9.81 * np.sin(t), 0.0, -9.81 * np.cos(t)))
    assert law.dilation_angle != law.friction_angle  # the non-associative path (it leaked there)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(ffdem.ConvergenceError) as err:
            ffdem.solve(m, steps=4)
    assert err.value.collapse
