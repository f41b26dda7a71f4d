"""VTU output of deformable (constant-strain) blocks, read back with VTK's own reader.

A deformable block moves by the affine field ``u(x) = u_c + θ × r + ε r``
(r = x − x_c); ParaView's Warp By Vector must show that field at the block
vertices, on the contacts (mean of the two sides, and their jump) and at the
contact points. Each test says what would fail if the output kept the rigid
part ``u_c + θ × r`` alone or mixed up the engineering shears.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_io import arrays, read, units, warp

import ffdem
from ffdem.assembly import face_frame_D
from ffdem.io import points_path
from ffdem.io.fields import block_motion, rigid_motion

vtk = pytest.importorskip("vtk")
from vtk.util.numpy_support import vtk_to_numpy  # noqa: E402

E, NU, SIG = 2.0e9, 0.25, -4.0e6


def _affine(r: ffdem.Result, centroids, blocks, x) -> np.ndarray:
    """u + θ × r + ε r from the Result's own fields (strain as a tensor)."""
    rel = x - centroids[blocks]
    eps = np.zeros((len(blocks), 3, 3)) if r.strain is None else r.strain[blocks]
    return (
        r.displacement[blocks]
        + np.cross(r.rotation[blocks], rel)
        + np.einsum("kij,kj->ki", eps, rel)
    )


def _uniaxial(model: ffdem.Model, sigma: float) -> None:
    """Traction σ along x on both x faces: a floating, self-equilibrated model."""
    b = model.system.boundary
    model.add_traction(b.normals[:, 0] < -0.5, [-sigma, 0.0, 0.0])
    model.add_traction(b.normals[:, 0] > 0.5, [sigma, 0.0, 0.0])


def test_single_block_vertices_warp_to_the_closed_form_strain(tmp_path) -> None:
    """One block under uniaxial stress: every vertex sits at x + ε (x − x_c).

    The strain is the closed form ε_xx = σ/E, ε_yy = ε_zz = −ν σ/E; the
    block's rigid DOFs are fixed (it has no contacts), so it neither
    translates nor rotates. The rigid-only output would leave every vertex
    where it was.
    """
    s = ffdem.box_grid((1, 1, 1), (2.0, 1.0, 1.5))
    m = ffdem.Model(s, ffdem.Elastic(1e10, 1e10))
    m.set_deformable(E=E, nu=NU)
    m.fix([0])  # the six rigid DOFs; the strain stays free
    _uniaxial(m, SIG)
    r = ffdem.solve(m, method="direct", tol=1e-12)
    g = read(ffdem.write_vtu(tmp_path / "one.vtu", m, r)[0])
    x = vtk_to_numpy(g.GetPoints().GetData())
    eps = np.diag([SIG / E, -NU * SIG / E, -NU * SIG / E])
    expected = x + (x - s.centroids[0]) @ eps.T
    scale = np.abs(expected - x).max()
    assert scale > 1e-4  # the strain moves the vertices by about 2e-3 · 1 m
    np.testing.assert_allclose(warp(g, "displacement"), expected, rtol=0, atol=1e-10 * scale)
    cd = arrays(g.GetCellData())
    np.testing.assert_allclose(cd["strain"].reshape(3, 3), eps, rtol=1e-10, atol=1e-22)
    assert "strain: 1 (tensor components, extension positive)" in units(tmp_path / "one.vtu")


