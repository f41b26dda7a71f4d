"""In-situ stress with Mohr–Coulomb and no-tension joints (and deformable blocks).

The in-situ traction τ₀ of a contact point is carried by the joint's
eigen-displacement g₀ = −τ₀/k (ffdem/laws/insitu.py), so the return mapping
sees the total traction. References: the elastic answer where the joints
stay elastic, dynamic relaxation of the same model (an independent solver),
and the strength criterion itself.
"""

from __future__ import annotations

import numpy as np
import pytest

import ffdem
from ffdem.io.fields import point_results
from ffdem.laws.constitutive import face_rotations, point_laws, to_local
from ffdem.laws.insitu import geostatic, insitu_history

NX, NZ, H, RHO, E, NU = 6, 5, 1.0, 2500.0, 5e9, 0.25
KN, KS = 1e10, 4e9
STRONG = ffdem.MohrCoulomb(KN, KS, 35.0, cohesion=1e7, tensile_strength=1e7)


def _rock(law, deform: bool, nx: int = NX, nz: int = NZ) -> ffdem.Model:
    """A jointed section, fixed base layer and side columns, gravity and a K0 = 0.5 state."""
    s = ffdem.box_grid((nx, 1, nz), H)
    m = ffdem.Model(s, law)
    x = s.centroids
    wall = (x[:, 2] < H) | (x[:, 0] < H) | (x[:, 0] > (nx - 1) * H)
    if deform:
        m.set_deformable(~wall, E=E, nu=NU)
        m.fix(~wall, ["eyy", "gxy", "gyz"])  # plane strain: the y faces are free
    m.fix(wall)
    m.add_gravity(RHO)
    m.set_initial_stress(geostatic(RHO, nz * H, K0=0.5))
    return m


def _first(c):
    return (np.abs(c[:, 0] - 3.0) < 0.6) & (c[:, 2] > 3.0)


def _second(c):
    return (np.abs(c[:, 0] - 3.0) < 0.6) & (c[:, 2] > 2.0)


def _sequence(law, deform: bool, **kw):
    """The in-situ solve, then two excavation stages: (models, results)."""
    m = _rock(law, deform)
    r0 = ffdem.solve(m, tol=1e-12, **kw)
    s1 = m.excavate(_first)
    r1 = ffdem.solve(s1, initial=r0, tol=1e-12, **kw)
    s2 = s1.excavate(_second)
    r2 = ffdem.solve(s2, initial=r1, tol=1e-12, **kw)
    return (m, s1, s2), (r0, r1, r2)


def test_geostatic_field():
    """σ_v = −ρ g depth, σ_H = K_H σ_v along the direction, σ_h = K_h σ_v across it, 0 above."""
    f = geostatic(2000.0, 10.0, K0=(1.5, 0.5), g=10.0, direction=(1.0, 1.0))
    p = np.array([[0.0, 0.0, 4.0], [3.0, 1.0, 12.0]])
    s = f(p)
    sv = -2000.0 * 10.0 * 6.0
    assert s[0, 2, 2] == pytest.approx(sv)
    e1 = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    e2 = np.array([-1.0, 1.0, 0.0]) / np.sqrt(2.0)
    assert e1 @ s[0] @ e1 == pytest.approx(1.5 * sv)
    assert e2 @ s[0] @ e2 == pytest.approx(0.5 * sv)
    assert e1 @ s[0] @ e2 == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_array_equal(s[1], 0.0)  # above the surface
    iso = geostatic(2500.0, 0.0, K0=0.5)(np.array([[0.0, 0.0, -2.0]]))[0]
    np.testing.assert_allclose(np.diag(iso), [-0.5 * 49050.0, -0.5 * 49050.0, -49050.0])
    for bad in ({"density": -1.0}, {"K0": -0.1}, {"K0": (1, 2, 3)}, {"direction": (0, 0, 1)}):
        kw = {"density": 2000.0, "z_top": 0.0, **bad}
        with pytest.raises(ffdem.InputError):
            geostatic(**kw)
    with pytest.raises(ffdem.InputError, match="z_top"):
        geostatic(2000.0, "top")


