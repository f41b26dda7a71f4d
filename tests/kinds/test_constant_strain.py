"""Deformable (constant-strain) blocks: patch tests, closed forms and the solve paths.

Each test states why it would fail if the 12-DOF kinematics, the strain
stiffness, the bonding calibration or a solve path were wrong.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import ffdem
from ffdem.assembly import contact_stiffness, face_frame_D, stiffness_pattern
from ffdem.assembly import deformable as dfm
from ffdem.assembly.stress import block_stress
from ffdem.laws.continuum import bonding_calibration, isotropic_C

E, NU, H = 3.0e10, 0.25, 1.0


def _uniaxial(model: ffdem.Model, sigma: float) -> None:
    """Traction σ along x on both x faces (a floating, self-equilibrated model)."""
    b = model.system.boundary
    model.add_traction(b.normals[:, 0] < -0.5, [-sigma, 0.0, 0.0])
    model.add_traction(b.normals[:, 0] > 0.5, [sigma, 0.0, 0.0])


def _gradient(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Least-squares displacement gradient (3, 3) of centroid displacements."""
    A = np.c_[x, np.ones(len(x))]
    return np.linalg.lstsq(A, u, rcond=None)[0][:3].T


@pytest.mark.parametrize("method", ["direct", "amg"])
def test_uniaxial_patch_block_strain(method):
    """Blocks with their own (E, ν) under uniaxial stress strain exactly as the continuum.

    The strain DOFs see only the face tractions of the block; C must be the
    isotropic matrix with engineering shears, and the strain loads of the
    boundary tractions must enter, or the lateral strain −νσ/E is missed.
    """
    s = ffdem.box_grid((4, 3, 3), H)
    m = ffdem.Model(s, ffdem.Elastic(1e11, 1e11))
    m.set_deformable(E=E, nu=NU)
    sig = -2.0e6
    _uniaxial(m, sig)
    r = ffdem.solve(m, method=method, tol=1e-12)
    assert r.strain is not None
    np.testing.assert_allclose(r.strain[:, 0, 0], sig / E, rtol=1e-10)
    np.testing.assert_allclose(r.strain[:, 1, 1], -NU * sig / E, rtol=1e-10)
    np.testing.assert_allclose(r.strain[:, 2, 2], -NU * sig / E, rtol=1e-10)
    np.testing.assert_allclose(r.stress[:, 0, 0], sig, rtol=1e-10)
    assert np.abs(r.stress[:, 1:, 1:]).max() < 1e-9 * abs(sig)


@pytest.mark.parametrize("method", ["direct", "amg"])
def test_uniaxial_patch_continuum_calibration(method):
    """Blocks and bonding springs from from_continuum represent (E, ν) exactly on a grid.

    The centroid displacements (blocks and joints in series) must give
    ε_xx = σ/E and the lateral strain −νσ/E to 1e-10: a wrong E_b, ν_b or
    k_n in the calibration changes one of them.
    """
    s = ffdem.box_grid((5, 3, 4), H)
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(E, NU, H))
    m.set_deformable()
    sig = -1.0e6
    _uniaxial(m, sig)
    r = ffdem.solve(m, method=method, tol=1e-13)
    G = _gradient(s.centroids, r.displacement)
    np.testing.assert_allclose(G[0, 0], sig / E, rtol=1e-10)
    np.testing.assert_allclose([G[1, 1], G[2, 2]], -NU * sig / E, rtol=1e-10)


def test_simple_shear_continuum_calibration():
    """Simple shear of the calibrated lattice gives G = E / (2(1 + ν)) (the k_s formula).

    Shear tractions τ on the x and y faces; γ_xy from the centroid
    displacements must be τ/G, which holds only with
    1/G = 1/G_b + 2/(k_s h).
    """
    s = ffdem.box_grid((4, 4, 3), H)
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(E, NU, H))
    m.set_deformable()
    tau = 1.0e6
    b = s.boundary
    for axis, along in ((0, 1), (1, 0)):
        for sign in (-1.0, 1.0):
            t = np.zeros(3)
            t[along] = sign * tau
            m.add_traction(sign * b.normals[:, axis] > 0.5, t)
    r = ffdem.solve(m, method="direct", tol=1e-13)
    Gr = _gradient(s.centroids, r.displacement)
    G = E / (2 * (1 + NU))
    np.testing.assert_allclose(Gr[0, 1] + Gr[1, 0], tau / G, rtol=1e-10)


