"""Exactness (patch) tests: what a face-spring lattice must reproduce to round-off."""

from __future__ import annotations

import meshio
import numpy as np
import pytest
from conftest import global_K, hex_to_tets

import ffdem
from ffdem.analyses import rigid_modes
from ffdem.assembly import internal_force

E, NU = 2.0e9, 0.25
G = E / (2 * (1 + NU))


def _rigid_q(system: ffdem.BlockSystem, rng: np.random.Generator) -> np.ndarray:
    T = rng.normal(size=3)
    R = rng.normal(size=3) * 1e-2
    x0 = rng.normal(size=3)
    return np.hstack(
        [T + np.cross(R, system.centroids - x0), np.broadcast_to(R, (system.n_blocks, 3))]
    )


@pytest.mark.parametrize("kind", ["grid", "tetra", "mixed"])
def test_rigid_motion_gives_zero_internal_force(kind: str, rng: np.random.Generator) -> None:
    """A rigid motion strains no spring, so F_int = 0 (relative 1e-12): kinematics check."""
    if kind == "grid":
        s = ffdem.box_grid((4, 3, 3), (1.0, 0.7, 1.3))
    elif kind == "mixed":
        from conftest import mixed_mesh

        s = ffdem.from_meshio(mixed_mesh())
    else:
        g = ffdem.box_grid((2, 2, 2), 1.0)
        s = ffdem.from_meshio(
            meshio.Mesh(g.mesh_points, [("tetra", hex_to_tets(g.mesh_points, g.mesh_cells[0][1]))])
        )
    m = ffdem.Model(s, ffdem.Elastic(1e9, 4e8))
    K, D = global_K(m)
    q = _rigid_q(s, rng)
    f = internal_force(s, q, D)
    q_def = q + rng.normal(size=q.shape) * 1e-3
    scale = np.abs(internal_force(s, q_def, D)).max()
    assert np.abs(f).max() <= 1e-12 * scale
    # The matrix agrees: K times any rigid mode vanishes.
    B = rigid_modes(s)
    assert np.abs(K @ B).max() <= 1e-12 * abs(K).max()


def test_K_symmetric_psd_with_six_zero_eigenvalues() -> None:
    """A free connected assembly has exactly the 6 rigid modes as null space."""
    s = ffdem.box_grid((3, 2, 2), (1.0, 1.5, 0.8))
    K, _ = global_K(ffdem.Model(s, ffdem.Elastic(1e9, 3e8)))
    A = K.toarray()
    np.testing.assert_allclose(A, A.T, atol=1e-9 * abs(A).max())
    w = np.linalg.eigvalsh(A)
    tol = 1e-10 * w.max()
    assert np.all(w > -tol)
    assert int(np.sum(np.abs(w) < tol)) == 6
    assert w[6] > 1e-6 * w.max()


@pytest.mark.parametrize("kind", ["grid", "mixed"])
def test_internal_force_equals_K_u(kind: str, rng: np.random.Generator) -> None:
    """Matrix-free F_int(u) and the assembled K u come from the same kinematics (the mixed
    mesh has faces with 3, 4 and 6 points, the general traction path)."""
    from conftest import mixed_mesh

    s = ffdem.box_grid((3, 3, 2), 1.0) if kind == "grid" else ffdem.from_meshio(mixed_mesh())
    K, D = global_K(ffdem.Model(s, ffdem.Elastic(1e9, 3e8)))
    q = rng.normal(size=(s.n_blocks, 6))
    np.testing.assert_allclose(
        internal_force(s, q, D).ravel(),
        K @ q.ravel(),
        rtol=1e-12,
        atol=1e-12 * abs(K @ q.ravel()).max(),
    )


def test_axial_stack_matches_FL_over_EA() -> None:
    """A column of blocks under an end load shortens by F L / (E A): springs in series."""
    n, h, b = 6, 0.5, (0.8, 1.2)
    s = ffdem.box_grid((1, 1, n), (b[0], b[1], h))
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(E, NU, h))
    m.fix([0])
    F = -3.0e5
    m.add_force([n - 1], (0.0, 0.0, F))
    r = ffdem.solve(m)
    L = (n - 1) * h
    A = b[0] * b[1]
    np.testing.assert_allclose(r.displacement[-1, 2], F * L / (E * A), rtol=1e-12)
    np.testing.assert_allclose(r.displacement[:, :2], 0.0, atol=1e-18)
    # Each joint carries F: contact normal stress = F/A (compression).
    np.testing.assert_allclose(r.contact_normal_stress, F / A, rtol=1e-12)


