"""Block systems: box_grid and from_meshio."""

from __future__ import annotations

import meshio
import numpy as np
import pytest
from conftest import hex_to_tets

import ffdem
from ffdem import InputError


def test_box_grid_counts_and_orientation() -> None:
    """Counts, volumes, areas and normals of a grid follow from its shape and spacing."""
    s = ffdem.box_grid((4, 3, 2), (1.0, 2.0, 0.5), origin=(1, 2, 3))
    nx, ny, nz = 4, 3, 2
    assert s.n_blocks == 24
    assert s.contacts.n_contacts == (nx - 1) * ny * nz + nx * (ny - 1) * nz + nx * ny * (nz - 1)
    assert s.boundary.n_faces == 2 * (nx * ny + ny * nz + nx * nz)
    np.testing.assert_allclose(s.volumes, 1.0)
    np.testing.assert_allclose(s.centroids[0], [1.5, 3.0, 3.25])
    a, b = s.contacts.pairs.T
    d = s.centroids[b] - s.centroids[a]
    # Normals point from a to b, along the centroid offset.
    np.testing.assert_allclose(np.einsum("ij,ij->i", d, s.contacts.normals), np.abs(d).sum(1))
    # Face centroids lie halfway between the blocks.
    np.testing.assert_allclose(s.contacts.centroids, 0.5 * (s.centroids[a] + s.centroids[b]))
    # Boundary normals point out of their blocks.
    out = s.boundary.centroids - s.centroids[s.boundary.blocks]
    assert np.all(np.einsum("ij,ij->i", out, s.boundary.normals) > 0)
    # Closed surfaces: every block's face area vectors sum to zero.
    tot = np.zeros((s.n_blocks, 3))
    av = s.contacts.normals * s.contacts.areas[:, None]
    np.add.at(tot, a, av)
    np.add.at(tot, b, -av)
    np.add.at(tot, s.boundary.blocks, s.boundary.normals * s.boundary.areas[:, None])
    np.testing.assert_allclose(tot, 0.0, atol=1e-12)


def test_block_system_is_immutable() -> None:
    """Geometry arrays are read-only and attributes cannot be rebound."""
    s = ffdem.box_grid((2, 2, 2), 1.0)
    with pytest.raises(ValueError):
        s.centroids[0, 0] = 5.0
    with pytest.raises(ValueError):
        s.contacts.qp_weights[0] = 1.0
    with pytest.raises(AttributeError):
        s.volumes = np.ones(8)  # type: ignore[misc]


