"""VTU/PVD output read back with VTK's own XML reader (what ParaView runs).

meshio reading its own files back would not catch a node order or a field
layout that VTK reads differently, so every check here goes through
``vtkXMLUnstructuredGridReader`` and VTK's own filters (Warp By Vector, cell
sizes).
"""

from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np
import pytest
from conftest import mixed_mesh

import ffdem
from ffdem.io import points_path
from ffdem.io.cells import block_cells, vtk_order

vtk = pytest.importorskip("vtk")
from vtk.util.numpy_support import vtk_to_numpy  # noqa: E402


def read(path: Path):
    reader = vtk.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    return reader.GetOutput()


def arrays(data) -> dict[str, np.ndarray]:
    return {
        data.GetArrayName(i): vtk_to_numpy(data.GetArray(i))
        for i in range(data.GetNumberOfArrays())
    }


def units(path: Path) -> list[str]:
    """The ``name: unit`` lines of the comment at the top of a written file."""
    text = Path(path).read_text()
    block = text[text.index("<!--units") : text.index("-->", text.index("<!--units"))]
    return [line.strip() for line in block.splitlines()[1:]]


def cell_volumes(grid) -> np.ndarray:
    f = vtk.vtkCellSizeFilter()
    f.SetInputData(grid)
    f.ComputeVolumeOn()
    f.Update()
    return vtk_to_numpy(f.GetOutput().GetCellData().GetArray("Volume"))


def warp(grid, name: str) -> np.ndarray:
    """Points after VTK's Warp By Vector on point array ``name`` (scale 1)."""
    grid.GetPointData().SetActiveVectors(name)
    f = vtk.vtkWarpVector()
    f.SetInputData(grid)
    f.SetScaleFactor(1.0)
    f.Update()
    return vtk_to_numpy(f.GetOutput().GetPoints().GetData())


def rocking_wall(law):
    """A 1 × 1 × 3 column under its weight and a lateral top force (rocks and rotates)."""
    s = ffdem.box_grid((1, 1, 3), 1.0, face_points=3)
    m = ffdem.Model(s, law)
    m.fix(s.centroids[:, 2] < 1)
    m.add_gravity(2000.0)
    m.add_force(s.centroids[:, 2] > 2, (1.0e4, 0, 0))
    return m