def test_patch_of_blocks_warps_with_closed_form_strain(tmp_path) -> None:
    """A 3 × 2 × 2 patch under uniaxial stress: vertices at x + u_c + θ × r + ε r.

    Every block's strain is the closed form (a patch test), so the expected
    position uses the closed-form ε, not the Result's: a vertex field that
    dropped the strain, or used it with the wrong sign, fails.
    """
    s = ffdem.box_grid((3, 2, 2), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e11, 1e11))
    m.set_deformable(E=E, nu=NU)
    _uniaxial(m, SIG)
    r = ffdem.solve(m, method="direct", tol=1e-12)
    g = read(ffdem.write_vtu(tmp_path / "patch.vtu", m, r)[0])
    x = vtk_to_numpy(g.GetPoints().GetData())
    b = arrays(g.GetPointData())["block_id"]
    rel = x - s.centroids[b]
    eps = np.diag([SIG / E, -NU * SIG / E, -NU * SIG / E])
    expected = x + r.displacement[b] + np.cross(r.rotation[b], rel) + rel @ eps.T
    strain_part = np.abs(rel @ eps.T).max()
    assert strain_part > 0.1 * np.abs(expected - x).max()  # the strain matters here
    np.testing.assert_allclose(
        warp(g, "displacement"), expected, rtol=0, atol=1e-10 * np.abs(expected - x).max()
    )


@pytest.fixture(scope="module")
def mixed():
    """Rigid (x < 1.5) and deformable blocks, clamped at the base, pushed and sheared.

    Lateral and twisting loads give shear strains, so the engineering-shear
    factor of the Voigt strain DOFs is exercised, and rotations as well.
    """
    s = ffdem.box_grid((4, 3, 3), (1.0, 1.2, 0.9))
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(3e9, 0.3, 1.0))
    m.set_deformable(s.centroids[:, 0] > 1.5, E=2e9, nu=0.3)
    z = s.centroids[:, 2]
    m.fix(z < z.min() + 1e-9)
    rng = np.random.default_rng(5)
    m.add_force(np.arange(s.n_blocks), rng.normal(size=(s.n_blocks, 3)) * 2e5)
    m.add_gravity(2500.0)
    r = ffdem.solve(m, method="direct", tol=1e-12)
    return m, r


def test_mixed_model_block_vertices(mixed, tmp_path) -> None:
    """Every vertex of a mixed model warps by its own block's field.

    Rigid blocks by ``u + θ × r`` (their strain is zero), deformable ones by
    ``u + θ × r + ε r`` with the tensor strain of the Result; a factor 2 lost
    or doubled on the shears (Voigt vs tensor) breaks the match.
    """
    m, r = mixed
    s = m.system
    g = read(ffdem.write_vtu(tmp_path / "mixed.vtu", m, r)[0])
    x = vtk_to_numpy(g.GetPoints().GetData())
    b = arrays(g.GetPointData())["block_id"]
    u = _affine(r, s.centroids, b, x)
    rel = x - s.centroids[b]
    shear = r.strain.copy()
    shear[:, [0, 1, 2], [0, 1, 2]] = 0.0
    assert np.abs(np.einsum("kij,kj->ki", shear[b], rel)).max() > 1e-3 * np.abs(u).max()
    assert np.all(r.strain[~m.deformable] == 0.0)
    np.testing.assert_allclose(warp(g, "displacement"), x + u, rtol=0, atol=1e-12 * abs(u).max())
    cd = arrays(g.GetCellData())
    np.testing.assert_allclose(cd["strain"].reshape(-1, 3, 3), r.strain)
    # the face-traction stress read-out goes beside the raw C:ε
    assert r.recovered_stress is not None
    np.testing.assert_allclose(cd["recovered_stress"].reshape(-1, 3, 3), r.recovered_stress)


def test_mixed_model_contacts_mean_motion_and_jump(mixed, tmp_path) -> None:
    """Contact vertices warp by the mean of the two blocks' fields; ``jump`` is b − a.

    Between a rigid and a deformable block the two sides differ by the strain
    term: a contact file built on the rigid part alone would show a jump
    where the joint has none.
    """
    m, r = mixed
    s = m.system
    _, contacts_file = ffdem.write_vtu(tmp_path / "mixed.vtu", m, r)
    g = read(contacts_file)
    pd = arrays(g.GetPointData())
    x = vtk_to_numpy(g.GetPoints().GetData())
    a, b = s.contacts.pairs[pd["contact_id"]].T
    ua, ub = _affine(r, s.centroids, a, x), _affine(r, s.centroids, b, x)
    scale = np.abs(ua).max()
    np.testing.assert_allclose(warp(g, "displacement"), x + (ua + ub) / 2, atol=1e-12 * scale)
    np.testing.assert_allclose(pd["jump"], ub - ua, rtol=0, atol=1e-12 * scale)


