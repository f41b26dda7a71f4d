"""from_meshio: meshio's wedge order from files, thin cells, bad arguments (regressions)."""

from __future__ import annotations

import meshio
import numpy as np
import pytest

import ffdem
from ffdem import InputError

# A unit wedge in meshio's (VTK's and Gmsh's) order: (0, 1, 2) counter-clockwise seen from
# the top triangle (3, 4, 5).
WEDGE_PTS = np.array(
    [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [0, 1, 1]], dtype=float
)


@pytest.mark.parametrize("fmt,ext", [("vtk", ".vtk"), ("vtu", ".vtu"), ("gmsh", ".msh")])
def test_wedge_mesh_written_by_meshio_is_accepted(tmp_path, fmt: str, ext: str) -> None:
    """Issue: every wedge mesh read from a file was refused as inverted. Two wedges
    (a unit cube cut along its diagonal) written as VTK, VTU and Gmsh and read back: the
    volumes are 1/2 each and they share the diagonal face."""
    pts = np.vstack([WEDGE_PTS, [[1, 1, 0], [1, 1, 1]]])
    cells = np.array([[0, 1, 2, 3, 4, 5], [1, 6, 2, 4, 7, 5]])
    path = tmp_path / f"wedges{ext}"
    mesh = meshio.Mesh(pts, [("wedge", cells)])
    if fmt == "gmsh":
        meshio.write(path, mesh, file_format="gmsh22", binary=False)
    else:
        meshio.write(path, mesh)
    s = ffdem.from_meshio(path)
    np.testing.assert_allclose(s.volumes, [0.5, 0.5], rtol=1e-12)
    np.testing.assert_allclose(s.contacts.areas, [np.sqrt(2.0)], rtol=1e-12)
    np.testing.assert_allclose(s.boundary.areas.sum(), 6.0, rtol=1e-12)


def test_wedge_in_the_other_order_is_inverted() -> None:
    """The mirrored node order ([0, 2, 1, 3, 5, 4]) is an inverted wedge: InputError."""
    with pytest.raises(InputError, match="cell 0 has non-positive volume"):
        ffdem.from_meshio(meshio.Mesh(WEDGE_PTS, [("wedge", np.array([[0, 2, 1, 3, 5, 4]]))]))


def test_thin_slab_and_flat_tetra_are_valid_cells() -> None:
    """Issue: a 1 × 1 × 1e-7 m joint-filling slab and a tetra of height 1e-6 were refused as
    'cell 0 overlaps cell 0' (a cell's own opposite faces looked like an unmatched pair)."""
    g = ffdem.box_grid((1, 1, 1), (1.0, 1.0, 1e-7))
    slab = ffdem.from_meshio(meshio.Mesh(g.mesh_points, [("hexahedron", g.mesh_cells[0][1])]))
    np.testing.assert_allclose(slab.volumes, [1e-7], rtol=1e-12)
    assert slab.contacts.n_contacts == 0 and slab.boundary.n_faces == 6
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.3, 0.3, 1e-6]])
    tet = ffdem.from_meshio(meshio.Mesh(pts, [("tetra", np.array([[0, 1, 2, 3]]))]))
    np.testing.assert_allclose(tet.volumes, [1e-6 / 6], rtol=1e-9)
    # Two slabs stacked: one contact, no spurious one between their outer faces.
    g2 = ffdem.box_grid((1, 1, 2), (1.0, 1.0, 1e-7))
    two = ffdem.from_meshio(meshio.Mesh(g2.mesh_points, [("hexahedron", g2.mesh_cells[0][1])]))
    assert two.contacts.pairs.tolist() == [[0, 1]]