@pytest.fixture(scope="module")
def pushed():
    """Elastic blocks with rotations large against their translations."""
    s = ffdem.box_grid((3, 2, 2), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    m.fix(s.cell_sets["boundary-z"])
    m.add_force(s.cell_sets["boundary+z"], (1e4, 0, -1e4))
    return m, ffdem.solve(m)


def test_warped_block_vertex_sits_at_x_plus_u_plus_theta_cross_r(pushed, tmp_path) -> None:
    # Why: Warp By Vector must show rotating blocks, not only translations.
    m, r = pushed
    s = m.system
    blocks_file, _ = ffdem.write_vtu(tmp_path / "w.vtu", m, r)
    g = read(blocks_file)
    pd, cd = arrays(g.GetPointData()), arrays(g.GetCellData())
    x = vtk_to_numpy(g.GetPoints().GetData())
    assert g.GetNumberOfCells() == s.n_blocks and len(x) == 8 * s.n_blocks  # own vertices
    b = pd["block_id"]
    expected = x + r.displacement[b] + np.cross(r.rotation[b], x - s.centroids[b])
    np.testing.assert_allclose(warp(g, "displacement"), expected, rtol=0, atol=1e-15)
    rot = np.cross(r.rotation[b], x - s.centroids[b])
    assert np.abs(rot).max() > 0.1 * np.abs(r.displacement).max()  # the rotations matter here
    np.testing.assert_allclose(cd["displacement"], r.displacement)
    np.testing.assert_allclose(cd["stress"].reshape(-1, 3, 3), r.stress)
    np.testing.assert_array_equal(cd["fixed_dofs"], m.constrained.sum(axis=1))
    assert np.all(cell_volumes(g) > 0)
    np.testing.assert_allclose(cell_volumes(g), s.volumes)
    assert "displacement: m" in units(blocks_file)
    assert "stress: Pa (tension positive)" in units(blocks_file)
    assert meshio.read(blocks_file).point_data["displacement"].shape == (len(x), 3)


def test_contacts_warp_with_the_mean_motion_of_their_two_blocks(pushed, tmp_path) -> None:
    # Why: contacts drawn over warped blocks must move with them.
    m, r = pushed
    s = m.system
    _, contacts_file = ffdem.write_vtu(tmp_path / "w.vtu", m, r)
    g = read(contacts_file)
    pd, cd = arrays(g.GetPointData()), arrays(g.GetCellData())
    x = vtk_to_numpy(g.GetPoints().GetData())
    a, b = s.contacts.pairs[pd["contact_id"]].T
    ua = r.displacement[a] + np.cross(r.rotation[a], x - s.centroids[a])
    ub = r.displacement[b] + np.cross(r.rotation[b], x - s.centroids[b])
    np.testing.assert_allclose(warp(g, "displacement"), x + (ua + ub) / 2, rtol=0, atol=1e-15)
    np.testing.assert_allclose(pd["jump"], ub - ua, rtol=0, atol=1e-18)
    ids = cd["contact_id"]
    np.testing.assert_allclose(cd["normal_stress"], r.contact_normal_stress[ids])
    np.testing.assert_array_equal(cd["block_a"], s.contacts.pairs[ids, 0])
    np.testing.assert_array_equal(cd["stick_fraction"], 1.0)  # elastic: every point sticks
    assert "normal_stress: Pa (tension positive)" in units(contacts_file)


@pytest.mark.parametrize(
    "law",
    [
        ffdem.NoTension(1e9, 1e9),
        ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=30, cohesion=0),
    ],
    ids=["no-tension", "mohr-coulomb"],
)
def test_point_cloud_has_the_states_and_tractions_of_every_face_point(law, tmp_path) -> None:
    # Why: a contact's `state` is its worst point; users need the points themselves.
    m = rocking_wall(law)
    r = ffdem.solve(m, steps=4)
    s = m.system
    c = s.contacts
    blocks_file, contacts_file = ffdem.write_vtu(tmp_path / "w", m, r)
    g = read(points_path(blocks_file))
    pd = arrays(g.GetPointData())
    assert g.GetNumberOfCells() == len(c.qp_points)  # vertex cells
    np.testing.assert_allclose(vtk_to_numpy(g.GetPoints().GetData()), c.qp_points)
    state = pd["state"]
    np.testing.assert_array_equal(state, r.point_state)
    assert len(np.unique(state)) > 1  # the scene really mixes states
    # The tractions written reproduce the solve's own face means (computed independently).
    w = c.qp_weights
    sn = np.bincount(c.qp_face, w * pd["normal_traction"]) / c.areas
    np.testing.assert_allclose(sn, r.contact_normal_stress, rtol=1e-9)
    np.testing.assert_allclose(
        pd["normal_traction"], np.einsum("qd,qd->q", pd["traction"], c.normals[c.qp_face])
    )
    assert np.all(pd["normal_traction"][state == 2] == 0)  # open points carry nothing
    # Per-contact fractions: the area share of each state, and they add up to 1.
    cd = arrays(read(contacts_file).GetCellData())
    ids = cd["contact_id"]
    total = cd["stick_fraction"] + cd["slip_fraction"] + cd["open_fraction"]
    np.testing.assert_allclose(total, 1.0)
    open_share = np.bincount(c.qp_face, w * (state == 2)) / c.areas
    np.testing.assert_allclose(cd["open_fraction"], open_share[ids])
    np.testing.assert_array_equal(cd["state"] == 2, cd["open_fraction"] > 0)


def test_wedges_are_written_in_vtk_node_order(tmp_path) -> None:
    # Why: issue 16 item 5, wedges were written inside out (negative volumes in ParaView).
    s = ffdem.from_meshio(mixed_mesh())
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    blocks_file, _ = ffdem.write_vtu(tmp_path / "mixed.vtu", m)
    g = read(blocks_file)
    types = {g.GetCellType(i) for i in range(g.GetNumberOfCells())}
    assert vtk.VTK_WEDGE in types and vtk.VTK_PYRAMID in types
    np.testing.assert_allclose(cell_volumes(g), s.volumes, rtol=1e-12)


