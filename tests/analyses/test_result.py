"""Typed, frozen results: reactions and per-point state are fields, not dict entries.

Why these must hold: staged loading (``initial=``) reads the earlier result's
typed fields, so they must carry exactly the state the solve ended in; a result
that a driver could change after returning it would make ``ConvergenceError.result``
and the returned value disagree (docs/solving.md, "The Result").
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import loaded_model

import ffdem


def _strong_mc(shape=(3, 2, 3)) -> ffdem.Model:
    """Mohr–Coulomb joints too strong to fail: the solve stays elastic (all points stick)."""
    s = ffdem.box_grid(shape, 1.0)
    law = ffdem.MohrCoulomb(2e9, 1e9, 40.0, cohesion=1e9, tensile_strength=1e9)
    m = ffdem.Model(s, law)
    m.fix(s.cell_sets["boundary-z"])
    m.add_gravity(2500.0)
    return m


def test_result_is_frozen_and_reactions_are_a_field() -> None:
    r = ffdem.solve(loaded_model())
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.converged = False  # type: ignore[misc]
    assert r.reactions is not None and r.reactions.shape == (r.displacement.shape[0], 6)
    assert r.reactions is r.info["reactions"]  # the diagnostic alias is the same array
    # Reactions balance the applied loads (the model is supported, nothing floats).
    assert r.applied_loads is not None
    np.testing.assert_allclose(
        r.reactions[:, :3].sum(axis=0), -r.applied_loads[:, :3].sum(axis=0), rtol=1e-8
    )
    assert r.point_state is None and r.point_history is None  # a linear solve


def test_nonlinear_fields_and_contact_state_reduction() -> None:
    """A no-tension column under an eccentric load (e = b/4, beyond the kern b/6) opens on
    one side: the points' states are a field, and each contact's state is the worst of
    its points'."""
    s = ffdem.box_grid((1, 1, 3), 1.0, face_points=12)
    m = ffdem.Model(s, ffdem.NoTension(1e9, 1e9))
    m.fix([0])
    m.add_force([2], (0.0, 0.0, -1e5), point=s.centroids[2] + (0.25, 0.0, 0.5))
    r = ffdem.solve(m, steps=4, tangent="full")
    assert r.point_state is not None and r.point_history is not None
    assert np.any(r.point_state == 2) and np.any(r.point_state == 0)
    q = s.contacts.qp_offsets
    worst = [r.point_state[q[i] : q[i + 1]].max() for i in range(s.contacts.n_contacts)]
    np.testing.assert_array_equal(r.contact_state, worst)


def test_staged_loading_reads_the_typed_fields() -> None:
    """Gravity first, then a surcharge from that state, must equal both at once when the
    joints stay elastic (a closed form: superposition)."""
    m1 = _strong_mc()
    top = m1.system.cell_sets["boundary+z"]
    r1 = ffdem.solve(m1, steps=1)
    m2 = _strong_mc()
    m2.add_force(top, (1e4, 0.0, -2e4))
    staged = ffdem.solve(m2, steps=2, initial=r1)
    once = ffdem.solve(m2, steps=1)
    assert staged.applied_loads is not None
    np.testing.assert_allclose(staged.applied_loads, m2.loads, rtol=1e-12)
    np.testing.assert_allclose(staged.dofs, once.dofs, rtol=1e-7, atol=1e-14)
    with pytest.raises(ffdem.InputError, match="earlier nonlinear solve"):
        ffdem.solve(m2, initial=ffdem.solve(loaded_model()))
