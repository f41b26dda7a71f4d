"""from_polyhedra and non-conforming face-to-face contacts (overlapping faces)."""

from __future__ import annotations

import meshio
import numpy as np
import pytest
import shapely
from conftest import global_K
from polyhedra_helpers import BOX_FACES, boxes, wall_bounds
from scipy.spatial import ConvexHull

import ffdem
from ffdem import InputError

KN, KS = 1.0e9, 4.0e8


def _grid_as_polyhedra(g: ffdem.BlockSystem) -> ffdem.BlockSystem:
    hexes = g.mesh_cells[0][1]
    faces = [[h[list(f)].tolist() for f in BOX_FACES] for h in hexes]
    return ffdem.from_polyhedra(g.mesh_points, faces)


def test_box_grid_as_polyhedra_and_hexahedra_gives_identical_K() -> None:
    """Conforming meshes keep today's contacts: the same boxes through from_polyhedra and
    from_meshio give box_grid's contacts (same order in from_meshio and from_polyhedra)
    and the same K to round-off."""
    g = ffdem.box_grid((3, 2, 2), (1.0, 0.7, 1.3), origin=(2.0, -1.0, 0.5))
    p = _grid_as_polyhedra(g)
    h = ffdem.from_meshio(meshio.Mesh(g.mesh_points, [("hexahedron", g.mesh_cells[0][1])]))
    np.testing.assert_array_equal(p.contacts.pairs, h.contacts.pairs)
    np.testing.assert_allclose(p.contacts.qp_points, h.contacts.qp_points, rtol=0, atol=1e-15)
    Kg, _ = global_K(ffdem.Model(g, ffdem.Elastic(KN, KS)))
    for s in (p, h):
        np.testing.assert_allclose(s.volumes, g.volumes, rtol=1e-14)
        np.testing.assert_allclose(s.centroids, g.centroids, rtol=0, atol=1e-14)
        # Same contacts as box_grid (its order differs: match by pair).
        key = lambda q: np.lexsort(q.T[::-1])  # noqa: E731
        np.testing.assert_array_equal(
            s.contacts.pairs[key(s.contacts.pairs)], g.contacts.pairs[key(g.contacts.pairs)]
        )
        assert s.boundary.n_faces == g.boundary.n_faces
        K, _ = global_K(ffdem.Model(s, ffdem.Elastic(KN, KS)))
        assert abs(K - Kg).max() <= 1e-12 * abs(Kg).max()


def _wall_model(bounds, p=None):
    verts, faces = boxes(bounds)
    s = ffdem.from_polyhedra(verts, faces)
    m = ffdem.Model(s, ffdem.Elastic(KN, KS))
    m.fix([0])
    return s, m


def test_running_bond_wall_uniform_pressure_exact_stress_and_bed_areas() -> None:
    """A running-bond wall (every brick on two bricks, non-conforming bed joints) on a fixed
    foundation under a uniform top pressure p: the exact answer is a uniform compression,
    so every brick's σ_zz = −p (1e-12 relative) and each bed joint's contact area is the
    plan area of the wall (the overlaps tile it)."""
    nb, nc, brick = 4, 5, (0.4, 0.2, 0.1)
    bounds, _ = wall_bounds(nb, nc, brick)
    s, m = _wall_model(bounds)
    p = 2.5e5
    top = (s.boundary.normals[:, 2] > 0.5) & (s.boundary.centroids[:, 2] > nc * brick[2] - 1e-9)
    m.add_traction(top, (0.0, 0.0, -p))
    r = ffdem.solve(m)
    np.testing.assert_allclose(r.stress[1:, 2, 2], -p, rtol=1e-12)
    others = r.stress[1:].reshape(-1, 9)[:, [0, 1, 3, 4, 5, 7]]
    assert np.abs(others).max() <= 1e-12 * p
    plan = nb * brick[0] * brick[1]
    bed = np.abs(s.contacts.normals[:, 2]) > 0.5
    for k in range(nc):
        at = bed & np.isclose(s.contacts.centroids[:, 2], k * brick[2])
        np.testing.assert_allclose(s.contacts.areas[at].sum(), plan, rtol=1e-12)
    # Odd courses have their bricks on two bricks each: more bed contacts than bricks.
    assert bed.sum() > len(bounds) - 1