@pytest.mark.parametrize("deform", [False, True], ids=["rigid", "deformable"])
def test_balanced_state_is_held_by_frictional_joints(deform):
    """A balanced geostatic state on cohesionless Mohr–Coulomb joints moves nothing.

    The axis-aligned joints carry σ·n with no shear, inside a cone of any
    friction; the solve must keep the state (zero displacement, tractions
    σ·n, every point stuck), and its history is the eigen-displacement
    g₀ = −τ₀/k, which is what ``plastic`` reports (plastic − g₀ = 0).
    """
    m = _rock(ffdem.MohrCoulomb(KN, KS, 30.0), deform)
    r = ffdem.solve(m, steps=2, tol=1e-12)
    assert np.abs(r.displacement).max() < 1e-14
    assert np.all(r.point_state == 0)
    c = m.system.contacts
    sig = geostatic(RHO, NZ * H, K0=0.5)(c.centroids)
    expect = np.einsum("fi,fij,fj->f", c.normals, sig, c.normals)
    np.testing.assert_allclose(r.contact_normal_stress, expect, rtol=1e-10, atol=1e-6)
    law = point_laws(m.laws, m.law_index, m.system)
    g0 = insitu_history(m.system, law, m.initial_stress.tractions).plastic
    tau0 = to_local(m.system, m.initial_stress.tractions, face_rotations(m.system))
    np.testing.assert_allclose(g0[:, 0], -tau0[:, 0] / KN)
    np.testing.assert_allclose(r.point_history.plastic - g0, 0.0, atol=1e-18)
    # io reads the point tractions from the history (τ₀ included once)
    pts = point_results(m, r)
    np.testing.assert_allclose(pts.traction, m.initial_stress.tractions, atol=1e-6)


@pytest.mark.parametrize("deform", [False, True], ids=["rigid", "deformable"])
def test_mohr_coulomb_excavation_equals_the_elastic_one_where_joints_stay_elastic(deform):
    """In-situ K0 = 0.5, then two excavation stages, on strong Mohr–Coulomb joints.

    Every point stays stuck (strengths of 10 MPa against stresses of
    0.1 MPa), so each stage must equal the same sequence on elastic joints
    (checked on its own against superposition in test_stages.py) to the
    solvers' tolerance.
    """
    _, elastic = _sequence(ffdem.Elastic(KN, KS), deform, method="direct")
    models, nonlinear = _sequence(STRONG, deform, steps=2)
    for a, b in zip(elastic, nonlinear, strict=True):
        assert b.converged and np.all(b.point_state == 0)
        scale = max(np.abs(a.displacement).max(), 1e-12)
        np.testing.assert_allclose(b.displacement, a.displacement, rtol=0, atol=1e-8 * scale)
        np.testing.assert_allclose(b.stress, a.stress, rtol=0, atol=1e-8 * np.abs(a.stress).max())
    assert np.abs(elastic[2].displacement).max() > 1e-6


def test_weak_joints_yield_during_the_excavation():
    """Cohesionless 20° joints: the excavation makes points slide; the stages converge.

    Every point's final traction must lie inside its Coulomb cone (to the
    Newton tolerance), and the answer must differ from the elastic one (the
    joints did yield: by half of the largest displacement, measured 50 %).
    """
    law = ffdem.MohrCoulomb(KN, KS, 20.0)
    models, (r0, r1, r2) = _sequence(law, False, steps=4)
    _, el = _sequence(ffdem.Elastic(KN, KS), False, method="direct")
    assert (r2.point_state == 1).sum() > 0
    tau = point_results(models[2], r2).traction
    assert tau is not None
    local = to_local(models[2].system, tau, face_rotations(models[2].system))
    shear = np.linalg.norm(local[:, 1:], axis=1)
    limit = -local[:, 0] * np.tan(np.radians(20.0))
    assert np.all(shear <= limit + 1e-6 * np.abs(local).max())
    gap = np.abs(r2.displacement - el[2].displacement).max()
    assert gap > 0.05 * np.abs(el[2].displacement).max()


