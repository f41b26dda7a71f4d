"""Stress read-outs of a staged solve use the loads of its state, F₀ + λ (F − F₀).

A staged solve (``initial=``) keeps the dead loads of the earlier state applied
and ramps to the model's loads. The block stress and the face-traction read-out
need the load dyads and traction couples of that state too; before, they used
λ × the model's, which is wrong at every λ < 1 (``keep_steps`` results, the
``result`` of a ``ConvergenceError``). The reference is an independent solve of
the same blocks with the intermediate loads applied directly: the joints stay
elastic (huge strengths), so both states are the same equilibrium.
"""

from __future__ import annotations

import numpy as np

import ffdem


def _model(system, law) -> ffdem.Model:
    m = ffdem.Model(system, law)
    m.fix(system.centroids[:, 2] < 1.0)
    return m


def test_intermediate_step_stress_matches_a_direct_solve_of_its_loads() -> None:
    s = ffdem.box_grid((1, 1, 3), 1.0)
    law = ffdem.MohrCoulomb(
        kn=1e9, ks=1e9, friction_angle=40.0, cohesion=1e12, tensile_strength=1e12
    )
    dead = _model(s, law)
    dead.add_gravity(2500.0)
    top = s.boundary.normals[:, 2] > 0.5  # dead pressure off the centroids: dead dyads
    dead.add_traction(top, [0.0, 0.0, -2.0e5])
    side = s.boundary.normals[:, 0] > 0.5  # traction on the +x faces: dyads and couples
    live = _model(s, law)
    live.add_gravity(2500.0)
    live.add_traction(top, [0.0, 0.0, -2.0e5])
    live.add_traction(side, [0.0, 0.0, 3.0e4])
    first = ffdem.solve(dead, steps=1)
    staged = ffdem.solve(live, steps=2, max_step=0.5, initial=first, keep_steps=True)
    half = [r for r in staged.steps if abs(r.load_factor - 0.5) < 1e-12]
    assert half, [r.load_factor for r in staged.steps]
    mid = half[0]

    ref_model = _model(s, law)
    ref_model.add_loads_from(dead, 0.5)
    ref_model.add_loads_from(live, 0.5)
    ref = ffdem.solve(ref_model, steps=1)

    scale = np.abs(ref.stress).max()
    assert scale > 0
    np.testing.assert_allclose(mid.displacement, ref.displacement, rtol=1e-8, atol=1e-16)
    np.testing.assert_allclose(mid.stress, ref.stress, rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(
        mid.recovered_stress, ref.recovered_stress, rtol=0, atol=1e-8 * scale
    )
    np.testing.assert_allclose(mid.applied_dyads, ref.applied_dyads, rtol=0, atol=1e-8 * scale)
    # and the end of the ramp is the live model itself
    full = ffdem.solve(live, steps=1)
    np.testing.assert_allclose(staged.stress, full.stress, rtol=0, atol=1e-8 * scale)