def test_non_conforming_wall_matches_half_brick_wall_with_stiff_internal_joints() -> None:
    """The same wall built conforming from half-bricks, whose joints inside a brick are 10⁶
    times stiffer (nearly rigid bricks), must give the non-conforming wall's displacements
    (1e-5 relative) under gravity and a lateral top load: the overlaps are the contacts."""
    nb, nc = 3, 4
    bounds, brick_of = wall_bounds(nb, nc)
    hb, hbrick_of = wall_bounds(nb, nc, halves=True)
    s, m = _wall_model(bounds)
    t, n = _wall_model(hb)
    internal = hbrick_of[t.contacts.pairs[:, 0]] == hbrick_of[t.contacts.pairs[:, 1]]
    internal &= hbrick_of[t.contacts.pairs[:, 0]] >= 0
    n.set_law(internal, ffdem.Elastic(1e6 * KN, 1e6 * KS))
    for model in (m, n):
        model.add_gravity(2000.0)
        b = model.system.boundary
        model.add_traction(
            (b.normals[:, 2] > 0.5) & (b.centroids[:, 2] > nc * 0.1 - 1e-9), (3.0e4, 1.0e4, 0.0)
        )
    r, q = ffdem.solve(m), ffdem.solve(n)
    # The half-brick wall's brick displacement: its halves move together (to 1e-6).
    for b in range(1, s.n_blocks):
        halves = np.flatnonzero(hbrick_of == brick_of[b])
        x = t.centroids[halves]
        # Displacement of the brick centroid from the rigid motion of its first half.
        u = q.displacement[halves[0]] + np.cross(q.rotation[halves[0]], s.centroids[b] - x[0])
        scale = np.abs(r.displacement).max()
        np.testing.assert_allclose(u, r.displacement[b], rtol=0, atol=1e-5 * scale)
        np.testing.assert_allclose(
            q.rotation[halves].mean(axis=0), r.rotation[b], atol=1e-5 * np.abs(r.rotation).max()
        )


def test_random_convex_polyhedra_match_convex_hull(rng: np.random.Generator) -> None:
    """Blocks from scipy ConvexHull triangles: volume and surface area equal ConvexHull's."""
    for _ in range(5):
        pts = rng.normal(size=(30, 3))
        hull = ConvexHull(pts)
        tri = hull.simplices.copy()
        # Orient every triangle counter-clockwise seen from outside.
        a, b, c = (pts[tri[:, i]] for i in range(3))
        out = np.einsum("ij,ij->i", np.cross(b - a, c - a), a - pts[hull.vertices].mean(0)) < 0
        tri[out] = tri[out][:, ::-1]
        s = ffdem.from_polyhedra(pts, [tri.tolist()])
        np.testing.assert_allclose(s.volumes, [hull.volume], rtol=1e-12)
        np.testing.assert_allclose(s.boundary.areas.sum(), hull.area, rtol=1e-12)
        assert s.contacts.n_contacts == 0


def _prism(poly2d: np.ndarray, z0: float, z1: float, start: int):
    """A prism over a convex polygon (counter-clockwise in xy) from z0 to z1."""
    k = len(poly2d)
    v = np.vstack([np.c_[poly2d, np.full(k, z0)], np.c_[poly2d, np.full(k, z1)]])
    bottom = [start + i for i in range(k)][::-1]
    top = [start + k + i for i in range(k)]
    nxt = [(i + 1) % k for i in range(k)]
    sides = [[start + i, start + nxt[i], start + k + nxt[i], start + k + i] for i in range(k)]
    return v, [bottom, top] + sides


