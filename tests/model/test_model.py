"""Loads, supports, floating models and output."""

from __future__ import annotations

import logging

import meshio
import numpy as np
import pytest
from conftest import hex_to_tets

import ffdem
from ffdem.analyses import rigid_modes
from ffdem.io import contacts_path


def _squeeze_loads(m: ffdem.Model, P: float = 1e5) -> None:
    """Two opposite forces along x on the end blocks: self-equilibrated."""
    x = m.system.centroids[:, 0]
    m.add_force([int(np.argmin(x)), int(np.argmax(x))], np.array([[P, 0, 0], [-P, 0, 0]]))


def test_floating_model_zero_mean_rigid_motion_and_matches_supported() -> None:
    """A floating solve returns zero mean rigid motion and the same deformation as a
    statically determinate support of the same loads."""
    s = ffdem.box_grid((5, 2, 2), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 5e8))
    _squeeze_loads(m)
    r = ffdem.solve(m)
    assert r.info["floating"]
    w = s.volumes / s.volumes.sum()
    np.testing.assert_allclose(w @ r.rotation, 0.0, atol=1e-18)
    np.testing.assert_allclose(w @ r.displacement, 0.0, atol=1e-18)
    # Same loads with the middle block clamped (reactions are zero because the loads balance).
    m2 = ffdem.Model(s, ffdem.Elastic(1e9, 5e8))
    _squeeze_loads(m2)
    m2.fix([2])
    r2 = ffdem.solve(m2)
    np.testing.assert_allclose(np.abs(r2.info["reactions"]).max(), 0.0, atol=1e-6)
    d = r2.dofs - r.dofs
    # The difference is a rigid motion: it lies in the span of the rigid modes.
    B = rigid_modes(s)
    coef, *_ = np.linalg.lstsq(B, d.ravel(), rcond=None)
    np.testing.assert_allclose(B @ coef, d.ravel(), atol=1e-12 * abs(r.dofs).max() + 1e-20)
    np.testing.assert_allclose(r.stress, r2.stress, atol=1e-9 * abs(r.stress).max())


def test_gravity_column_reactions_and_stress() -> None:
    """A column under self-weight: the support carries the weight, stresses grow linearly."""
    n, h = 6, 0.5
    s = ffdem.box_grid((1, 1, n), (1.0, 1.0, h))
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(1e9, 0.2, h))
    m.fix([0])
    rho = 2500.0
    m.add_gravity(rho)
    r = ffdem.solve(m)
    W = rho * 9.81 * h  # weight per block, unit cross-section
    np.testing.assert_allclose(r.info["reactions"][0, 2], n * W, rtol=1e-12)
    # Contact j (between blocks j and j+1) carries the weight of the blocks above it.
    np.testing.assert_allclose(r.contact_normal_stress, -W * np.arange(n - 1, 0, -1), rtol=1e-12)