def test_confined_column_under_gravity():
    """A laterally confined column under its weight has σ_h/σ_v = ν/(1 − ν).

    Confinement holds every block's lateral translation, rotations and
    lateral strains (εxx, εyy, γxy) at zero; the vertical strain then makes
    σ_h = λ ε_zz and σ_v = (λ + 2μ) ε_zz: the ratio tests the Poisson
    coupling C₁₂ of the blocks, and σ_v the weight carried through the joints.
    """
    nz, rho, g = 8, 2500.0, 9.81
    s = ffdem.box_grid((3, 3, nz), H)
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(E, 0.0, H))
    m.set_deformable(E=E, nu=NU)
    allb = np.arange(s.n_blocks)
    m.fix(allb, ["ux", "uy", "rx", "ry", "rz", "exx", "eyy", "gxy"])
    m.fix(s.centroids[:, 2] < H, ["uz"])
    m.add_gravity(rho, (0.0, 0.0, -g))
    r = ffdem.solve(m, method="direct", tol=1e-12)
    sv = r.stress[:, 2, 2]
    upper = s.centroids[:, 2] > H  # the fixed bottom layer carries its reaction at the centroid
    ratio = r.stress[upper, 0, 0] / sv[upper]
    np.testing.assert_allclose(ratio, NU / (1 - NU), rtol=1e-8)
    np.testing.assert_allclose(r.stress[upper, 1, 1] / sv[upper], NU / (1 - NU), rtol=1e-8)
    # Joints carry the weight above: a block's mean σ_v is that at its centroid depth.
    depth = nz * H - s.centroids[upper, 2]
    np.testing.assert_allclose(sv[upper], -rho * g * depth, rtol=1e-8)


def _mixed_model() -> ffdem.Model:
    s = ffdem.box_grid((4, 3, 3), (1.0, 1.2, 0.9))
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(3e9, 0.3, 1.0))
    m.set_deformable(s.centroids[:, 0] > 1.5, E=2e9, nu=0.3)
    return m


def test_rigid_motion_of_mixed_model_is_force_free():
    """A rigid motion of a mixed rigid/deformable model gives zero force.

    The rigid mode u = a + ω × (x − x₀), θ = ω, e = 0 must be in the null space
    of K (the E(r) block must not couple rotation into strain, and the sign of
    −[r]× must match the rigid kinematics), both through the assembled K and
    through the matrix-free point tractions.
    """
    m = _mixed_model()
    s = m.system
    rng = np.random.default_rng(0)
    a, w = rng.normal(size=3) * 1e-3, rng.normal(size=3) * 1e-3
    q = np.zeros((s.n_blocks, 12))
    q[:, :3] = a + np.cross(w, s.centroids - 1.3)
    q[:, 3:6] = w
    kn, ks = m.spring_stiffness()
    D = face_frame_D(s.contacts.normals, kn, ks)
    from ffdem.analyses.dofs import block_elasticity

    K = dfm.assemble(s, D, block_elasticity(m))
    Kq = K @ q.ravel()
    scale = abs(K).max() * np.abs(q).max()
    assert np.abs(Kq).max() < 1e-12 * scale
    f = dfm.gather_point_forces(s, dfm.elastic_tractions(s, q, D))
    assert np.abs(f).max() < 1e-12 * scale


def test_deformable_K_restricted_to_rigid_dofs_is_rigid_K():
    """The 12-DOF stiffness restricted to (u, θ) equals the rigid-block K (gold reference).

    The rigid path's fast, moment-based contact stiffness and the deformable
    path's point quadrature must agree on the rigid DOFs, and a strain
    perturbation of one block must cost ½ V eᵀ C e plus joint energy.
    """
    m = _mixed_model()
    s = m.system
    kn, ks = m.spring_stiffness()
    D = face_frame_D(s.contacts.normals, kn, ks)
    from ffdem.analyses.dofs import block_elasticity

    K12 = dfm.assemble(s, D, block_elasticity(m)).toarray()
    pat = stiffness_pattern(s)
    K6 = pat.fill(contact_stiffness(s, D)).toarray()
    rig = (12 * np.arange(s.n_blocks)[:, None] + np.arange(6)).ravel()
    np.testing.assert_allclose(K12[np.ix_(rig, rig)], K6, atol=1e-9 * np.abs(K6).max())
    # Block strain stiffness without joints: V C on the strain DOFs.
    Kb = dfm.assemble(s, np.zeros_like(D), block_elasticity(m)).toarray()
    i = int(np.flatnonzero(m.deformable)[0])
    e = slice(12 * i + 6, 12 * i + 12)
    np.testing.assert_allclose(Kb[e, e], s.volumes[i] * isotropic_C(2e9, 0.3), rtol=1e-14)