def test_two_stacked_random_prisms_contact_area_is_shapely_intersection(
    rng: np.random.Generator,
) -> None:
    """Two prisms on random convex bases, one on the other: one contact whose area is the
    intersection of the bases (shapely), and the top face's uncovered part stays boundary."""
    for _ in range(5):
        polys = []
        for _ in range(2):
            h = ConvexHull(rng.uniform(-1, 1, size=(8, 2)))
            polys.append(h.points[h.vertices])  # counter-clockwise
        v0, f0 = _prism(polys[0], 0.0, 1.0, 0)
        v1, f1 = _prism(polys[1], 1.0, 1.7, len(v0))
        s = ffdem.from_polyhedra(np.vstack([v0, v1]), [f0, f1])
        want = shapely.Polygon(polys[0]).intersection(shapely.Polygon(polys[1])).area
        assert s.contacts.n_contacts == 1
        np.testing.assert_allclose(s.contacts.areas, [want], rtol=1e-12)
        np.testing.assert_allclose(s.contacts.normals, [[0, 0, 1]], atol=1e-14)
        # Surface closure: boundary + 2 × contact = the two prisms' surfaces.
        total = sum(ConvexHull(v).area for v in (v0, v1))
        np.testing.assert_allclose(
            s.boundary.areas.sum() + 2 * s.contacts.areas.sum(), total, rtol=1e-12
        )


def test_partial_overlap_missing_both_centroids_is_found() -> None:
    """A partial overlap that covers neither face centroid (it used to pass unnoticed)
    becomes a contact over the overlap."""
    verts, faces = boxes([((0, 0, 0), (1, 1, 1)), ((0.8, 0.8, 1), (1.8, 1.8, 2))])
    s = ffdem.from_polyhedra(verts, faces)
    assert s.contacts.pairs.tolist() == [[0, 1]]
    np.testing.assert_allclose(s.contacts.areas, [0.04], rtol=1e-12)
    np.testing.assert_allclose(s.contacts.centroids, [[0.9, 0.9, 1.0]], atol=1e-14)
    # The uncovered parts of both faces (L-shapes) stay boundary: 6 + 6 − 2 × 0.04.
    np.testing.assert_allclose(s.boundary.areas.sum(), 12 - 0.08, rtol=1e-12)


def test_non_convex_block_volume_and_contacts() -> None:
    """An L-shaped prism (non-convex faces) has the right volume; a box on one arm touches
    it over the arm's top."""
    L = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)
    v0, f0 = _prism(L, 0.0, 1.0, 0)
    verts, fb = boxes([((1.2, 0.2, 1.0), (1.8, 0.8, 1.5))])
    fb0 = [[i + len(v0) for i in f] for f in fb[0]]
    s = ffdem.from_polyhedra(np.vstack([v0, verts]), [f0, fb0])
    np.testing.assert_allclose(s.volumes, [3.0, 0.18], rtol=1e-12)
    np.testing.assert_allclose(s.centroids[0], [5 / 6, 5 / 6, 0.5], rtol=1e-12)
    np.testing.assert_allclose(s.contacts.areas, [0.36], rtol=1e-12)


def test_interpenetrating_blocks_are_refused() -> None:
    """Two blocks whose faces overlap in one plane with the same outward normal share
    volume: InputError naming them (issue: interpenetration imported silently)."""
    verts, faces = boxes([((0, 0, 0), (1, 1, 1)), ((0.5, 0.5, 0), (1.5, 1.5, 0.5))])
    with pytest.raises(InputError, match="blocks 0 and 1 overlap"):
        ffdem.from_polyhedra(verts, faces)


def _cube():
    verts, faces = boxes([((0, 0, 0), (1, 1, 1))])
    return verts, faces