def _match(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Index array p such that a[p] ≈ b (rows matched by lexicographic order)."""
    ia = np.lexsort(np.round(a, 9).T[::-1])
    ib = np.lexsort(np.round(b, 9).T[::-1])
    p = np.empty(len(b), dtype=int)
    p[ib] = ia
    return p


def test_from_meshio_hexahedra_reproduces_box_grid() -> None:
    """The same hexes read through meshio give the same blocks, contacts and boundary."""
    g = ffdem.box_grid((3, 4, 2), (1.0, 0.5, 2.0))
    mesh = meshio.Mesh(g.mesh_points, [("hexahedron", g.mesh_cells[0][1])])
    s = ffdem.from_meshio(mesh)
    np.testing.assert_allclose(s.centroids, g.centroids, atol=1e-12)
    np.testing.assert_allclose(s.volumes, g.volumes, rtol=1e-12)
    for faces_s, faces_g in ((s.contacts, g.contacts), (s.boundary, g.boundary)):
        p = _match(faces_s.centroids, faces_g.centroids)
        np.testing.assert_allclose(faces_s.centroids[p], faces_g.centroids, atol=1e-12)
        np.testing.assert_allclose(faces_s.areas[p], faces_g.areas, rtol=1e-12)
        np.testing.assert_allclose(faces_s.normals[p], faces_g.normals, atol=1e-12)
        np.testing.assert_allclose(
            faces_s.second_moments()[p], faces_g.second_moments(), atol=1e-12
        )
    p = _match(s.contacts.centroids, g.contacts.centroids)
    np.testing.assert_array_equal(s.contacts.pairs[p], g.contacts.pairs)
    p = _match(s.boundary.centroids, g.boundary.centroids)
    np.testing.assert_array_equal(s.boundary.blocks[p], g.boundary.blocks)


def test_from_meshio_tetra_wedge_pyramid_volumes(tmp_path) -> None:
    """Mixed linear cells: volumes add up to the box and surfaces close; files can be read."""
    g = ffdem.box_grid((2, 2, 2), 1.0)
    pts, hexes = g.mesh_points, g.mesh_cells[0][1]
    tets = hex_to_tets(pts, hexes)
    s = ffdem.from_meshio(meshio.Mesh(pts, [("tetra", tets)]))
    assert s.n_blocks == 48
    np.testing.assert_allclose(s.volumes.sum(), 8.0, rtol=1e-12)
    # 48 tets with 4 faces = 192 faces: 2 × contacts + boundary.
    assert 2 * s.contacts.n_contacts + s.boundary.n_faces == 192
    np.testing.assert_allclose(s.boundary.areas.sum(), 24.0, rtol=1e-12)
    # A wedge (prism) and a pyramid of the unit cube.
    wedge_pts = np.array(
        [[0, 0, 0], [0, 1, 0], [1, 0, 0], [0, 0, 1], [0, 1, 1], [1, 0, 1], [1, 1, 0], [1, 1, 1]],
        dtype=float,
    )
    # meshio's wedge order: (0, 1, 2) counter-clockwise seen from (3, 4, 5).
    mesh = meshio.Mesh(wedge_pts, [("wedge", np.array([[0, 2, 1, 3, 5, 4], [2, 6, 1, 5, 7, 4]]))])
    s = ffdem.from_meshio(mesh)
    np.testing.assert_allclose(s.volumes, [0.5, 0.5])
    assert s.contacts.n_contacts == 1
    np.testing.assert_allclose(s.contacts.areas, [np.sqrt(2.0)])
    pyr = meshio.Mesh(
        np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 1]], dtype=float),
        [("pyramid", np.array([[0, 1, 2, 3, 4]]))],
    )
    s = ffdem.from_meshio(pyr)
    np.testing.assert_allclose(s.volumes, [1 / 3])
    np.testing.assert_allclose(s.centroids[0], [0.5, 0.5, 0.25])
    path = tmp_path / "tets.vtu"
    meshio.write(path, meshio.Mesh(pts, [("tetra", tets)], cell_data={"rock": [np.arange(48)]}))
    s = ffdem.from_meshio(path)
    np.testing.assert_array_equal(s.cell_data["rock"], np.arange(48))


def _cube_hex() -> tuple[np.ndarray, np.ndarray]:
    g = ffdem.box_grid((2, 1, 1), 1.0)
    return np.array(g.mesh_points), np.array(g.mesh_cells[0][1])


def test_from_meshio_rejects_nan_coordinates() -> None:
    """A NaN coordinate raises InputError naming the point."""
    pts, hexes = _cube_hex()
    pts[3, 2] = np.nan
    with pytest.raises(InputError, match="mesh point 3 has a non-finite"):
        ffdem.from_meshio(meshio.Mesh(pts, [("hexahedron", hexes)]))


def test_from_meshio_rejects_inverted_and_degenerate_cells() -> None:
    """An inverted (negative-volume) or flat cell raises InputError naming the cell."""
    pts, hexes = _cube_hex()
    inv = hexes.copy()
    inv[1] = inv[1][[4, 5, 6, 7, 0, 1, 2, 3]]
    with pytest.raises(InputError, match="cell 1 has non-positive volume"):
        ffdem.from_meshio(meshio.Mesh(pts, [("hexahedron", inv)]))
    flat = hexes.copy()
    flat[0, 4:] = flat[0, :4]
    with pytest.raises(InputError, match="cell 0 has non-positive volume"):
        ffdem.from_meshio(meshio.Mesh(pts, [("hexahedron", flat)]))


def test_from_meshio_rejects_non_planar_face() -> None:
    """A warped shared face raises InputError naming its cell and vertices."""
    pts, hexes = _cube_hex()
    shared = np.intersect1d(hexes[0], hexes[1])
    pts[shared[0], 0] += 0.2
    with pytest.raises(InputError, match=r"face of cell \d with vertices .* is not planar"):
        ffdem.from_meshio(meshio.Mesh(pts, [("hexahedron", hexes)]))


def test_from_meshio_rejects_face_shared_by_three_cells() -> None:
    """A duplicated cell makes a face shared by more than two cells."""
    pts, hexes = _cube_hex()
    cells = np.vstack([hexes, hexes[1:]])
    with pytest.raises(InputError, match=r"is shared by 3 cells \[\d, \d, \d\]"):
        ffdem.from_meshio(meshio.Mesh(pts, [("hexahedron", cells)]))


def test_from_meshio_rejects_unsupported_cells() -> None:
    """Quadratic 3-D cells are not blocks: the error names the cell type."""
    pts = np.zeros((10, 3))
    with pytest.raises(InputError, match="tetra10"):
        ffdem.from_meshio(meshio.Mesh(pts, [("tetra10", np.arange(10)[None])]))


def test_from_meshio_keeps_cell_sets_across_cell_blocks() -> None:
    """meshio cell sets (per cell block) become block-index groups of the system."""
    g = ffdem.box_grid((2, 1, 1), 1.0)
    pts, hexes = g.mesh_points, g.mesh_cells[0][1]
    t0, t1 = hex_to_tets(pts, hexes[:1]), hex_to_tets(pts, hexes[1:])
    mesh = meshio.Mesh(
        pts,
        [("tetra", t0), ("tetra", t1)],
        cell_sets={"soft": [np.array([0]), np.array([2, 3])]},
        cell_data={"mat": [np.full(6, 7), np.full(6, 9)]},
    )
    s = ffdem.from_meshio(mesh)
    assert s.n_blocks == 12
    np.testing.assert_array_equal(s.cell_sets["soft"], [0, 8, 9])
    np.testing.assert_array_equal(s.cell_data["mat"], [7] * 6 + [9] * 6)
    # The Kuhn split is conforming across the two hexes: the shared square gives contacts.
    assert 2 * s.contacts.n_contacts + s.boundary.n_faces == 48
    np.testing.assert_allclose(s.boundary.areas.sum(), 10.0)


def test_from_meshio_non_conforming_interface_becomes_contacts() -> None:
    """A hex face against two tet triangles matches no face by vertices: it is now two
    contacts over the triangles (the hex face's area split exactly), not an error, and the
    hex face leaves no boundary remainder (it is fully covered)."""
    g = ffdem.box_grid((2, 1, 1), 1.0)
    pts, hexes = g.mesh_points, g.mesh_cells[0][1]
    mesh = meshio.Mesh(pts, [("hexahedron", hexes[:1]), ("tetra", hex_to_tets(pts, hexes[1:]))])
    s = ffdem.from_meshio(mesh)
    at_hex = s.contacts.pairs[:, 0] == 0
    assert at_hex.sum() == 2
    np.testing.assert_allclose(s.contacts.areas[at_hex], [0.5, 0.5], rtol=1e-12)
    np.testing.assert_allclose(s.contacts.normals[at_hex], [[1, 0, 0], [1, 0, 0]], atol=1e-14)
    # Closed surfaces: every block's boundary + contacts enclose its volume.
    np.testing.assert_allclose(s.boundary.areas.sum(), 10.0, rtol=1e-12)


def test_from_meshio_merges_duplicated_nodes_into_contacts() -> None:
    """Blocks with their own copies of the nodes (joints as coincident faces) get contacts
    through coincident-point merging; without merging, the overlap is reported."""
    g = ffdem.box_grid((3, 2, 1), 1.0)
    pts, hexes = g.mesh_points, g.mesh_cells[0][1]
    own_pts = pts[hexes.ravel()]
    own_cells = np.arange(len(own_pts)).reshape(hexes.shape)
    s = ffdem.from_meshio(meshio.Mesh(own_pts, [("hexahedron", own_cells)]))
    assert s.contacts.n_contacts == g.contacts.n_contacts
    np.testing.assert_array_equal(
        np.sort(s.contacts.pairs, axis=0), np.sort(g.contacts.pairs, axis=0)
    )
    # Without merging, the coincident faces are found as overlapping faces: the same contacts.
    t = ffdem.from_meshio(meshio.Mesh(own_pts, [("hexahedron", own_cells)]), merge_tol=0.0)
    np.testing.assert_array_equal(
        np.sort(t.contacts.pairs, axis=0), np.sort(g.contacts.pairs, axis=0)
    )
    np.testing.assert_allclose(t.contacts.areas, 1.0, rtol=1e-12)
    assert t.boundary.n_faces == g.boundary.n_faces


def test_from_meshio_rejects_cells_with_coincident_vertices() -> None:
    """Merging must not collapse a cell: coincident vertices of one cell are an error."""
    pts, hexes = _cube_hex()
    v6 = hexes[0, 6]
    pts = np.vstack([pts, pts[v6] + 1e-12])  # a distinct point 1e-12 m from node v6
    hexes[0, 6] = len(pts) - 1
    hexes[0, 7] = v6
    with pytest.raises(InputError, match="coincident vertices"):
        ffdem.from_meshio(meshio.Mesh(pts, [("hexahedron", hexes)]))


def _closure_and_outward(s: ffdem.BlockSystem) -> None:
    tot = np.zeros((s.n_blocks, 3))
    a, b = s.contacts.pairs.T
    av = s.contacts.normals * s.contacts.areas[:, None]
    np.add.at(tot, a, av)
    np.add.at(tot, b, -av)
    np.add.at(tot, s.boundary.blocks, s.boundary.normals * s.boundary.areas[:, None])
    np.testing.assert_allclose(tot, 0.0, atol=1e-12)
    d = s.centroids[b] - s.centroids[a]
    assert np.all(np.einsum("ij,ij->i", d, s.contacts.normals) > 0)
    out = s.boundary.centroids - s.centroids[s.boundary.blocks]
    assert np.all(np.einsum("ij,ij->i", out, s.boundary.normals) > 0)


def test_mixed_cell_mesh_geometry() -> None:
    """Pyramids, wedges and a hex (and a tet mesh): closed block surfaces, normals from a
    to b and outward, volumes summing to the box."""
    from conftest import mixed_mesh

    s = ffdem.from_meshio(mixed_mesh())
    assert s.n_blocks == 6 + 4 + 1
    np.testing.assert_allclose(s.volumes.sum(), 4.0, rtol=1e-12)
    np.testing.assert_allclose(s.boundary.areas.sum(), 16.0, rtol=1e-12)
    _closure_and_outward(s)
    g = ffdem.box_grid((2, 2, 2), 1.0)
    tets = hex_to_tets(g.mesh_points, g.mesh_cells[0][1])
    _closure_and_outward(ffdem.from_meshio(meshio.Mesh(g.mesh_points, [("tetra", tets)])))


def test_from_meshio_rejects_infinite_coordinates_and_overlapping_cells() -> None:
    """inf is as bad as NaN; a duplicated cell shares all its faces on the same side."""
    pts, hexes = _cube_hex()
    bad = pts.copy()
    bad[5, 0] = np.inf
    with pytest.raises(InputError, match="mesh point 5 has a non-finite"):
        ffdem.from_meshio(meshio.Mesh(bad, [("hexahedron", hexes)]))
    with pytest.raises(InputError, match="cells 0 and 1 share the face .* same side"):
        ffdem.from_meshio(meshio.Mesh(pts, [("hexahedron", np.vstack([hexes[:1], hexes[:1]]))]))


def test_small_cells_next_to_large_ones_are_valid() -> None:
    """Degeneracy is judged per cell: a 1 cm cube is valid in a mesh 1 km across."""
    g = ffdem.box_grid((2, 1, 1), 0.01)
    far = ffdem.box_grid((1, 1, 1), 10.0, origin=(1000.0, 0, 0))
    pts = np.vstack([g.mesh_points, far.mesh_points])
    cells = np.vstack([g.mesh_cells[0][1], far.mesh_cells[0][1] + len(g.mesh_points)])
    s = ffdem.from_meshio(meshio.Mesh(pts, [("hexahedron", cells)]))
    np.testing.assert_allclose(s.volumes, [1e-6, 1e-6, 1000.0])


def test_caller_arrays_are_not_frozen_and_system_is() -> None:
    """The system copies its inputs: the user's mesh stays writable, the system's groups not."""
    g = ffdem.box_grid((2, 1, 1), 1.0)
    mesh = meshio.Mesh(np.array(g.mesh_points), [("hexahedron", np.array(g.mesh_cells[0][1]))])
    s = ffdem.from_meshio(mesh)
    assert mesh.points.flags.writeable and mesh.cells[0].data.flags.writeable
    with pytest.raises(ValueError):
        s.mesh_cells[0][1][0, 0] = 3
    with pytest.raises(TypeError):
        s.cell_sets["x"] = np.array([0])  # type: ignore[index]