def test_amg_matches_direct_on_mixed_model_and_stress_is_love_weber():
    """AMG and direct agree on a supported mixed model; C:ε equals Love–Weber.

    At equilibrium the strain equations say V C e = Σ sym(r ⊗ t) of the block's
    tractions, so the deformable blocks' C:ε must equal their Love–Weber
    stress; a wrong strain load or traction gather breaks that.
    """
    m = _mixed_model()
    s = m.system
    m.fix(s.centroids[:, 2] < 0.5)
    rng = np.random.default_rng(1)
    m.add_force(
        np.arange(s.n_blocks), rng.normal(size=(s.n_blocks, 3)) * 1e4, point=s.centroids + 0.2
    )
    rd = ffdem.solve(m, method="direct", tol=1e-12)
    ra = ffdem.solve(m, method="amg", tol=1e-12)
    scale = np.abs(rd.displacement).max()
    np.testing.assert_allclose(ra.displacement, rd.displacement, atol=1e-9 * scale)
    np.testing.assert_allclose(ra.strain, rd.strain, atol=1e-9 * np.abs(rd.strain).max())
    kn, ks = m.spring_stiffness()
    D = face_frame_D(s.contacts.normals, kn, ks)
    q = np.zeros((s.n_blocks, 12))
    q[:, :3], q[:, 3:6] = rd.displacement, rd.rotation
    from ffdem.laws.continuum import tensor_to_voigt

    ev = tensor_to_voigt(rd.strain)
    ev[:, 3:] *= 2.0
    q[:, 6:] = ev
    lw = block_stress(s, dfm.elastic_tractions(s, q, D), m.load_dyads)
    d = m.deformable
    np.testing.assert_allclose(rd.stress[d], lw[d], atol=1e-8 * np.abs(lw[d]).max())
    assert np.abs(rd.strain[~d]).max() == 0.0


def test_seed_case_amg_iterations():
    """AMG-CG on the deformable seed case (15³, traction BCs) converges to 1e-8 in ≤ 20.

    Iteration counts are deterministic; the near-nullspace is the 6 rigid
    modes per block with zero strain components.
    """
    from ffdem.validation import boussinesq as bq

    case = bq.Case(n=15, nu=0.3, deformable=True)
    m = bq.build_model(case)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = ffdem.solve(m, method="amg", tol=1e-8)
    rd = ffdem.solve(m, method="direct", tol=1e-8)
    assert r.iterations <= 20
    scale = np.abs(rd.displacement).max()
    np.testing.assert_allclose(r.displacement, rd.displacement, atol=1e-6 * scale)