def test_from_polyhedra_validation_names_block_and_face() -> None:
    """Bad polyhedra: each InputError names the block and face."""
    verts, faces = _cube()
    flipped = [list(f) for f in faces[0]]
    flipped[2] = flipped[2][::-1]
    with pytest.raises(InputError, match="face 2 of block 0 runs along edge"):
        ffdem.from_polyhedra(verts, [flipped])
    with pytest.raises(InputError, match="block 0 is not closed"):
        ffdem.from_polyhedra(verts, [faces[0][:5]])
    inside_out = [f[::-1] for f in faces[0]]
    with pytest.raises(InputError, match="block 0 has non-positive volume"):
        ffdem.from_polyhedra(verts, [inside_out])
    warped = verts.copy()
    warped[6, 2] += 0.1
    with pytest.raises(InputError, match="face 1 of block 0 is not planar"):
        ffdem.from_polyhedra(warped, faces)
    with pytest.raises(InputError, match="face 0 of block 0 refers to vertex 99"):
        ffdem.from_polyhedra(verts, [[[0, 1, 99]] + faces[0][1:]])
    with pytest.raises(InputError, match="face 0 of block 0 repeats a vertex"):
        ffdem.from_polyhedra(verts, [[[0, 1, 1, 2]] + faces[0][1:]])
    with pytest.raises(InputError, match="block 0 must be a list of at least 4 faces"):
        ffdem.from_polyhedra(verts, [faces[0][:3]])
    with pytest.raises(InputError, match=r"vertices must have shape \(P, 3\)"):
        ffdem.from_polyhedra(verts[:, :2], faces)
    nan = verts.copy()
    nan[3, 1] = np.nan
    with pytest.raises(InputError, match="vertex 3 has a non-finite"):
        ffdem.from_polyhedra(nan, faces)
    with pytest.raises(InputError, match="faces is empty"):
        ffdem.from_polyhedra(verts, [])
    with pytest.raises(InputError, match="integer vertex indices"):
        ffdem.from_polyhedra(verts, [[[0.5, 1, 2]] + faces[0][1:]])
    flat = verts.copy()
    flat[4:, 2] = 0.0
    with pytest.raises(InputError, match="block 0"):
        ffdem.from_polyhedra(flat, faces)  # zero volume


def test_polyhedron_cells_round_trip_through_meshio(tmp_path) -> None:
    """mesh_cells of from_polyhedra are meshio polyhedron cells: written as VTU and read
    back (and read by from_meshio), they give the same blocks."""
    bounds, _ = wall_bounds(2, 2)
    verts, faces = boxes(bounds)
    s = ffdem.from_polyhedra(verts, faces)
    assert all(t.startswith("polyhedron") for t, _ in s.mesh_cells)
    assert sum(len(c) for _, c in s.mesh_cells) == s.n_blocks
    path = tmp_path / "wall.vtu"
    meshio.write(path, meshio.Mesh(s.mesh_points, list(s.mesh_cells)))
    back = meshio.read(path)
    t = ffdem.from_meshio(back)
    assert t.n_blocks == s.n_blocks
    order_s, order_t = np.lexsort(s.centroids.T), np.lexsort(t.centroids.T)
    np.testing.assert_allclose(t.volumes[order_t], s.volumes[order_s], rtol=1e-12)
    np.testing.assert_allclose(t.contacts.areas.sum(), s.contacts.areas.sum(), rtol=1e-12)
    assert t.contacts.n_contacts == s.contacts.n_contacts


def _nonconforming_models():
    bounds, _ = wall_bounds(3, 4)
    verts, faces = boxes(bounds)
    wall = ffdem.from_polyhedra(verts, faces)
    from conftest import hex_to_tets

    g = ffdem.box_grid((2, 1, 1), 1.0)
    pts, hexes = g.mesh_points, g.mesh_cells[0][1]
    mixed = ffdem.from_meshio(
        meshio.Mesh(pts, [("hexahedron", hexes[:1]), ("tetra", hex_to_tets(pts, hexes[1:]))])
    )
    return {"wall": wall, "hex-tets": mixed}


def test_non_conforming_rigid_motion_gives_zero_internal_force(
    rng: np.random.Generator,
) -> None:
    """Patch test: a rigid motion strains no spring of a non-conforming model (contacts over
    overlaps), so the internal force vanishes (1e-12 of a strained one)."""
    from ffdem.assembly import internal_force

    for s in _nonconforming_models().values():
        m = ffdem.Model(s, ffdem.Elastic(KN, KS))
        _, D = global_K(m)
        T, R = rng.normal(size=3), rng.normal(size=3) * 1e-2
        q = np.hstack([T + np.cross(R, s.centroids), np.broadcast_to(R, (s.n_blocks, 3))])
        f = internal_force(s, q, D)
        strained = internal_force(s, q + rng.normal(size=q.shape) * 1e-3, D)
        assert np.abs(f).max() <= 1e-12 * np.abs(strained).max()


