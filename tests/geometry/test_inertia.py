"""Block mass properties from the faces: boxes, tetrahedra, pyramids against closed forms."""

from __future__ import annotations

import meshio
import numpy as np
import pytest
from conftest import hex_to_tets, mixed_mesh

import ffdem
from ffdem.geometry.blocksystem import make_block_system
from ffdem.geometry.faces import FaceSet
from ffdem.geometry.inertia import mass_properties


def test_box_inertia_closed_form():
    h = np.array([1.0, 0.7, 1.3])
    s = ffdem.box_grid((3, 2, 2), h, origin=(1.0, -2.0, 0.5))
    mp = mass_properties(s)
    V = h.prod()
    a2 = h**2
    expected = V / 12 * np.diag([a2[1] + a2[2], a2[0] + a2[2], a2[0] + a2[1]])
    np.testing.assert_allclose(mp.volumes, V, rtol=1e-14)
    np.testing.assert_allclose(mp.centroids, s.centroids, atol=1e-14)
    np.testing.assert_allclose(mp.inertia, np.broadcast_to(expected, mp.inertia.shape), atol=1e-15)


def test_distorted_tetrahedra_closed_form(rng):
    g = ffdem.box_grid((2, 2, 2), 1.0)
    pts = np.array(g.mesh_points) + rng.uniform(-0.15, 0.15, (len(g.mesh_points), 3))
    tets = hex_to_tets(pts, np.array(g.mesh_cells[0][1]))
    s = ffdem.from_meshio(meshio.Mesh(pts, [("tetra", tets)]))
    mp = mass_properties(s)
    # Closed form of a tetrahedron about its centroid: C = V/20 Σ_i d_i d_iᵀ, d_i = v_i − x̄.
    P = pts[tets]
    xbar = P.mean(axis=1)
    d = P - xbar[:, None]
    V = np.einsum("ij,ij->i", np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), P[:, 3] - P[:, 0]) / 6
    C = V[:, None, None] / 20 * np.einsum("tki,tkj->tij", d, d)
    inertia = np.trace(C, axis1=1, axis2=2)[:, None, None] * np.eye(3) - C
    np.testing.assert_allclose(mp.volumes, V, rtol=1e-12)
    np.testing.assert_allclose(mp.centroids, xbar, atol=1e-13)
    np.testing.assert_allclose(mp.inertia, inertia, atol=1e-13 * abs(inertia).max())
    assert np.abs(inertia[:, 0, 1]).max() > 1e-4 * abs(inertia).max()  # genuinely full tensors


def test_pyramids_sum_to_their_cube():
    s = ffdem.from_meshio(mixed_mesh())
    mp = mass_properties(s)
    np.testing.assert_allclose(mp.volumes, s.volumes, rtol=1e-12)
    pyr = np.arange(6)  # the first 6 cells split the unit cube [0, 1]³ about its centre
    c = np.full(3, 0.5)
    d = mp.centroids[pyr] - c
    # Parallel axis theorem to the cube centre, then compare with the cube's C = V/12 · 1.
    C = mp.second_moments[pyr] + mp.volumes[pyr, None, None] * d[:, :, None] * d[:, None, :]
    np.testing.assert_allclose(C.sum(axis=0), np.eye(3) / 12, atol=1e-14)


def test_incomplete_surface_is_rejected():
    s = ffdem.box_grid((2, 1, 1), 1.0)
    b = s.boundary
    keep = np.arange(1, b.n_faces)  # drop one boundary face of block 0
    off = b.vertex_offsets
    verts = np.concatenate([b.vertex_coords[off[f] : off[f + 1]] for f in keep])
    from ffdem.geometry import build_faces

    faces = build_faces(np.r_[0, np.cumsum(np.diff(off)[keep])], verts)
    broken = make_block_system(
        s.centroids,
        s.volumes,
        FaceSet(**{k: getattr(s.contacts, k) for k in FaceSet.__dataclass_fields__}),
        s.contacts.pairs,
        faces,
        b.blocks[keep],
        s.mesh_points,
        s.mesh_cells,
    )
    with pytest.raises(ffdem.InputError, match="block 0"):
        mass_properties(broken)


def test_mass_properties_of_wanted_blocks_only() -> None:
    """A halo block of a distributed piece lacks the faces it shares with blocks beyond
    the halo: its surface check fails, and ``blocks=`` (the owned ones) skips it while
    the owned blocks' tensors stay those of the whole model (all their faces are local)."""
    from ffdem.parallel import distribute_system

    serial = ffdem.box_grid((4, 2, 2), (1.0, 0.8, 1.2))
    piece = distribute_system(serial, rank=0, size=2)
    with pytest.raises(ffdem.InputError, match="incomplete"):
        mass_properties(piece)
    own = np.asarray(piece.owned)
    got = mass_properties(piece, own).inertia[own]
    ref = mass_properties(serial).inertia[piece.serial_ids[own]]
    assert np.allclose(got, ref, rtol=1e-13, atol=1e-13 * np.abs(ref).max())
