"""The explicit method (dynamic relaxation) against the direct solve and closed forms."""

from __future__ import annotations

import meshio
import numpy as np
import pytest
import scipy.linalg
from conftest import global_K, hex_to_tets

import ffdem
import ffdem.analyses.explicit as explicit_mod
from ffdem.assembly import relative_displacement
from ffdem.geometry.inertia import mass_properties
from ffdem.solvers.explicit import gershgorin_omega_max, physical_mass


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def cantilever() -> ffdem.Model:
    """A 6 × 2 × 2 beam fixed at x = 0 under its own weight (bending)."""
    s = ffdem.box_grid((6, 2, 2), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 5e8))
    m.fix(s.centroids[:, 0] < 1.0)
    m.add_gravity(2500.0)
    return m


def floating_cube() -> ffdem.Model:
    """A 4³ cube with no supports under balanced normal and shear tractions."""
    s = ffdem.box_grid((4, 4, 4), 0.5)
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(1e9, 0.25, 0.5))
    n = s.boundary.normals
    m.add_traction(n[:, 0] > 0.5, (1e6, 2e5, 0))
    m.add_traction(n[:, 0] < -0.5, (-1e6, -2e5, 0))
    m.add_traction(n[:, 1] > 0.5, (2e5, 0, 0))
    m.add_traction(n[:, 1] < -0.5, (-2e5, 0, 0))
    return m


def tet_scene(rng: np.random.Generator) -> ffdem.Model:
    """Distorted tetrahedra (full inertia tensors): fixed base, eccentric force, prescribed top."""
    g = ffdem.box_grid((2, 2, 2), 1.0)
    pts = np.array(g.mesh_points) + rng.uniform(-0.12, 0.12, (len(g.mesh_points), 3))
    s = ffdem.from_meshio(meshio.Mesh(pts, [("tetra", hex_to_tets(pts, g.mesh_cells[0][1]))]))
    m = ffdem.Model(s, ffdem.Elastic(2e9, 1e9))
    z = s.centroids[:, 2]
    m.fix(z < np.sort(z)[4])
    top = np.argsort(z)[-3:]
    m.prescribe(top[:1], (1e-4, 0.0, -2e-4))
    m.add_force(top[1:], (3e5, -1e5, -2e5), point=s.centroids[top[1:]] + 0.1)
    return m


SCENES = {"cantilever": cantilever, "floating cube": floating_cube, "tetrahedra": tet_scene}


@pytest.mark.parametrize("name", sorted(SCENES))
def test_elastic_explicit_matches_direct(name, rng):
    model = SCENES[name](rng) if name == "tetrahedra" else SCENES[name]()
    ref = ffdem.solve(model, method="direct")
    res = ffdem.solve(model, method="explicit", tol=1e-11)
    assert res.converged and res.info["ratio_local"] <= 1e-11
    assert rel(res.displacement, ref.displacement) < 1e-6
    # Rotations times the model size, against the displacement scale (a rotation-free
    # reference would make a relative rotation error meaningless).
    L = model.system.length_scale
    assert np.linalg.norm(res.rotation - ref.rotation) * L < 1e-6 * np.linalg.norm(ref.displacement)
    assert rel(res.stress, ref.stress) < 1e-6


def test_density_scaling_and_point_forces_give_the_same_answer():
    model = cantilever()
    ref = ffdem.solve(model, method="direct")
    scaled = ffdem.solve(model, method="explicit", tol=1e-11, density_scaling=True)
    points = ffdem.solve(model, method="explicit", tol=1e-11, internal="points", ratio="mean")
    assert scaled.info["dt"] == 1.0 and scaled.iterations < points.iterations
    assert rel(scaled.displacement, ref.displacement) < 1e-6
    assert rel(points.displacement, ref.displacement) < 1e-6