def test_non_conforming_wall_uniform_strain_exact_stress() -> None:
    """Patch test: u = ε_zz z e_z prescribed on the foundation and the top course of the
    running-bond wall: every interior brick follows the affine field exactly (bed joints
    open uniformly by ε_zz l_z, head joints not at all) and carries σ_zz = E ε_zz with
    kn = E / l_z, every other stress component 0."""
    bounds, _ = wall_bounds(3, 5)
    verts, faces = boxes(bounds)
    s = ffdem.from_polyhedra(verts, faces)
    E, lz, eps = 3.0e9, 0.1, -2.0e-4
    m = ffdem.Model(s, ffdem.Elastic(E / lz, 0.4 * E / lz))
    z = s.centroids[:, 2]
    outer = (z < 0) | (z > 4 * lz)
    m.prescribe(outer, lambda x: np.c_[0 * x[:, :2], eps * x[:, 2]], rotation=np.zeros(3))
    r = ffdem.solve(m)
    inner = ~outer
    np.testing.assert_allclose(r.displacement[inner, 2], eps * z[inner], rtol=1e-12)
    np.testing.assert_allclose(r.displacement[inner, :2], 0.0, atol=1e-12 * abs(eps) * lz)
    np.testing.assert_allclose(r.stress[inner, 2, 2], E * eps, rtol=1e-10)
    others = r.stress[inner].reshape(-1, 9)[:, [0, 1, 2, 3, 4, 5, 6, 7]]
    assert np.abs(others).max() <= 1e-10 * abs(E * eps)


def test_interpenetrating_blocks_without_common_plane_are_refused() -> None:
    """Issue: interpenetrating blocks imported without error. A box whose corner pokes into
    another (no faces in a common plane) and a small box inside a big one: InputError."""
    verts, faces = boxes([((0, 0, 0), (1, 1, 1)), ((0.7, 0.6, 0.8), (1.5, 1.4, 1.9))])
    with pytest.raises(InputError, match=r"lies inside block 0"):
        ffdem.from_polyhedra(verts, faces)
    verts, faces = boxes([((0, 0, 0), (3, 3, 3)), ((1, 1, 1), (2, 2, 2))])
    with pytest.raises(InputError, match=r"of block 1\) lies inside block 0"):
        ffdem.from_polyhedra(verts, faces)
    # Touching at a corner, an edge or a face is not overlapping.
    verts, faces = boxes(
        [((0, 0, 0), (1, 1, 1)), ((1, 1, 1), (2, 2, 2)), ((1, 0, 0.5), (2, 1, 0.9))]
    )
    s = ffdem.from_polyhedra(verts, faces)
    assert s.contacts.pairs.tolist() == [[0, 2]]


def test_interpenetrating_tetra_mesh_cells_are_refused() -> None:
    """Two tetra cells, the second with a vertex inside the first (no shared face)."""
    a = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    pts = np.vstack([a, a + 0.2])
    with pytest.raises(InputError, match="vertex of cell 1\\) lies inside cell 0"):
        ffdem.from_meshio(meshio.Mesh(pts, [("tetra", np.array([[0, 1, 2, 3], [4, 5, 6, 7]]))]))


def test_foundation_under_many_bricks_has_exact_remainder() -> None:
    """A foundation top face covered by many bricks (the union path of the remainder) keeps
    exactly the uncovered area as boundary; the contacts tile the covered part."""
    n = 12  # more than MANY_COVERS bricks on one face
    bounds = [((0.0, 0.0, -1.0), (n + 2.0, 1.0, 0.0))]
    bounds += [((1.0 + i, 0.0, 0.0), (2.0 + i, 1.0, 1.0)) for i in range(n)]
    verts, faces = boxes(bounds)
    s = ffdem.from_polyhedra(verts, faces)
    on_base = s.contacts.pairs[:, 0] == 0
    assert on_base.sum() == n
    np.testing.assert_allclose(s.contacts.areas[on_base], 1.0, rtol=1e-12)
    up = (s.boundary.blocks == 0) & (s.boundary.normals[:, 2] > 0.5)
    np.testing.assert_allclose(s.boundary.areas[up].sum(), 2.0, rtol=1e-12)


