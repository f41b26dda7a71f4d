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