def test_gershgorin_bounds_the_true_highest_frequency(rng):
    model = tet_scene(rng)
    s = model.system
    K, _ = global_K(model)
    mp = mass_properties(s)
    rho = rng.uniform(2000, 3000, s.n_blocks)
    mass = physical_mass(rho, s.volumes, mp.inertia)
    M = np.zeros((s.n_dofs, s.n_dofs))
    for b in range(s.n_blocks):
        M[6 * b : 6 * b + 3, 6 * b : 6 * b + 3] = np.diag(mass.translational[b])
        M[6 * b + 3 : 6 * b + 6, 6 * b + 3 : 6 * b + 6] = mass.rotational[b]
    w2 = scipy.linalg.eigh(K.toarray(), M, eigvals_only=True)
    from ffdem.assembly import contact_stiffness, face_frame_D, stiffness_pattern

    kn, ks = model.spring_stiffness()
    Kb = stiffness_pattern(s).fill(contact_stiffness(s, face_frame_D(s.contacts.normals, kn, ks)))
    bound = gershgorin_omega_max(Kb, mass)
    true = float(np.sqrt(w2.max()))
    assert true <= bound < 3.0 * true


def test_heavy_damping_does_not_make_the_run_diverge():
    # α close to 1 scales the force by up to 1.95; the √(1+α) in the step keeps it stable.
    model = cantilever()
    ref = ffdem.solve(model)
    res = ffdem.solve(model, method="explicit", tol=1e-9, damping=0.95, max_steps=50_000)
    assert rel(res.displacement, ref.displacement) < 1e-5


def test_too_large_a_step_diverges_with_a_solver_error(monkeypatch):
    monkeypatch.setattr(explicit_mod, "stable_step", lambda w, a, s: 3.0 * 2.0 / w)
    with pytest.raises(ffdem.SolverError, match="diverged") as exc:
        ffdem.solve(cantilever(), method="explicit", tol=1e-9, check_every=50)
    assert exc.value.result is not None and np.all(np.isfinite(exc.value.result.displacement))


def test_step_cap_raises_convergence_error_with_last_state():
    model = cantilever()
    with pytest.raises(ffdem.ConvergenceError, match="max_steps=40") as exc:
        ffdem.solve(model, method="explicit", tol=1e-12, max_steps=40)
    r = exc.value.result
    assert not r.converged and r.iterations == 40 and r.load_factor == 1.0
    assert np.abs(r.displacement).max() > 0


def test_callback_stages_and_history():
    model = cantilever()
    seen = []
    res = ffdem.solve(model, method="explicit", steps=2, tol=1e-9, callback=seen.append)
    assert [h["load_factor"] for h in res.history] == [0.5, 1.0]
    assert sum(h["iterations"] for h in res.history) == res.iterations
    assert seen[0]["step"] == 0 and seen[-1]["ratio_local"] <= 1e-9
    assert {"time", "dofs", "load_factor", "ratio_mean"} <= set(seen[-1])
    assert rel(res.displacement, ffdem.solve(model).displacement) < 1e-5


def three_stack(bottom_law, h: float = 1.0) -> ffdem.Model:
    """Blocks 0, 1, 2 (1 × 1 × h m) stacked in z: 0 fixed, 2 prescribed; ``bottom_law``
    between 0 and 1."""
    s = ffdem.box_grid((1, 1, 3), (1.0, 1.0, h))
    m = ffdem.Model(s, ffdem.Elastic(1e9, 5e8))
    m.set_law(np.flatnonzero(s.contacts.centroids[:, 2] < 1.5 * h), bottom_law)
    m.fix([0])
    return m


def test_mohr_coulomb_sliding_reaction_is_friction_times_normal_force():
    # Block 2 is pushed down by w and sideways by d ≫ the elastic slip limit, so the
    # frictional joint under block 1 slides at every point: Rx = tan φ · |Rz| exactly.
    # The blocks are flat (h = 0.25 m) so that the couple of the two shear forces
    # (Rx h) keeps the resultant within the middle third of the joint: no point of
    # it opens (with cubes the heel opens, and the springs are no longer in series).
    phi = 30.0
    m = three_stack(ffdem.MohrCoulomb(1e9, 5e8, friction_angle=phi), h=0.25)
    m.prescribe([2], (1e-3, 0.0, -1e-4), rotation=(0, 0, 0))
    res = ffdem.solve(m, method="explicit", tol=1e-8)
    R = res.info["reactions"][2]
    # The issue asks for 1 %; the smooth default ramp gives about 1e-5 (measured).
    assert abs(R[0] / (-R[2] * np.tan(np.radians(phi))) - 1) < 1e-3
    assert np.isclose(-R[2], 1e9 * 1e-4 / 2, rtol=1e-6)  # two equal springs in series
    assert res.contact_state.tolist() == [1, 0]  # the frictional joint slipped