def test_non_conforming_detection_is_rotation_and_translation_invariant(
    rng: np.random.Generator,
) -> None:
    """The running-bond wall turned by a random rotation (oblique planes) has the same
    contacts: same pairs, areas to 1e-12 and normals rotated with it. Moved 1e6 m away,
    it has the contacts of the same (rounded) points moved back exactly (1e-12): the
    search works in model-local coordinates."""
    bounds, _ = wall_bounds(3, 4)
    verts, faces = boxes(bounds)
    s = ffdem.from_polyhedra(verts, faces)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))  # a proper rotation keeps the faces' orientation
    t = ffdem.from_polyhedra(verts @ q.T, faces)
    key_s, key_t = np.lexsort(s.contacts.pairs.T), np.lexsort(t.contacts.pairs.T)
    np.testing.assert_array_equal(s.contacts.pairs[key_s], t.contacts.pairs[key_t])
    np.testing.assert_allclose(t.contacts.areas[key_t], s.contacts.areas[key_s], rtol=1e-12)
    np.testing.assert_allclose(
        t.contacts.normals[key_t], s.contacts.normals[key_s] @ q.T, atol=1e-12
    )
    np.testing.assert_allclose(t.boundary.areas.sum(), s.boundary.areas.sum(), rtol=1e-12)
    o = np.array([1e6, -2e6, 5e5])
    far_pts = verts @ q.T + o
    far = ffdem.from_polyhedra(far_pts, faces)
    back = ffdem.from_polyhedra(far_pts - o, faces)  # exact: nearby floats subtract exactly
    np.testing.assert_array_equal(far.contacts.pairs, back.contacts.pairs)
    np.testing.assert_allclose(far.contacts.areas, back.contacts.areas, rtol=1e-12)
    np.testing.assert_allclose(far.contacts.normals, back.contacts.normals, atol=1e-12)
    np.testing.assert_allclose(far.boundary.areas, back.boundary.areas, rtol=1e-12)


def test_bad_tolerances_are_input_errors() -> None:
    """Tolerances must be finite numbers (coplanar_tol > 0): InputError naming them."""
    verts, faces = _cube()
    for kw, val in [
        ("coplanar_tol", 0.0),
        ("coplanar_tol", np.nan),
        ("merge_tol", -1.0),
        ("planarity_tol", "x"),
    ]:
        with pytest.raises(InputError, match=kw):
            ffdem.from_polyhedra(verts, faces, **{kw: val})


def test_rotated_wall_far_away_has_no_false_overlap_and_keeps_areas(
    rng: np.random.Generator,
) -> None:
    """Regression: rounding of rotated coordinates near 1e7 m makes faces that only share
    an edge overlap by slivers 1e-9 m wide. They are neither contacts nor an
    'overlap' error (they are far thinner than the coplanarity distance), and the
    contact areas keep the accuracy of the rounded input (1e-8)."""
    bounds, _ = wall_bounds(4, 5)
    verts, faces = boxes(bounds)
    s = ffdem.from_polyhedra(verts, faces)
    for _ in range(3):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        q *= np.sign(np.linalg.det(q))
        t = ffdem.from_polyhedra(verts @ q.T + [1e7, -1e7, 3e6], faces)
        assert t.contacts.n_contacts == s.contacts.n_contacts
        assert t.boundary.n_faces == s.boundary.n_faces
        np.testing.assert_allclose(t.contacts.areas.sum(), s.contacts.areas.sum(), rtol=1e-8)
        np.testing.assert_allclose(t.boundary.areas.sum(), s.boundary.areas.sum(), rtol=1e-8)