def test_rigid_model_has_no_strain():
    """A model without set_deformable keeps the 6-DOF path: no strain field."""
    s = ffdem.box_grid((2, 2, 2), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    m.fix(s.centroids[:, 2] < 0.6)
    m.add_gravity(2000.0)
    r = ffdem.solve(m, method="direct")
    assert r.strain is None
    assert r.info["n_dofs"] == 6 * s.n_blocks


def test_calibration_formulas():
    """E_b, ν_b, k_s from the series relations; α ≤ 1/(1 − 2ν) is refused."""
    cal = bonding_calibration(E, NU, 2.0, alpha=4.0)
    assert cal.kn == pytest.approx(4.0 * E / 2.0)
    assert 1 / E == pytest.approx(1 / cal.E_b + 1 / (cal.kn * 2.0))
    assert NU / E == pytest.approx(cal.nu_b / cal.E_b)
    G, Gb = E / (2 * (1 + NU)), cal.E_b / (2 * (1 + cal.nu_b))
    assert 1 / G == pytest.approx(1 / Gb + 2 / (cal.ks * 2.0))
    with pytest.raises(ffdem.InputError, match="alpha"):
        bonding_calibration(E, 0.3, 1.0, alpha=2.0)


def test_nonlinear_deformable_raises_and_bad_inputs():
    """Nonlinear joints on deformable blocks solve by Newton and by dynamic relaxation (the
    one explicit driver, on the 12-DOF layout), to the same state; half-given moduli:
    InputError."""
    s = ffdem.box_grid((2, 2, 2), 1.0)
    m = ffdem.Model(s, ffdem.MohrCoulomb(1e9, 1e9, 30.0))
    m.set_deformable(E=1e9, nu=0.2)
    m.fix(s.centroids[:, 2] < 0.6)
    m.add_gravity(2000.0)
    r = ffdem.solve(m)  # Mohr–Coulomb joints on deformable blocks: the Newton path
    assert r.converged and r.strain is not None
    ex = ffdem.solve(m, method="explicit", tol=1e-7)
    assert ex.strain is not None
    scale = np.abs(r.displacement).max()
    np.testing.assert_allclose(ex.displacement, r.displacement, atol=1e-4 * scale)
    with pytest.raises(ffdem.InputError, match="both E and nu"):
        m.set_deformable(E=1e9)
    with pytest.raises(ffdem.InputError, match="from_continuum"):
        m.set_deformable()
    with pytest.raises(ffdem.InputError, match="nu"):
        m.set_deformable(E=1e9, nu=0.5)


def test_validation_script_coarse():
    """The deformable seed ladder runs at coarse size and converges over the fixed region.

    At ν = 0.3 its displacement error must also be far below the rigid lattice's at
    the same size (the rigid lattice has no Poisson effect: ≈ 24 % at any size).
    """
    from ffdem.validation import boussinesq as bq
    from ffdem.validation import deformable

    out = deformable.ladder([7, 9], nu=0.3, method="direct")
    fixed = [r["fixed_displacement"] for r in out["rows"]]
    assert fixed[1] < fixed[0]
    assert out["order"]["displacement"] > 0.8
    rigid = bq.run(bq.Case(n=9, nu=0.3), solver="direct").metrics["errors"]["displacement"]["l2"]
    assert out["rows"][1]["displacement"] < 100 * rigid / 5
    assert deformable.main(["--n", "7"]) == 0
    assert deformable.main(["--n", "7", "--alphas", "3"]) == 0
    # Conditioning worsens towards the incompressible block limit α → α_min = 2.5.
    assert deformable.condition_number(5, alpha=2.51) > deformable.condition_number(5, alpha=3.0)


def _insitu_column(deform: bool = True):
    """3 × 3 × 6 column: a fixed rigid base layer, confined blocks above, under gravity."""
    nz, rho, g = 6, 2500.0, 9.81
    s = ffdem.box_grid((3, 3, nz), H)
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(E, NU, H))
    x = s.centroids
    upper = x[:, 2] > H
    if deform:
        m.set_deformable(upper, E=E, nu=NU)
    m.fix(~upper)
    # Walls at the centroids: lateral strains and shears held (a side face with σ_h(z)
    # would otherwise load γyz, γxz that no wall traction balances).
    lateral = ["ux", "uy", "rx", "ry", "rz"] + (
        ["exx", "eyy", "gxy", "gyz", "gxz"] if deform else []
    )
    m.fix(upper, lateral)
    m.add_gravity(rho, (0.0, 0.0, -g))
    k0 = NU / (1 - NU)

    def sigma(p, scale=1.0):
        sz = scale * rho * g * (p[:, 2] - nz * H)
        out = np.zeros((len(p), 3, 3))
        out[:, 2, 2] = sz
        out[:, 0, 0] = out[:, 1, 1] = k0 * sz
        return out

    return m, sigma, upper


def test_initial_stress_in_equilibrium_needs_no_displacement():
    """A balanced in-situ state (σ_v = ρ g z, σ_h = K0 σ_v) gives zero displacement.

    Its joint tractions σ·n and the deformable blocks' σ₀ balance gravity
    exactly (linear σ, exact face quadrature), so the solve from that state
    must move nothing and report σ₀ as block stress and σ_n on the joints.
    """
    m, sigma, upper = _insitu_column()
    m.set_initial_stress(sigma)
    r = ffdem.solve(m, method="direct", tol=1e-12)
    assert np.abs(r.displacement).max() < 1e-15
    s0 = sigma(m.system.centroids)
    np.testing.assert_allclose(r.stress[upper], s0[upper], atol=1e-8 * np.abs(s0).max())
    c = m.system.contacts
    vertical = np.abs(c.normals[:, 2]) > 0.5
    expect = sigma(c.centroids)[vertical, 2, 2]
    np.testing.assert_allclose(r.contact_normal_stress[vertical], expect, rtol=1e-12)