def test_no_tension_joint_opens_and_carries_nothing():
    m = three_stack(ffdem.NoTension(1e9, 5e8))
    m.prescribe([2], (0.0, 0.0, 2e-4), rotation=(0, 0, 0))
    res = ffdem.solve(m, method="explicit", tol=1e-9)
    np.testing.assert_allclose(res.displacement[1], [0, 0, 2e-4], atol=1e-12)
    assert np.abs(res.info["reactions"][2]).max() < 1e-6 * 1e9 * 2e-4
    assert res.contact_state.tolist() == [2, 0]


@pytest.mark.parametrize(
    "options, match",
    [
        (
            {"densty": 1.0},
            "unknown options for method='explicit' \\['densty'\\]; did you mean 'density'",
        ),
        ({"density": -5.0}, "density of block 0"),
        ({"density": np.ones(3)}, "shape \\(24,\\)"),
        ({"density": "heavy"}, "density"),
        ({"damping": 1.0}, "damping"),
        ({"safety": 0.0}, "safety"),
        ({"ratio": "max"}, "ratio"),
        ({"max_steps": 0}, "max_steps"),
        ({"internal": "sparse"}, "internal"),
        ({"callback": 3}, "callback"),
    ],
)
def test_bad_options_name_the_option(options, match):
    with pytest.raises(ffdem.InputError, match=match):
        ffdem.solve(cantilever(), method="explicit", **options)


@pytest.mark.parametrize("phi, slides", [(40.0, False), (20.0, True)])
def test_block_on_an_incline(phi, slides):
    # A flat block (1 × 1 × 0.25 m) on a fixed one, gravity tilted by β = 30°: it sticks
    # (elastic closed form) when φ > β and has no static equilibrium when φ < β. The block
    # is flat so that the tilting moment of the shear leaves every face point, the
    # edge points of the face rule included, inside the friction cone: the normal
    # traction at the edge is σ0 (1 − 3 tan β h / b) = 0.83 σ0 for h = 0.1 m, and
    # tan β / 0.83 = 0.70 < tan 40° = 0.84 (at h = 0.25 m: 0.57 σ0 and 1.02, so the
    # edge points would slip locally and the elastic closed form would not hold).
    h = 0.1
    s = ffdem.box_grid((1, 1, 2), (1.0, 1.0, h))
    kn, ks, rho, beta = 1e9, 5e8, 2500.0, np.radians(30.0)
    m = ffdem.Model(s, ffdem.MohrCoulomb(kn, ks, friction_angle=phi))
    m.fix([0])
    g = 9.81 * np.array([np.sin(beta), 0.0, -np.cos(beta)])
    m.add_gravity(rho, g=g)
    if slides:
        with pytest.raises(ffdem.ConvergenceError, match="max_steps=1500") as exc:
            ffdem.solve(m, method="explicit", tol=1e-8, max_steps=1500, ramp_steps=500)
        assert exc.value.result.contact_state[0] == 1  # still slipping
        return
    res = ffdem.solve(m, method="explicit", tol=1e-10)
    W = rho * 9.81 * h  # weight of the block on its 1 m² face
    # The shear acts at the face, below the centroid, so the block also tilts; the
    # face-centre displacement is the closed form u = (W sin β / ks, 0, −W cos β / kn).
    face_u = res.displacement[1] + np.cross(res.rotation[1], [0.0, 0.0, -h / 2])
    np.testing.assert_allclose(
        face_u, [W * np.sin(beta) / ks, 0.0, -W * np.cos(beta) / kn], rtol=1e-6, atol=1e-15
    )
    assert res.contact_state[0] == 0