@pytest.mark.parametrize("cell_type", ["tetra", "pyramid", "wedge", "hexahedron"])
def test_vtk_order_flips_mirrored_cells_only(cell_type) -> None:
    # Why: the orientation is read from the coordinates, so either input convention works.
    from ffdem.io.cells import FLIP

    unit = {
        "tetra": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
        "pyramid": [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 1]],
        "wedge": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [0, 1, 1]],
        "hexahedron": [
            [0, 0, 0],
            [1, 0, 0],
            [1, 1, 0],
            [0, 1, 0],
            [0, 0, 1],
            [1, 0, 1],
            [1, 1, 1],
            [0, 1, 1],
        ],
    }[cell_type]
    pts = np.array(unit, dtype=float)
    good = np.arange(len(pts))[None, :]
    mirrored = good[:, list(FLIP[cell_type][2])]
    np.testing.assert_array_equal(vtk_order(cell_type, pts, good), good)
    np.testing.assert_array_equal(vtk_order(cell_type, pts, mirrored), good)


def test_polyhedron_cells_get_their_own_vertices_and_mix_with_others(tmp_path) -> None:
    # Why: polyhedron blocks (meshio `polyhedron` cells) must warp like the others.
    g0 = ffdem.box_grid((2, 1, 1), 1.0)
    pts = np.array(g0.mesh_points)
    hexes = np.array(g0.mesh_cells[0][1])
    from ffdem.geometry.meshio_import import CELL_FACES

    cube = [hexes[1][list(f)] for f in CELL_FACES["hexahedron"]]  # the second cube as faces
    cells = block_cells(pts, [("hexahedron", hexes[:1]), ("polyhedron8", [cube])])
    assert [t for t, _ in cells.cells] == ["polyhedron", "polyhedron"]
    np.testing.assert_array_equal(cells.point_block, [0] * 8 + [1] * 8)
    out = tmp_path / "poly.vtu"
    meshio.write(out, meshio.Mesh(cells.points, cells.cells), file_format="vtu")
    g = read(out)
    assert g.GetNumberOfPoints() == 16
    assert {g.GetCellType(i) for i in range(2)} == {vtk.VTK_POLYHEDRON}
    np.testing.assert_allclose(cell_volumes(g), 1.0)


def test_model_without_contacts_writes_valid_empty_companions(tmp_path) -> None:
    # Why: issue 16 item 10, one block gave meshio's ValueError.
    s = ffdem.box_grid((1, 1, 1), 1.0)
    m = ffdem.Model(s, ffdem.Elastic(1e9, 1e9))
    m.fix([0])
    r = ffdem.solve(m)
    blocks_file, contacts_file = ffdem.write_vtu(tmp_path / "one", m, r)
    assert read(blocks_file).GetNumberOfCells() == 1
    assert read(contacts_file).GetNumberOfCells() == 0
    assert read(points_path(blocks_file)).GetNumberOfCells() == 0


def test_write_vtu_bad_arguments_raise_input_error_naming_them(pushed, tmp_path) -> None:
    # Why: issue 16 item 10, bare OSError/ValueError/TypeError before.
    m, r = pushed
    other = ffdem.Model(ffdem.box_grid((2, 2, 2), 1.0), ffdem.Elastic(1e9, 1e9))
    with pytest.raises(ffdem.InputError, match="result belongs to another model"):
        ffdem.write_vtu(tmp_path / "x.vtu", other, r)
    with pytest.raises(ffdem.InputError, match="does not exist"):
        ffdem.write_vtu(tmp_path / "missing" / "x.vtu", m, r)
    (tmp_path / "d.vtu").mkdir()
    with pytest.raises(ffdem.InputError, match="is a directory"):
        ffdem.write_vtu(tmp_path / "d.vtu", m, r)
    with pytest.raises(ffdem.InputError, match="is a directory"):
        ffdem.write_vtu(tmp_path, m, r)
    (tmp_path / "file").write_text("")
    with pytest.raises(ffdem.InputError, match="is not a directory"):
        ffdem.write_vtu(tmp_path / "file" / "x.vtu", m, r)
    with pytest.raises(ffdem.InputError, match="path must be a str or path-like, got int"):
        ffdem.write_vtu(123, m, r)  # type: ignore[arg-type]
    with pytest.raises(ffdem.InputError, match="model must be an ffdem.Model"):
        ffdem.write_vtu(tmp_path / "x.vtu", r, r)  # type: ignore[arg-type]
    with pytest.raises(ffdem.InputError, match="result must be an ffdem.Result"):
        ffdem.write_vtu(tmp_path / "x.vtu", m, "r")  # type: ignore[arg-type]