def test_initial_stress_then_push_superposes():
    """A push from the in-situ state equals the push alone added to that state.

    The solve from the state is K Δq = F − F₀; with F₀ balancing gravity, the
    displacement must equal a push-only solve and the stress σ₀ + Δσ.
    """
    m, sigma, upper = _insitu_column()
    m.set_initial_stress(sigma)
    top = int(np.argmax(m.system.centroids[:, 2]))
    m.add_force([top], (0.0, 0.0, -1e5), point=m.system.centroids[top] + [0.2, 0.1, 0.5])
    r = ffdem.solve(m, method="direct", tol=1e-12)
    p, _, _ = _insitu_column()
    p.clear_loads()
    p.add_force([top], (0.0, 0.0, -1e5), point=p.system.centroids[top] + [0.2, 0.1, 0.5])
    rp = ffdem.solve(p, method="direct", tol=1e-12)
    np.testing.assert_allclose(
        r.displacement, rp.displacement, atol=1e-9 * np.abs(rp.displacement).max()
    )
    s0 = sigma(m.system.centroids)
    np.testing.assert_allclose(
        r.stress[upper], s0[upper] + rp.stress[upper], atol=1e-8 * np.abs(s0).max()
    )
    ra = ffdem.solve(m, method="amg", tol=1e-12)
    np.testing.assert_allclose(
        ra.displacement, r.displacement, atol=1e-8 * np.abs(r.displacement).max()
    )