@pytest.mark.parametrize(
    "law, tol",
    [
        (ffdem.MohrCoulomb(1e9, 5e8, friction_angle=30.0), 1e-4),  # measured 8e-6
        (ffdem.NoTension(1e9, 5e8), 1e-6),  # measured 8e-10
    ],
    ids=["mohr-coulomb", "no-tension"],
)
def test_nonlinear_explicit_matches_newton(law, tol):
    # A 3 × 3 × 2 layer on a fixed base, pressed from above and pushed sideways at one
    # end: the top layer's y-contacts open and three x-contacts slip under friction.
    s = ffdem.box_grid((3, 3, 2), 1.0)
    m = ffdem.Model(s, law)
    bottom = s.centroids[:, 2] < 1
    m.fix(bottom)
    m.add_traction(s.boundary.normals[:, 2] > 0.5, (0.0, 0.0, -1e5))
    m.add_force(~bottom & (s.centroids[:, 0] < 1), (5e4, 0, 0))
    newton = ffdem.solve(m, steps=10)
    res = ffdem.solve(m, method="explicit", tol=1e-9)
    assert rel(res.displacement, newton.displacement) < tol
    # States are compared only where Newton's state is not on its threshold: a contact
    # whose largest opening is 0 to rounding (a no-tension joint that just touches) may
    # read open on one CPU and closed on another (it did: contact 22 on an AMD EPYC).
    c = s.contacts
    d_n = np.einsum("qi,qi->q", relative_displacement(s, newton.dofs), c.normals[c.qp_face])
    opening = np.maximum.reduceat(d_n, c.qp_offsets[:-1])  # > 0: open, < 0: pressed
    band = 1e-9 * np.abs(newton.displacement).max()
    both_fixed = bottom[c.pairs].all(axis=1)  # never move: closed on any CPU
    decided = (np.abs(opening) > band) | both_fixed
    # Six are on it: the top layer's y-contacts carry no normal stress at all (nothing
    # confines the layer along y), so they are open with zero gap. There both solves
    # must agree that the joint carries nothing; elsewhere the states must agree.
    assert decided.sum() >= c.n_contacts - 6
    np.testing.assert_array_equal(res.contact_state[decided] > 0, newton.contact_state[decided] > 0)
    for r in (res, newton):
        assert np.abs(r.contact_normal_stress[~decided]).max(initial=0.0) < 1e-6 * 1e5


def test_no_tension_column_under_eccentric_load():
    # ffdem/validation/nonlinear.py case 2: load P at e = b/4 on a column of 3 cubes on a
    # no-tension base. Every joint keeps contact over a = 3 (b/2 − e) and turns by
    # θ = 2 P / (kn b a²). With 12 × 12 points per face the discrete answer is 0.5 % off
    # the continuous closed form (2 % at 8 × 8, 0.08 % at 16 × 16, measured).
    b, P, kn, e = 1.0, 1e5, 1e9, 0.25
    s = ffdem.box_grid((1, 1, 4), b, face_points=12)
    m = ffdem.Model(s, ffdem.NoTension(kn=kn, ks=kn))
    m.fix([0])
    m.add_force([3], (0.0, 0.0, -P), point=s.centroids[3] + np.array([e, 0.0, b / 2]))
    res = ffdem.solve(m, method="explicit", tol=1e-9)
    theta = 2 * P / (kn * b * (3 * (b / 2 - e)) ** 2)
    turn = np.abs(np.diff(res.rotation[:, 1]))
    np.testing.assert_allclose(turn, theta, rtol=0.01)


def test_direct_shear_residual_strength():
    # ffdem/validation/nonlinear.py case 3: a joint under σ sheared past its peak carries the
    # residual τ_r = c_r + σ tan φ (here c_r = 0), whatever the path to it.
    sigma, phi = 1e5, 35.0
    s = ffdem.box_grid((1, 1, 2), 1.0)
    law = ffdem.MohrCoulomb(
        kn=1e10, ks=1e9, friction_angle=phi, cohesion=5e4, tensile_strength=5e4, dilation_angle=5.0
    )
    m = ffdem.Model(s, law)
    m.fix([0])
    m.fix([1], ["uy", "rx", "ry", "rz"])
    m.add_force([1], (0.0, 0.0, -sigma))
    m.prescribe([1], (2e-3, 0.0, 0.0), dofs=["ux"])
    res = ffdem.solve(m, method="explicit", tol=1e-9)
    shear = res.info["reactions"][1, 0]  # what the driving support must push
    assert abs(shear / (sigma * np.tan(np.radians(phi))) - 1) < 0.01
    assert res.contact_state[0] == 1