def test_mixed_model_point_cloud_jump_gives_the_traction(mixed, tmp_path) -> None:
    """At the contact points of a mixed model, ``traction = D · jump`` (elastic joints).

    The traction is re-evaluated with the 12-DOF kinematics and kept only when
    it reproduces the Result's contact stresses; the jump is the written
    affine field. Both must agree with the joints' springs D: with the rigid
    kinematics the traction would be dropped and the jump wrong.
    """
    m, r = mixed
    s = m.system
    blocks_file, _ = ffdem.write_vtu(tmp_path / "mixed.vtu", m, r)
    g = read(points_path(blocks_file))
    pd = arrays(g.GetPointData())
    x = vtk_to_numpy(g.GetPoints().GetData())
    face = pd["contact_id"]
    a, b = s.contacts.pairs[face].T
    ua, ub = _affine(r, s.centroids, a, x), _affine(r, s.centroids, b, x)
    np.testing.assert_allclose(pd["jump"], ub - ua, rtol=0, atol=1e-12 * np.abs(ua).max())
    np.testing.assert_allclose(pd["displacement"], (ua + ub) / 2, atol=1e-12 * np.abs(ua).max())
    assert "traction" in pd
    kn, ks = m.spring_stiffness()
    D = face_frame_D(s.contacts.normals, kn, ks)[face]
    tau = np.einsum("qij,qj->qi", D, pd["jump"])
    np.testing.assert_allclose(pd["traction"], tau, rtol=0, atol=1e-9 * np.abs(tau).max())


def test_rigid_results_are_written_bit_for_bit_as_before(tmp_path) -> None:
    """A rigid-block result has no strain: vertices move by ``u + θ × r`` exactly.

    block_motion must hand such results to the rigid formula unchanged, so a
    rigid-only file keeps every bit of its point data.
    """
    s = ffdem.box_grid((3, 2, 2), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    m.fix(s.cell_sets["boundary-z"])
    m.add_force(s.cell_sets["boundary+z"], (1e4, 0, -1e4))
    r = ffdem.solve(m)
    assert r.strain is None
    g = read(ffdem.write_vtu(tmp_path / "rigid.vtu", m, r)[0])
    x = vtk_to_numpy(g.GetPoints().GetData())
    b = arrays(g.GetPointData())["block_id"]
    got = arrays(g.GetPointData())["displacement"]
    np.testing.assert_array_equal(got, rigid_motion(r, s.centroids, b, x))
    np.testing.assert_array_equal(block_motion(r, s.centroids, b, x), got)
    assert "strain" not in arrays(g.GetCellData())


def test_pvtu_piece_of_a_deformable_model(mixed, tmp_path) -> None:
    """write_pvtu of a replicated deformable model writes the same affine vertex field,
    strain and recovered stress as write_vtu."""
    m, r = mixed
    s = m.system
    path = ffdem.write_pvtu(tmp_path / "mixed", m, r)
    reader = vtk.vtkXMLPUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    g = reader.GetOutput()
    x = vtk_to_numpy(g.GetPoints().GetData())
    b = arrays(g.GetPointData())["block_id"]
    u = _affine(r, s.centroids, b, x)
    np.testing.assert_allclose(warp(g, "displacement"), x + u, rtol=0, atol=1e-12 * abs(u).max())
    np.testing.assert_allclose(arrays(g.GetCellData())["strain"].reshape(-1, 3, 3), r.strain)
    assert r.recovered_stress is not None
    rec = arrays(g.GetCellData())["recovered_stress"].reshape(-1, 3, 3)
    np.testing.assert_allclose(rec, r.recovered_stress)