def test_step_recorder_keeps_every_newton_step_as_the_solve_had_it(tmp_path) -> None:
    # Why: a time series must show each step's real state (the callback gives no states).
    m = rocking_wall(
        ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=30, cohesion=3e3, tensile_strength=5e3)
    )
    steps = ffdem.io.StepRecorder(m)
    r = ffdem.solve(m, steps=4, max_step=0.25, callback=steps)
    assert len(steps.results) == len(r.history) >= 4
    last = steps.results[-1]
    np.testing.assert_array_equal(last.point_state, r.point_state)
    np.testing.assert_allclose(last.displacement, r.displacement, rtol=0, atol=1e-15)
    np.testing.assert_allclose(last.contact_normal_stress, r.contact_normal_stress, rtol=1e-12)
    np.testing.assert_array_equal(last.contact_state, r.contact_state)
    lam = [s.load_factor for s in steps.results]
    assert lam == [h["load_factor"] for h in r.history]
    # Each step's states come from the replay, and the states change along the path.
    assert len({tuple(s.point_state) for s in steps.results}) > 1


def test_write_pvd_lists_every_step_with_its_load_factor(tmp_path) -> None:
    # Why: ParaView's time slider over the load steps of a nonlinear solve.
    import xml.etree.ElementTree as ET

    m = rocking_wall(ffdem.NoTension(1e9, 1e9))
    steps = ffdem.io.StepRecorder(m)
    ffdem.solve(m, steps=4, max_step=0.25, callback=steps)
    blocks_pvd, contacts_pvd = ffdem.write_pvd(tmp_path / "rock", m, steps.results)
    assert blocks_pvd.name == "rock.pvd" and contacts_pvd.name == "rock_contacts.pvd"
    for pvd, kind in [
        (blocks_pvd, ""),
        (contacts_pvd, "_contacts"),
        (tmp_path / "rock_points.pvd", "_points"),
    ]:
        sets = ET.parse(pvd).getroot().find("Collection").findall("DataSet")
        assert [float(d.get("timestep")) for d in sets] == [s.load_factor for s in steps.results]
        for d, res in zip(sets, steps.results, strict=True):
            f = tmp_path / d.get("file")
            assert f.name.endswith(kind + ".vtu")
            g = read(f)
            assert g.GetNumberOfPoints() > 0
            if kind == "":
                np.testing.assert_allclose(
                    arrays(g.GetCellData())["displacement"], res.displacement
                )
            if kind == "_points":
                np.testing.assert_array_equal(arrays(g.GetPointData())["state"], res.point_state)


def test_write_pvd_bad_arguments(pushed, tmp_path) -> None:
    # Why: times must increase for ParaView; staged results all end at λ = 1.
    m, r = pushed
    with pytest.raises(ffdem.InputError, match="must be finite and increasing"):
        ffdem.write_pvd(tmp_path / "s.pvd", m, [r, r])
    out, _ = ffdem.write_pvd(tmp_path / "s.pvd", m, [r, r], times=[0, 1])
    assert out.exists()
    with pytest.raises(ffdem.InputError, match="non-empty sequence"):
        ffdem.write_pvd(tmp_path / "s.pvd", m, [])
    with pytest.raises(ffdem.InputError, match="non-empty sequence"):
        ffdem.write_pvd(tmp_path / "s.pvd", m, r)  # type: ignore[arg-type]
    with pytest.raises(ffdem.InputError, match=r"times has 1 values for 2 results"):
        ffdem.write_pvd(tmp_path / "s.pvd", m, [r, r], times=[0])
    other = ffdem.Model(ffdem.box_grid((1, 1, 2), 1.0), ffdem.Elastic(1e9, 1e9))
    with pytest.raises(ffdem.InputError, match=r"results\[0\] belongs to another model"):
        ffdem.write_pvd(tmp_path / "s.pvd", other, [r])
    with pytest.raises(ffdem.InputError, match="does not exist"):
        ffdem.write_pvd(tmp_path / "no" / "s.pvd", m, [r])