@pytest.mark.parametrize("case", ["bend-y", "bend-z", "torsion"])
def test_beam_pure_end_moment(case: str) -> None:
    """Pure end moment: curvature M/(E I) and twist rate T/(k_s h J) exactly; this needs the
    face quadrature to integrate y² and z² exactly (corner springs would be 3x too stiff)."""
    n, h, by, bz = 8, 1.0, 0.6, 0.9
    s = ffdem.box_grid((n, 1, 1), (h, by, bz))
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(E, NU, h))
    m.fix([0])
    Iy, Iz = by * bz**3 / 12, bz * by**3 / 12
    # A couple of two opposite forces 0.5 m apart at the free end.
    f_dir, arm, axis, expected_k = {
        "bend-y": ((1, 0, 0), (0, 0, 0.5), 1, E * Iy),
        "bend-z": ((1, 0, 0), (0, 0.5, 0), 2, E * Iz),
        "torsion": ((0, 1, 0), (0, 0, 0.5), 0, 2 * G * (Iy + Iz)),
    }[case]
    F = 4.0e4 * np.array(f_dir, dtype=float)
    arm_v = np.array(arm)
    c = s.centroids[-1]
    m.add_force([n - 1, n - 1], np.array([F, -F]), point=np.array([c + arm_v / 2, c - arm_v / 2]))
    M = np.cross(arm_v, F)[axis]
    r = ffdem.solve(m)
    rate = np.diff(r.rotation[:, axis]) / h
    np.testing.assert_allclose(rate, M / expected_k, rtol=1e-11)
    others = [k for k in range(3) if k != axis]
    np.testing.assert_allclose(r.rotation[:, others], 0.0, atol=1e-12 * abs(M / expected_k))


def test_uniform_boundary_traction_gives_exact_block_stress() -> None:
    """σ·n on the surface of a free box: every block carries exactly σ (Love–Weber)."""
    sigma = np.array([[3.0e5, 1.2e5, -0.7e5], [1.2e5, -2.0e5, 0.4e5], [-0.7e5, 0.4e5, 1.0e5]])
    s = ffdem.box_grid((4, 3, 3), 1.0)
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(E, NU, 1.0))
    bnd = s.boundary
    m.add_traction(np.arange(bnd.n_faces), lambda p: np.zeros_like(p))  # callable path, adds 0
    for sign in (-1.0, 1.0):
        for k in range(3):
            sel = bnd.normals[:, k] * sign > 0.5
            n = np.zeros(3)
            n[k] = sign
            m.add_traction(sel, sigma @ n)
    r = ffdem.solve(m)
    assert r.info["floating"]
    np.testing.assert_allclose(
        r.stress, np.broadcast_to(sigma, r.stress.shape), atol=1e-8 * abs(sigma).max()
    )
    # Lattice compliance: normal strain σ_ii / E, shear strain σ_ij / (2 G).
    eps_xx = (r.displacement[1, 0] - r.displacement[0, 0]) / 1.0
    np.testing.assert_allclose(eps_xx, sigma[0, 0] / E, rtol=1e-9)


def test_uniform_strain_patch_interior_exact() -> None:
    """Affine displacement prescribed on the outer blocks: interior blocks follow it exactly
    and carry σ = E ε_ii on the diagonal and 2 G ε_ij off it (ν_eff = 0)."""
    s = ffdem.box_grid((5, 4, 4), (1.0, 1.0, 1.0))
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(E, NU, 1.0))
    grad = np.array([[1.0, 0.4, -0.2], [0.1, -0.5, 0.3], [0.6, 0.2, 0.8]]) * 1e-4
    eps = 0.5 * (grad + grad.T)
    w = 0.5 * (grad - grad.T)
    omega = np.array([w[2, 1], w[0, 2], w[1, 0]])
    lo, hi = s.centroids.min(0), s.centroids.max(0)
    outer = np.any((s.centroids <= lo + 1e-9) | (s.centroids >= hi - 1e-9), axis=1)
    m.prescribe(outer, lambda x: x @ grad.T, rotation=omega)
    r = ffdem.solve(m)
    inner = ~outer
    np.testing.assert_allclose(r.displacement[inner], s.centroids[inner] @ grad.T, atol=1e-15)
    np.testing.assert_allclose(
        r.rotation[inner], np.broadcast_to(omega, (inner.sum(), 3)), atol=1e-15
    )
    expect = np.where(np.eye(3, dtype=bool), E * eps, 2 * G * eps)
    np.testing.assert_allclose(
        r.stress[inner],
        np.broadcast_to(expect, (inner.sum(), 3, 3)),
        rtol=1e-9,
        atol=1e-9 * abs(expect).max(),
    )