def test_from_meshio_bad_arguments_name_the_item(tmp_path) -> None:
    """Issue: an empty cell block gave ValueError, a non-mesh AttributeError and a missing
    file meshio's ReadError; each is an InputError naming the item now."""
    g = ffdem.box_grid((1, 1, 1), 1.0)
    mesh = meshio.Mesh(
        g.mesh_points,
        [("hexahedron", g.mesh_cells[0][1]), ("tetra", np.zeros((0, 4), dtype=int))],
    )
    with pytest.raises(InputError, match=r"cell block 1 \(tetra\) has no cells"):
        ffdem.from_meshio(mesh)
    with pytest.raises(InputError, match="must be a meshio.Mesh or a path.*got int"):
        ffdem.from_meshio(42)
    with pytest.raises(InputError, match="must be a meshio.Mesh or a path.*got dict"):
        ffdem.from_meshio({"points": g.mesh_points})
    missing = tmp_path / "nope.vtu"
    with pytest.raises(InputError, match="nope.vtu' does not exist"):
        ffdem.from_meshio(missing)
    junk = tmp_path / "junk.vtu"
    junk.write_bytes(b"\x00garbage")
    with pytest.raises(InputError, match="junk.vtu' cannot be read by meshio"):
        ffdem.from_meshio(junk)
    with pytest.raises(InputError, match=r"cell block 0 \(tetra\) must be integer"):
        ffdem.from_meshio(meshio.Mesh(g.mesh_points, [("tetra", np.zeros((1, 3), dtype=int))]))


def test_polyhedron_cells_from_meshio() -> None:
    """meshio polyhedron cells (VTK polyhedra) are blocks: a cube as one polyhedron next to
    a hexahedron conforming with it."""
    g = ffdem.box_grid((2, 1, 1), 1.0)
    hexes = g.mesh_cells[0][1]
    from ffdem.geometry.meshio_import import CELL_FACES

    cube = [hexes[1][list(f)] for f in CELL_FACES["hexahedron"]]
    mesh = meshio.Mesh(g.mesh_points, [("hexahedron", hexes[:1]), ("polyhedron8", [cube])])
    s = ffdem.from_meshio(mesh)
    np.testing.assert_allclose(s.volumes, [1.0, 1.0])
    assert s.contacts.pairs.tolist() == [[0, 1]]
    bad = [f[::-1] for f in cube]
    with pytest.raises(InputError, match="cell 1 has non-positive volume"):
        ffdem.from_meshio(
            meshio.Mesh(g.mesh_points, [("hexahedron", hexes[:1]), ("polyhedron8", [bad])])
        )
    with pytest.raises(InputError, match="cell 1 is not closed"):
        ffdem.from_meshio(
            meshio.Mesh(g.mesh_points, [("hexahedron", hexes[:1]), ("polyhedron8", [cube[:5]])])
        )


def test_hanging_nodes_two_to_one_hex_refinement() -> None:
    """A coarse hexahedron against four fine ones (hanging nodes on the shared face):
    four contacts of a quarter of the face each, none left as boundary, and a rigid
    motion strains none of them."""
    from ffdem.assembly import face_frame_D, internal_force

    coarse = ffdem.box_grid((1, 1, 1), 1.0)
    fine = ffdem.box_grid((1, 2, 2), (0.5, 0.5, 0.5), origin=(1.0, 0.0, 0.0))
    pts = np.vstack([coarse.mesh_points, fine.mesh_points])
    cells = np.vstack([coarse.mesh_cells[0][1], fine.mesh_cells[0][1] + len(coarse.mesh_points)])
    s = ffdem.from_meshio(meshio.Mesh(pts, [("hexahedron", cells)]))
    to_coarse = s.contacts.pairs[:, 0] == 0
    assert to_coarse.sum() == 4
    np.testing.assert_allclose(s.contacts.areas[to_coarse], 0.25, rtol=1e-12)
    at_x1 = np.isclose(s.boundary.centroids[:, 0], 1.0) & (np.abs(s.boundary.normals[:, 0]) > 0.5)
    assert not at_x1.any()
    D = face_frame_D(
        s.contacts.normals, np.full(s.contacts.n_contacts, 1e9), np.full(s.contacts.n_contacts, 4e8)
    )
    R = np.array([0.01, -0.02, 0.03])
    q = np.hstack([[1.0, 2.0, 3.0] + np.cross(R, s.centroids), np.broadcast_to(R, (s.n_blocks, 3))])
    assert np.abs(internal_force(s, q, D)).max() <= 1e-12 * 1e9 * 0.25 * np.abs(q).max()