def test_traction_integrates_force_and_moment() -> None:
    """A linear traction integrates exactly to its resultant force and moment."""
    s = ffdem.box_grid((2, 2, 1), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    top = s.boundary.normals[:, 2] > 0.5
    m.add_traction(top, lambda p: np.c_[np.zeros(len(p)), np.zeros(len(p)), -(1.0 + p[:, 0])])
    # Over x in [0, 2], y in [0, 2]: force -∫(1+x) = -(4 + 4) = -8.
    np.testing.assert_allclose(m.loads[:, 2].sum(), -8.0)
    # Block 0 (x in [0,1]): -∫(1+x)dA = -1.5; moment about its centroid (0.5, 0.5, 0.5):
    # M_y = ∫ (x - 0.5) * -(1 + x) dA over the unit square = -1/12.
    np.testing.assert_allclose(m.loads[0, 2], -1.5)
    np.testing.assert_allclose(m.loads[0, 4], 1.0 / 12.0)


def test_load_copies_keep_every_load_field() -> None:
    """add_loads_from and clear_loads carry every load array, the traction couples included.

    Why: the stress read-outs need the dyads and the couples of the same loads
    as the forces; a combined model (dead + λ live on a twin, as in the
    validation scenes) that copied only ``loads`` would solve right and report
    a wrong ``recovered_stress``. The attribute scan fails if a new ``load*``
    array is added to Model without joining ``LOAD_FIELDS``.
    """
    from ffdem.model import LOAD_FIELDS

    s = ffdem.box_grid((2, 1, 2), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    m.add_traction(s.boundary.normals[:, 0] > 0.5, lambda p: np.c_[1e3 * p[:, 2], 0 * p[:, :2]])
    m.add_force([0], (0.0, 0.0, -5.0), point=(0.2, 0.3, 0.9))
    arrays = {k for k, v in vars(m).items() if k.startswith("load") and isinstance(v, np.ndarray)}
    assert arrays == set(LOAD_FIELDS)
    assert all(np.abs(getattr(m, k)).max() > 0 for k in LOAD_FIELDS)
    twin = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    twin.add_loads_from(m, 2.0)
    twin.add_loads_from(m, -0.5)
    for k in LOAD_FIELDS:
        np.testing.assert_array_equal(getattr(twin, k), 1.5 * getattr(m, k))
    twin.clear_loads()
    assert all(not getattr(twin, k).any() for k in LOAD_FIELDS)
    with pytest.raises(ffdem.InputError, match="4 blocks, this one has 3"):
        ffdem.Model(ffdem.box_grid((3, 1, 1), 1.0), ffdem.Elastic(1e9, 1e9)).add_loads_from(m)


@pytest.mark.parametrize("kind", ["tetra", "mixed"])
def test_unstructured_mesh_equilibrium(kind: str) -> None:
    """Tetra and pyramid/wedge/hex models: internal forces balance the loads block by block,
    reactions the total."""
    from conftest import mixed_mesh

    g = ffdem.box_grid((2, 2, 2), 1.0)
    tets = hex_to_tets(g.mesh_points, g.mesh_cells[0][1])
    mesh = meshio.Mesh(g.mesh_points, [("tetra", tets)]) if kind == "tetra" else mixed_mesh()
    s = ffdem.from_meshio(mesh)
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(1e9, 0.25, 0.5))
    bottom = s.boundary.blocks[s.boundary.normals[:, 2] < -0.5]
    m.fix(np.unique(bottom))
    top = s.boundary.normals[:, 2] > 0.5
    m.add_traction(top, (1e3, 0.0, -5e3))
    r = ffdem.solve(m)
    from ffdem.assembly import face_frame_D, internal_force

    kn, ks = m.spring_stiffness()
    f = internal_force(s, r.dofs, face_frame_D(s.contacts.normals, kn, ks))
    free = ~m.constrained
    np.testing.assert_allclose(f[free], m.loads[free], atol=1e-9 * abs(m.loads).max())
    total = m.loads[:, :3].sum(axis=0)
    np.testing.assert_allclose(
        r.info["reactions"][:, :3].sum(axis=0), -total, rtol=1e-9, atol=1e-9 * 2e4
    )
    top_area = s.boundary.areas[top].sum()
    np.testing.assert_allclose(total, [1e3 * top_area, 0, -5e3 * top_area])
    assert r.displacement[:, 2].min() < 0


def test_write_vtu_round_trip(tmp_path) -> None:
    """Blocks and contacts written to VTU read back with meshio, fields intact."""
    s = ffdem.box_grid((3, 2, 2), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    m.fix(s.centroids[:, 2] < 1.0)
    m.add_force(s.centroids[:, 2] > 1.0, (0, 0, -1e4))
    r = ffdem.solve(m)
    blocks_file, contacts_file = ffdem.write_vtu(tmp_path / "out.vtu", m, r)
    assert contacts_file == contacts_path(tmp_path / "out.vtu")
    back = meshio.read(blocks_file)
    # Each block has its own copy of its vertices (so Warp By Vector can rotate it).
    np.testing.assert_allclose(back.points, s.mesh_points[s.mesh_cells[0][1].ravel()])
    np.testing.assert_allclose(back.cell_data["displacement"][0], r.displacement)
    np.testing.assert_allclose(back.cell_data["stress"][0].reshape(-1, 3, 3), r.stress)
    np.testing.assert_allclose(back.cell_data["rotation"][0], r.rotation)
    np.testing.assert_array_equal(back.cell_data["fixed_dofs"][0], m.constrained.sum(axis=1))
    c = meshio.read(contacts_file)
    assert c.cells[0].type == "quad"
    ids = c.cell_data["contact_id"][0]
    np.testing.assert_allclose(c.cell_data["normal_stress"][0], r.contact_normal_stress[ids])
    np.testing.assert_allclose(c.cell_data["shear_stress"][0], r.contact_shear_stress[ids])
    np.testing.assert_array_equal(c.cell_data["state"][0], r.contact_state[ids])
    np.testing.assert_array_equal(np.sort(ids), np.arange(s.contacts.n_contacts))
    # The polygons are the contact faces.
    cells = c.cells[0].data
    np.testing.assert_allclose(c.points[cells].mean(axis=1), s.contacts.centroids[ids])
    np.testing.assert_array_equal(c.cell_data["block_a"][0], s.contacts.pairs[ids, 0])


def test_solve_logs_timings(caplog: pytest.LogCaptureFixture) -> None:
    """A solve reports what it did through logging."""
    s = ffdem.box_grid((2, 2, 2), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    m.fix([0])
    with caplog.at_level(logging.INFO, logger="ffdem"):
        ffdem.solve(m)
    assert any("free DOFs" in rec.message for rec in caplog.records)