def test_staged_push_from_an_insitu_result_follows_the_push_from_the_state():
    """``initial=`` an in-situ result of the same blocks, then a push ramped over 2 steps.

    Strong joints stay elastic, so the state at λ = 1/2 must be the in-situ
    state plus half the push, solved in one go from the state, and λ = 1 the
    whole push; so too for the same ramp started from the in-situ state itself
    (no ``initial=``). With deformable blocks the ramp's start must leave their
    constant in-situ force ``V σ₀`` out (else λ = 1/2 carries half of it).
    """

    def pushed(f):
        m = _rock(STRONG, True)
        x = m.system.centroids
        top = np.flatnonzero((x[:, 2] > 4.0) & (x[:, 0] > 1.0) & (x[:, 0] < 5.0))
        m.add_force(top, (0.4 * f, 0.0, -f), point=x[top] + 0.3)
        return m

    r0 = ffdem.solve(_rock(STRONG, True), steps=1, tol=1e-12)
    staged = ffdem.solve(pushed(5e4), steps=2, tol=1e-12, initial=r0, keep_steps=True)
    fresh = ffdem.solve(pushed(5e4), steps=2, tol=1e-12, keep_steps=True)
    assert [r.load_factor for r in staged.steps] == [0.5, 1.0]
    for res, f in ((staged.steps[0], 2.5e4), (staged, 5e4), (fresh.steps[0], 2.5e4)):
        direct = ffdem.solve(pushed(f), steps=1, tol=1e-12)
        scale = np.abs(direct.displacement).max()
        assert scale > 1e-7
        np.testing.assert_allclose(res.displacement, direct.displacement, rtol=0, atol=1e-8 * scale)
        e = np.abs(direct.strain).max()
        np.testing.assert_allclose(res.strain, direct.strain, rtol=0, atol=1e-8 * e)


def test_push_from_the_insitu_state_newton_matches_dynamic_relaxation():
    """A push on the surface of a K0 state with weak joints: Newton and the explicit solver agree.

    Both start the joints from g₀ = −τ₀/k and ramp the push from the
    in-situ state; points slide and open, and the two solvers' answers must
    agree to their tolerances (they share only the law).
    """
    m = _rock(ffdem.MohrCoulomb(1e9, 4e8, 20.0), False, nx=4, nz=3)
    x = m.system.centroids
    top = np.flatnonzero((x[:, 2] > 2.0) & (x[:, 0] > 1.0) & (x[:, 0] < 3.0))
    m.add_force(top, (0.0, 0.0, -3e4))
    rn = ffdem.solve(m, steps=4, tol=1e-10)
    assert (rn.point_state != 0).sum() > 0
    rx = ffdem.solve(m, method="explicit", tol=1e-9)
    scale = np.abs(rn.displacement).max()
    np.testing.assert_allclose(rx.displacement, rn.displacement, rtol=0, atol=1e-4 * scale)


def _uniform(sigma, law):
    """3 × 1 × 3 blocks, all fixed but the centre one, in a uniform stress (balanced there)."""
    m = ffdem.Model(ffdem.box_grid((3, 1, 3), 1.0), law)
    m.fix(np.arange(9) != 4)
    m.set_initial_stress(np.asarray(sigma, dtype=float))
    return m


def test_states_the_joints_cannot_hold_are_input_errors():
    """An in-situ state outside a joint's strength is refused by name, before any step.

    Shear of 50 kPa under 100 kPa of pressure exceeds a 20° cone (36 kPa);
    a tension across a no-tension joint cannot be held; the same states within
    the strength solve and move nothing. An unbalanced in-situ state is still
    the imbalance error. Newton and the explicit solver both refuse.
    """
    shear = [[-1e5, 0.0, 5e4], [0.0, -1e5, 0.0], [5e4, 0.0, -1e5]]
    m = _uniform(shear, ffdem.MohrCoulomb(1e9, 1e9, 20.0))
    with pytest.raises(ffdem.InputError, match="in-situ stress exceeds.*shear strength"):
        ffdem.solve(m)
    with pytest.raises(ffdem.InputError, match="in-situ stress exceeds"):
        ffdem.solve(m, method="explicit")
    ok = ffdem.solve(_uniform(shear, ffdem.MohrCoulomb(1e9, 1e9, 40.0)))
    assert np.abs(ok.displacement).max() < 1e-15
    tension = np.diag([1e4, 0.0, -1e5])
    with pytest.raises(ffdem.InputError, match="tensile strength exceeded"):
        ffdem.solve(_uniform(tension, ffdem.NoTension(1e9, 1e9)))
    held = ffdem.solve(_uniform(np.diag([-1e4, 0.0, -1e5]), ffdem.NoTension(1e9, 1e9)))
    assert np.abs(held.displacement).max() < 1e-15
    unbalanced = _rock(ffdem.MohrCoulomb(KN, KS, 30.0), False)
    unbalanced.set_initial_stress(geostatic(2 * RHO, NZ * H, K0=0.5))
    with pytest.raises(ffdem.InputError, match="net unbalanced force"):
        ffdem.solve(unbalanced)
