"""``limit_analysis(flow="non-associative")`` with dead loads that need friction.

Why: the frozen-bound iteration started from zero normal forces, so a joint with
ψ = 0 had no friction at all in its first LP, and any dead load that needs friction
(a block on an incline) raised "the assembly collapses under its dead loads" where
the associative solve had an answer. It now starts from the associative LP's normal
forces, and its answer never exceeds the associative one (an upper bound for ψ ≤ φ).
"""

from __future__ import annotations

import numpy as np
import pytest

import ffdem

RHO, G = 2500.0, 9.81


def _incline(beta: float, phi: float, psi: float, n_blocks: int = 1) -> tuple:
    """A column of n blocks on a fixed base, gravity tilted by beta (dead), live push along x."""
    # Blocks 4 m wide and 2 m high in all: sliding governs, not toppling (λ ≈ 2).
    s = ffdem.box_grid((1, 1, n_blocks + 1), (4.0, 4.0, 2.0 / n_blocks))
    law = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=phi, dilation_angle=psi)
    b = np.radians(beta)
    dead = ffdem.Model(s, law)
    rho = np.full(s.n_blocks, RHO)
    rho[0] = 0.0
    dead.add_gravity(rho, g=(G * np.sin(b), 0.0, -G * np.cos(b)))
    live = ffdem.Model(s, law)
    live.fix([0])
    W = float(RHO * G * s.volumes[1:].sum())
    live.add_force(np.arange(1, s.n_blocks), (W / n_blocks, 0.0, 0.0))
    return live, dead


@pytest.mark.parametrize("n_blocks", [1, 10])
def test_sliding_on_an_incline_with_psi_zero_is_coulomb(n_blocks: int) -> None:
    """Coulomb sliding with the weight tilted by β (dead) and a push λ W along the
    slope: λ = cos β tan φ − sin β, for ψ = φ and for ψ = 0 alike (one sliding plane:
    the normal force is fixed by equilibrium, so the dilation does not matter)."""
    beta, phi = 10.0, 30.0
    exact = np.cos(np.radians(beta)) * np.tan(np.radians(phi)) - np.sin(np.radians(beta))
    live, dead = _incline(beta, phi, phi, n_blocks)
    assoc = ffdem.limit_analysis(live, dead)
    live0, dead0 = _incline(beta, phi, 0.0, n_blocks)
    na = ffdem.limit_analysis(live0, dead0, flow="non-associative")
    assert abs(assoc.load_factor / exact - 1.0) < 1e-6
    assert abs(na.load_factor / exact - 1.0) < 1e-6
    assert na.load_factor <= assoc.load_factor * (1.0 + 1e-9)
    assert na.info["associative_load_factor"] == pytest.approx(assoc.load_factor, rel=1e-9)


def _davis(phi: float, psi: float) -> float:
    """Davis's reduced friction angle (degrees): tan φ* = sin φ cos ψ / (1 − sin φ sin ψ)."""
    f, p = np.radians(phi), np.radians(psi)
    return float(np.degrees(np.arctan(np.sin(f) * np.cos(p) / (1 - np.sin(f) * np.sin(p)))))


def test_hoek_bray_wedge_with_psi_zero() -> None:
    """The tetrahedral wedge of the hard cases (φ = 20°, c = 2 kPa, ψ = 0) slides along the
    line of intersection; statics fix the two normal forces, so the frozen-bound fixed
    point is Hoek and Bray's closed form (computed independently from the geometry in
    ``wedge_closed_forms``), below the associative value, which it never exceeds."""
    from ffdem.validation.hardcases import wedge, wedge_closed_forms

    assoc_exact, hb = wedge_closed_forms(20.0, 2e3)
    sc, _ = wedge(True)
    na = ffdem.limit_analysis(sc.live, sc.dead, flow="non-associative", solver="clarabel")
    assert na.approximate and na.info["flow_converged"]
    assert abs(na.load_factor / hb - 1.0) < 1e-5
    assert na.info["associative_load_factor"] == pytest.approx(assoc_exact, rel=1e-6)
    assert na.load_factor < na.info["associative_load_factor"]


def test_davis_reduction_is_a_lower_estimate_here() -> None:
    """On the incline with ψ = 0 an associative LP with Davis's friction (tan φ* = sin φ)
    gives cos β sin φ − sin β, below the Coulomb value the joint really has: the
    non-associative iteration sits at Coulomb, above Davis, below nothing it should not."""
    beta, phi = 10.0, 30.0
    b = np.radians(beta)
    live0, dead0 = _incline(beta, phi, 0.0)
    na = ffdem.limit_analysis(live0, dead0, flow="non-associative")
    star = _davis(phi, 0.0)
    assert star == pytest.approx(np.degrees(np.arctan(np.sin(np.radians(phi)))))
    live_d, dead_d = _incline(beta, star, star)
    davis = ffdem.limit_analysis(live_d, dead_d)
    assert davis.load_factor == pytest.approx(np.cos(b) * np.sin(np.radians(phi)) - np.sin(b),
                                              rel=1e-6)  # fmt: skip
    assert davis.load_factor < na.load_factor


def test_stagnation_test_stops_an_alternating_iteration_only() -> None:
    """An iteration alternating between two optima (a band that does not shrink) is
    stopped; one that converges geometrically, or is still short, is not."""
    from ffdem.analyses.limit import STAGNATION, _stagnated

    alternating = [0.49 + 0.004 * (k % 2) for k in range(2 * STAGNATION)]
    converging = [0.49 + 0.004 * (k % 2) * 0.8**k for k in range(2 * STAGNATION)]
    assert _stagnated(alternating)
    assert not _stagnated(converging)
    assert not _stagnated(alternating[: 2 * STAGNATION - 1])


def test_unbounded_associative_answer_is_returned_flagged() -> None:
    """No dead load and c = 0: every multiple of the weight stands on a flat base, the
    associative λ is unbounded, and the frozen-bound iteration has no normal forces to
    start from; it is not run (frozen at zero it gave λ ≈ 0 for a column that stands)."""
    s = ffdem.box_grid((1, 1, 4), (4.0, 4.0, 0.5))
    law = ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=30, dilation_angle=0.0)
    live = ffdem.Model(s, law)
    live.fix([0])
    rho = np.full(s.n_blocks, RHO)
    rho[0] = 0.0
    live.add_gravity(rho)
    na = ffdem.limit_analysis(live, flow="non-associative")
    assert na.unbounded and na.approximate
    assert na.info["flow_converged"] is False and "unbounded" in na.info["flow_skipped"]