def test_scikit_fem_hex_mesh_mirrored_or_not_imports_with_positive_volumes(caplog) -> None:
    """Issue: a scikit-fem hexahedral mesh was refused as inverted instead of reoriented.
    skfem.MeshHex().refined(1) through skfem.io.meshio, as it is and mirrored (x -> -x: every
    hexahedron numbered the mirrored way): eight blocks of 1/8 m³ each, summing to the mesh
    volume, with VTK-ordered mesh_cells; and scikit-fem's own node order is refused by name."""
    skfem = pytest.importorskip("skfem")
    from skfem.io.meshio import to_meshio

    from ffdem.geometry.meshio_import import SKFEM_HEX_TO_VTK, _hex_volumes

    base = skfem.MeshHex().refined(1)
    mirrored = skfem.MeshHex(base.p * np.array([[-1.0], [1.0], [1.0]]), base.t)
    for mesh, n_mirrored in [(base, 0), (mirrored, 8)]:
        mio = to_meshio(mesh)
        caplog.clear()
        with caplog.at_level("INFO", logger="ffdem.geometry.meshio_import"):
            s = ffdem.from_meshio(mio)
        assert ("the 8 hexahedra of cell block 0" in caplog.text) == (n_mirrored == 8)
        assert np.all(s.volumes > 0)
        np.testing.assert_allclose(s.volumes, 0.125, rtol=1e-12)
        np.testing.assert_allclose(s.volumes.sum(), 1.0, rtol=1e-12)  # the unit cube
        assert s.contacts.n_contacts == 12
        np.testing.assert_allclose(s.boundary.areas.sum(), 6.0, rtol=1e-12)
        cells = s.mesh_cells[0][1]
        assert np.all(_hex_volumes(s.mesh_points, cells) > 0)  # written in VTK's order
        centre = 0.5 * (mio.points.min(axis=0) + mio.points.max(axis=0))
        outward = np.einsum("ij,ij->i", s.boundary.normals, s.boundary.centroids - centre)
        assert np.all(outward > 0)  # boundary normals point out of the cube
    # scikit-fem's own MeshHex.t order is not VTK's (its faces cross): refused, naming the
    # permutation, which then imports.
    raw = meshio.Mesh(base.p.T, [("hexahedron", base.t.T)])
    with pytest.raises(InputError, match=r"scikit-fem's own MeshHex.t order.*to_meshio"):
        ffdem.from_meshio(raw)
    fixed = ffdem.from_meshio(
        meshio.Mesh(base.p.T, [("hexahedron", base.t.T[:, SKFEM_HEX_TO_VTK])])
    )
    np.testing.assert_allclose(fixed.volumes.sum(), 1.0, rtol=1e-12)


def test_reoriented_hexahedra_are_still_checked() -> None:
    """Renumbering mirrored hexahedra must not hide a bad mesh: a mirrored cell among
    right-handed ones is an inverted cell (refused), so is one cell given twice, once in
    each order, and a mirrored flat cell is still degenerate. A block mirrored
    throughout is renumbered back to VTK's order."""
    from ffdem.geometry.meshio_import import HEX_MIRROR

    g = ffdem.box_grid((2, 1, 1), 1.0)
    cells = g.mesh_cells[0][1]
    mixed = np.vstack([cells[:1], cells[1:, HEX_MIRROR]])
    with pytest.raises(InputError, match="cell 1 has non-positive volume"):
        ffdem.from_meshio(meshio.Mesh(g.mesh_points, [("hexahedron", mixed)]))
    twice = np.vstack([cells[:1], cells[:1, HEX_MIRROR]])
    with pytest.raises(InputError, match="cell 1 has non-positive volume"):
        ffdem.from_meshio(meshio.Mesh(g.mesh_points, [("hexahedron", twice)]))
    flat = g.mesh_points.copy()
    flat[:, 2] = 0.0
    with pytest.raises(InputError, match="non-positive volume|coincident"):
        ffdem.from_meshio(meshio.Mesh(flat, [("hexahedron", cells[:, HEX_MIRROR])]))
    both = ffdem.from_meshio(meshio.Mesh(g.mesh_points, [("hexahedron", cells[:, HEX_MIRROR])]))
    np.testing.assert_allclose(both.volumes, [1.0, 1.0])
    assert both.contacts.pairs.tolist() == [[0, 1]]
    np.testing.assert_array_equal(both.mesh_cells[0][1], cells)  # back to VTK's order