def test_unbalanced_initial_stress_raises_with_net_force():
    """An in-situ σ_v of the wrong density does not balance gravity: InputError, net force."""
    m, sigma, _ = _insitu_column()
    m.set_initial_stress(lambda p: sigma(p, scale=2.0))
    with pytest.raises(ffdem.InputError, match="net unbalanced force"):
        ffdem.solve(m, method="direct")
    m, sigma, _ = _insitu_column()
    with pytest.raises(ffdem.InputError, match="symmetric"):
        m.set_initial_stress(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    with pytest.raises(ffdem.InputError, match=r"\(3, 3\)"):
        m.set_initial_stress(np.zeros(3))


def test_initial_stress_on_rigid_blocks_and_unsupported_paths():
    """Rigid blocks take the in-situ joint tractions too (elastic joints here).

    (PETSc solves it: tests/parallel/test_petsc_deformable.py.)
    """
    m, sigma, _ = _insitu_column(deform=False)
    m.set_initial_stress(sigma)
    r = ffdem.solve(m, method="direct", tol=1e-12)
    assert np.abs(r.displacement).max() < 1e-15
    c = m.system.contacts
    vertical = np.abs(c.normals[:, 2]) > 0.5
    np.testing.assert_allclose(
        r.contact_normal_stress[vertical], sigma(c.centroids)[vertical, 2, 2], rtol=1e-12
    )
    with pytest.raises(ffdem.InputError, match="before set_initial_stress"):
        m.set_deformable(E=E, nu=NU)


def test_direct_explicit_call_and_method_pairs():
    """solve_explicit called directly refuses deformable models; typed solver options reach
    the deformable AMG (an iteration cap of 1 must fail) and a passed solver is used."""
    from ffdem.analyses.explicit import solve_explicit
    from ffdem.solvers.amg_deformable import DeformableAMGSolver

    m = _mixed_model()
    m.fix(m.system.centroids[:, 2] < 0.5)
    m.add_gravity(2000.0)
    rx = solve_explicit(m, tol=1e-9)  # routed to the deformable relaxation
    rd0 = ffdem.solve(m, method="direct", tol=1e-12)
    np.testing.assert_allclose(
        rx.displacement, rd0.displacement, atol=1e-6 * np.abs(rd0.displacement).max()
    )
    with pytest.raises(ffdem.ConvergenceError):
        ffdem.solve(m, method=("amg", {"maxiter": 1, "amg": {"max_coarse": 4}}), tol=1e-12)
    solver = DeformableAMGSolver(tol=1e-10, max_coarse=4)
    r = ffdem.solve(m, method="auto", solver=solver, tol=1e-10)
    assert r.info["method"] == "amg" and r.iterations > 1
    rd = ffdem.solve(m, method="direct", tol=1e-10)
    np.testing.assert_allclose(
        r.displacement, rd.displacement, atol=1e-7 * np.abs(rd.displacement).max()
    )


def test_assembled_K_matches_matrix_free_tractions():
    """K q equals the matrix-free internal force for random 12-DOF states (gold reference).

    The assembled 24 × 24 contact matrices (B built per point, reduced per face,
    added into the 12 × 12 block slots) and the point tractions D δ gathered
    through Bᵀ are two independent evaluations; V C e adds on the strain rows.
    """
    m = _mixed_model()
    s = m.system
    rng = np.random.default_rng(5)
    q = rng.normal(size=(s.n_blocks, 12))
    kn, ks = m.spring_stiffness()
    D = face_frame_D(s.contacts.normals, kn, ks)
    from ffdem.analyses.dofs import block_elasticity

    C = block_elasticity(m)
    Kq = (dfm.assemble(s, D, C) @ q.ravel()).reshape(-1, 12)
    f = dfm.gather_point_forces(s, dfm.elastic_tractions(s, q, D))
    f[:, 6:] += s.volumes[:, None] * np.einsum("nij,nj->ni", C, q[:, 6:])
    np.testing.assert_allclose(Kq, f, atol=1e-10 * np.abs(f).max())


def test_staged_initial_refused_for_deformable():
    """``initial=`` (staged loading) is not silently ignored on the deformable path."""
    m = _mixed_model()
    m.fix(m.system.centroids[:, 2] < 0.5)
    m.add_gravity(2000.0)
    r = ffdem.solve(m, method="direct")
    with pytest.raises(ffdem.InputError, match="initial="):
        ffdem.solve(m, method="direct", initial=r)


def test_explicit_matches_direct_on_deformable_models():
    """Dynamic relaxation with density-scaled strain masses reaches the direct answer.

    The masses are fictitious, so the static state must be the direct solve's
    (to the relaxation tolerance), strains included; a wrong strain mass or an
    unstable step would diverge or stall (ConvergenceError with the last state).
    """
    m = _mixed_model()
    s = m.system
    m.fix(s.centroids[:, 2] < 0.5)
    rng = np.random.default_rng(2)
    m.add_force(np.arange(s.n_blocks), rng.normal(size=(s.n_blocks, 3)) * 1e4,
                point=s.centroids + 0.2)  # fmt: skip
    rd = ffdem.solve(m, method="direct", tol=1e-12)
    rx = ffdem.solve(m, method="explicit", tol=1e-10)
    assert rx.converged and rx.iterations > 10
    scale = np.abs(rd.displacement).max()
    np.testing.assert_allclose(rx.displacement, rd.displacement, atol=1e-7 * scale)
    np.testing.assert_allclose(rx.strain, rd.strain, atol=1e-7 * np.abs(rd.strain).max())
    with pytest.raises(ffdem.ConvergenceError) as err:
        ffdem.solve(m, method="explicit", tol=1e-10, max_steps=20)
    assert err.value.result is not None and not err.value.result.converged
    with pytest.raises(ffdem.InputError, match="density"):
        ffdem.solve(m, method="explicit", density=2000.0)
    # The in-situ column: relaxation from a balanced state moves nothing.
    c, sigma, _ = _insitu_column()
    c.set_initial_stress(sigma)
    rc = ffdem.solve(c, method="explicit", tol=1e-10)
    assert np.abs(rc.displacement).max() < 1e-15


def _incline(theta: float, deform: bool, c: float = 2e3, phi: float = 30.0):
    """A 2 × 2 × 0.5 m block on a fixed base under gravity tilted by θ (Mohr–Coulomb joint)."""
    s = ffdem.box_grid((1, 1, 2), (2.0, 2.0, 0.5))
    law = ffdem.MohrCoulomb(1e9, 1e9, phi, cohesion=c, tensile_strength=1e6,
                            residual_cohesion=c, residual_tensile_strength=1e6)  # fmt: skip
    m = ffdem.Model(s, law)
    if deform:
        m.set_deformable([1], E=1e9, nu=0.3)
    m.fix([0])
    t = np.radians(theta)
    m.add_gravity(np.array([0.0, 2500.0]), g=(9.81 * np.sin(t), 0.0, -9.81 * np.cos(t)))
    W = 2500.0 * s.volumes[1] * 9.81
    drive = np.sin(t) - np.cos(t) * np.tan(np.radians(phi))
    return m, c * 4.0 / (W * drive) if drive > 0 else np.inf


def test_newton_deformable_block_on_incline():
    """Mohr–Coulomb joint under a deformable block: Newton reaches the closed-form collapse.

    Below the friction angle the block holds (λ = 1) and the deformable
    result equals the rigid one in displacement of the centroid to the
    blocks' own compliance; above it the block slides at
    λ_c = c A / (W (sin θ − cos θ tan φ)), and the last converged λ must
    bracket λ_c from below within the step resolution.
    """
    m, _ = _incline(20.0, True)
    r = ffdem.solve(m, steps=2)
    assert r.load_factor == 1.0 and r.converged and r.strain is not None
    m, lam_c = _incline(40.0, True)
    with pytest.raises(ffdem.ConvergenceError) as err:
        ffdem.solve(m, steps=4, min_step=1e-4)
    lam = err.value.result.load_factor
    assert lam <= lam_c + 1e-9 and lam > lam_c - 2e-3 * 4, (lam, lam_c)
    # Elastic-regime agreement with the linear deformable solve.
    m, _ = _incline(10.0, True, c=1e6)
    rn = ffdem.solve(m, steps=1)
    m2 = ffdem.Model(m.system, ffdem.Elastic(1e9, 1e9))
    m2.set_deformable([1], E=1e9, nu=0.3)
    m2.fix([0])
    m2.add_loads_from(m)
    rl = ffdem.solve(m2, method="direct", tol=1e-12)
    np.testing.assert_allclose(rn.displacement, rl.displacement, rtol=1e-8, atol=1e-15)


def test_nonlinear_with_initial_stress_sees_the_total_traction():
    """Nonlinear joints with an in-situ stress: the yield check sees τ₀ (it was refused before).

    A uniform tension of 1 kPa across a no-tension joint cannot be held: the
    solve refuses it by name instead of missing τ₀ in the law. The same state
    in compression is held and moves nothing. (In-situ stress with nonlinear
    joints is tested in full in tests/analyses/test_insitu_nonlinear.py.)
    """
    s = ffdem.box_grid((1, 1, 2), 1.0)
    for sign in (1.0, -1.0):
        m = ffdem.Model(s, ffdem.NoTension(1e9, 1e9))
        m.fix([0])
        m.fix([1], ["ux", "uy", "rx", "ry", "rz"])
        sigma = np.zeros((3, 3))
        sigma[2, 2] = sign * 1e3
        m.add_force([1], (0.0, 0.0, sign * 1e3))  # what balances σ_zz on the top block
        m.set_initial_stress(sigma)
        if sign > 0:
            with pytest.raises(ffdem.InputError, match="in-situ stress exceeds"):
                ffdem.solve(m)
        else:
            r = ffdem.solve(m)
            assert np.abs(r.displacement).max() < 1e-15


def test_amg_hierarchy_is_reproducible_and_leaves_the_global_rng():
    """Two AMG solves of one deformable model give the same bits; numpy's global state is kept.

    Why: pyamg draws its spectral-radius start from numpy's legacy global
    generator. Unseeded, two runs of the 35³ validation case differed by 4e-11 in a session check
    (and the report's error metrics by 4e-8 between runs). The solver seeds it
    for the set-up and puts the caller's state back.
    """
    from ffdem.validation import boussinesq as bq

    np.random.seed(123)  # noqa: NPY002 - the caller's legacy global state
    expected = np.random.random(3)  # noqa: NPY002
    np.random.seed(123)  # noqa: NPY002
    case = bq.Case(n=9, nu=0.3, deformable=True)
    runs = []
    for _ in range(2):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            runs.append(ffdem.solve(bq.build_model(case), method="amg", tol=1e-8).displacement)
    assert np.array_equal(runs[0], runs[1])
    assert np.array_equal(np.random.random(3), expected)  # noqa: NPY002
