"""Closed forms of the factor of safety (ffdem.analytic): a block on a plane, a wedge on two.

Checked against forms derived independently here: the incline's friction-only
``tan φ / tan α`` (no weight in it), and Hoek & Bray's wedge factor for a wedge
symmetric about the vertical plane through its line of intersection,
``F = tan φ / (sin(ξ/2) tan ψ_i)`` (ξ the angle between the planes measured
across the line, ψ_i the plunge of the line), which the vector form must give.
"""

from __future__ import annotations

import numpy as np
import pytest

import ffdem
from ffdem.analytic import incline_factor_of_safety, wedge_factor_of_safety


def test_incline_dry_is_the_ratio_of_tangents() -> None:
    """c = 0: F = tan φ / tan α whatever the weight and the area."""
    for W, A in ((1.0, 1.0), (5e4, 3.0)):
        F = incline_factor_of_safety(25.0, 35.0, 0.0, A, W)
        assert F == pytest.approx(np.tan(np.radians(35.0)) / np.tan(np.radians(25.0)), rel=1e-14)


def test_incline_cohesion_adds_c_A_over_the_driving_force() -> None:
    """F − F_dry = c A / (W sin α)."""
    F = incline_factor_of_safety(30.0, 20.0, 2e3, 2.0, 4e4)
    dry = incline_factor_of_safety(30.0, 20.0, 0.0, 2.0, 4e4)
    assert F - dry == pytest.approx(2e3 * 2.0 / (4e4 * 0.5), rel=1e-12)


def _symmetric_wedge(plunge: float, xi: float) -> np.ndarray:
    """Unit normals (into the wedge) of two planes symmetric about the vertical plane y = 0,
    meeting along a line plunging at ``plunge`` (towards +x) at the angle ``xi`` across it."""
    p, h = np.radians(plunge), np.radians(xi) / 2
    up = np.array([np.sin(p), 0.0, np.cos(p)])  # normal to the line, in the vertical plane
    y = np.array([0.0, 1.0, 0.0])
    return np.array([np.sin(h) * up - np.cos(h) * y, np.sin(h) * up + np.cos(h) * y])


@pytest.mark.parametrize(("plunge", "xi", "phi"), [(40.0, 90.0, 30.0), (35.0, 60.0, 25.0)])
def test_symmetric_wedge_gives_hoek_brays_wedge_factor(
    plunge: float, xi: float, phi: float
) -> None:
    """Dry: F = K tan φ / tan ψ_i with the wedge factor K = 1 / sin(ξ/2); cohesion adds
    c (A₁ + A₂) / (W sin ψ_i)."""
    n = _symmetric_wedge(plunge, xi)
    W = 1e5
    F = wedge_factor_of_safety(n, (3.0, 3.0), (0.0, 0.0, -W), (phi, phi))
    K = 1.0 / np.sin(np.radians(xi) / 2)
    assert F == pytest.approx(K * np.tan(np.radians(phi)) / np.tan(np.radians(plunge)), rel=1e-12)
    Fc = wedge_factor_of_safety(n, (3.0, 3.0), (0.0, 0.0, -W), (phi, phi), (1e3, 1e3))
    assert Fc - F == pytest.approx(1e3 * 6.0 / (W * np.sin(np.radians(plunge))), rel=1e-12)
    # The normals' sign along the line and their order do not matter.
    assert wedge_factor_of_safety(n[::-1], (3.0, 3.0), (0, 0, -W), (phi, phi)) == pytest.approx(F)


def test_wedge_refusals_name_the_problem() -> None:
    """A wedge that leaves a plane, parallel planes and bad shapes are InputErrors."""
    n = _symmetric_wedge(40.0, 90.0)
    with pytest.raises(ffdem.InputError, match="leaves plane"):
        wedge_factor_of_safety(n, (1, 1), (0.0, 5e4, -1e4), (30, 30))  # pushed off one flank
    with pytest.raises(ffdem.InputError, match="parallel"):
        wedge_factor_of_safety([n[0], n[0]], (1, 1), (0, 0, -1), (30, 30))
    with pytest.raises(ffdem.InputError, match="normals must have shape"):
        wedge_factor_of_safety(n[0], (1, 1), (0, 0, -1), (30, 30))
    with pytest.raises(ffdem.InputError, match="dip must be > 0"):
        incline_factor_of_safety(0.0, 30.0)
    with pytest.raises(ffdem.InputError, match="friction_angle"):
        incline_factor_of_safety(20.0, float("nan"))
