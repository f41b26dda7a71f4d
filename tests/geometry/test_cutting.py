"""Joint-set cutting: ``ffdem.cut_blocks`` and ``ffdem.JointSet``."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull, cKDTree

import ffdem
from ffdem.assembly import face_frame_D, stiffness_pattern
from ffdem.geometry.cutting import cut_region, split_block, volume_centroid

H = 0.25
LOWER = np.array([0.1, -0.2, 0.3])
SHAPE = (4, 3, 2)
ORTHO = [
    ffdem.JointSet(0, 0, H, origin=LOWER),  # horizontal: normal +z
    ffdem.JointSet(90, 90, H, origin=LOWER),  # dips east: normal +x
    ffdem.JointSet(90, 0, H, origin=LOWER),  # dips north: normal +y
]
DIPPING = [
    ffdem.JointSet(35, 120, 0.3, origin=(0.1, 0.2, 0.3)),
    ffdem.JointSet(70, 300, 0.25),
    ffdem.JointSet(80, 20, 0.35),
]


def test_joint_set_normal_follows_dip_and_dip_direction():
    """Dip direction is the azimuth (clockwise from +y) of steepest descent: the upward
    normal leans that way by the dip; a line down-dip in the plane really descends."""
    js = ffdem.JointSet(30, 90, 1.0)
    np.testing.assert_allclose(js.normal, [0.5, 0.0, np.sqrt(3) / 2], atol=1e-15)
    js = ffdem.JointSet(60, 225, 1.0)
    n = js.normal
    down = np.array([-np.sqrt(0.5), -np.sqrt(0.5), 0.0])  # azimuth 225°: south-west
    line = down * np.cos(np.radians(60)) + np.array([0, 0, -np.sin(np.radians(60))])
    assert abs(n @ line) < 1e-15 and line[2] < 0
    assert np.array_equal(ffdem.JointSet(90, 0, 1.0).normal, [0.0, 1.0, 0.0])  # exact


def _box_grid_match():
    cut = ffdem.cut_blocks((LOWER, LOWER + H * np.array(SHAPE)), ORTHO)
    grid = ffdem.box_grid(SHAPE, H, origin=LOWER)
    d, perm = cKDTree(cut.centroids).query(grid.centroids)  # grid block i = cut block perm[i]
    assert np.all(d < 1e-12) and len(set(perm)) == grid.n_blocks == cut.n_blocks
    return cut, grid, perm


def test_orthogonal_cut_reproduces_box_grid_geometry():
    """Three orthogonal persistent sets of spacing h cut a box into exactly box_grid's
    blocks: same volumes, same contacts (pairs and polygons), same boundary area."""
    cut, grid, perm = _box_grid_match()
    np.testing.assert_allclose(cut.volumes[perm], grid.volumes, rtol=1e-12)
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(perm))
    assert cut.contacts.n_contacts == grid.contacts.n_contacts

    def keyed(s, pairs):
        keys = [tuple(sorted(p)) for p in pairs.tolist()]
        return dict(zip(keys, range(len(keys)), strict=True))

    kc = keyed(cut, inv[cut.contacts.pairs])
    kg = keyed(grid, grid.contacts.pairs)
    assert kc.keys() == kg.keys()
    cc, gc = cut.contacts, grid.contacts
    for key, g in kg.items():
        c = kc[key]
        pc = cc.vertex_coords[cc.vertex_offsets[c] : cc.vertex_offsets[c + 1]]
        pg = gc.vertex_coords[gc.vertex_offsets[g] : gc.vertex_offsets[g + 1]]
        # Same polygon: the same vertex set (order and start may differ).
        assert len(pc) == len(pg)

        def srt(P):
            return P[np.lexsort(np.round(P / H, 6).T)]  # rounding only orders them

        np.testing.assert_allclose(srt(pc), srt(pg), atol=1e-12 * H, rtol=0)
        np.testing.assert_allclose(cc.areas[c], gc.areas[g], rtol=1e-12)
        np.testing.assert_allclose(abs(cc.normals[c] @ gc.normals[g]), 1.0, rtol=1e-14)
    np.testing.assert_allclose(cut.boundary.areas.sum(), grid.boundary.areas.sum(), rtol=1e-12)


def _K(system):
    """Global K through the solver's assembly path (face_frame_D + assemble_elastic)."""
    model = ffdem.Model(system, ffdem.Elastic(2e10, 7e9))
    kn, ks = model.spring_stiffness()
    D = face_frame_D(system.contacts.normals, kn, ks)
    pattern = stiffness_pattern(system)
    return pattern.to_csr(pattern.assemble_elastic(system, D)).toarray()


def test_orthogonal_cut_reproduces_box_grid_stiffness():
    """The assembled K of the cut box equals box_grid's to 1e-12 (relative to max |K|),
    once the blocks are renumbered; K is independent of contact order and of which
    block of a pair comes first, so this checks the geometry that enters K."""
    cut, grid, perm = _box_grid_match()
    dofs = (6 * perm[:, None] + np.arange(6)).ravel()
    Kc = _K(cut)[np.ix_(dofs, dofs)]
    Kg = _K(grid)
    assert np.abs(Kc - Kg).max() <= 1e-12 * np.abs(Kg).max()


def test_dipping_sets_volume_contacts_convexity():
    """Non-orthogonal sets: the blocks tile the region (volumes sum to its volume), each
    block is convex (its volume equals its convex hull's), and each contact polygon is
    the intersection of the two touching faces (area checked against shapely)."""
    shapely = pytest.importorskip("shapely")
    region = ((0.0, 0.0, 0.0), (1.2, 1.0, 0.8))
    blocks, _ = cut_region(region, DIPPING)
    s = ffdem.cut_blocks(region, DIPPING)
    assert s.n_blocks == len(blocks) > 50
    np.testing.assert_allclose(s.volumes.sum(), 1.2 * 1.0 * 0.8, rtol=1e-12)
    for (V, faces, _), vol in zip(blocks, s.volumes, strict=True):
        # Convex: no vertex lies outside the plane of any face of its block.
        for f in faces:
            P = V[f]
            a = 0.5 * np.cross(P, np.roll(P, -1, axis=0)).sum(axis=0)
            assert ((V - P.mean(axis=0)) @ a).max() / np.linalg.norm(a) <= 1e-12
        # qhull's precision, not ours, limits this on sliver blocks: absolute tolerance.
        np.testing.assert_allclose(ConvexHull(V).volume, vol, rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(volume_centroid(V, faces)[0], vol, rtol=1e-12, atol=1e-15)
    # Contact area = area of the intersection of the two blocks' faces in that plane.
    c = s.contacts
    for k in range(c.n_contacts):
        n = c.normals[k]
        e1 = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        polys = []
        for side, b in enumerate(c.pairs[k]):
            V, faces, _ = blocks[b]
            for f in faces:
                P = V[f]
                a = 0.5 * np.cross(P, np.roll(P, -1, axis=0)).sum(axis=0)
                nf = a / np.linalg.norm(a)
                sign = 1.0 if side == 0 else -1.0
                if nf @ n * sign > 1 - 1e-9 and abs(n @ (P.mean(0) - c.centroids[k])) < 1e-9:
                    polys.append(shapely.Polygon(np.c_[P @ e1, P @ e2]))
        assert len(polys) == 2, k
        np.testing.assert_allclose(
            c.areas[k], polys[0].intersection(polys[1]).area, rtol=1e-9, atol=1e-14
        )


def test_joint_set_index_of_contacts_and_blocks():
    """Each contact's joint_set is the set whose plane it lies on: its normal is ± that
    set's normal and its centroid sits on one of the set's planes."""
    s = ffdem.cut_blocks(((0.0, 0.0, 0.0), (1.2, 1.0, 0.8)), DIPPING)
    tags = s.contact_data["joint_set"]
    assert set(np.unique(tags)) == {0, 1, 2}
    for k, js in enumerate(DIPPING):
        sel = tags == k
        n = js.normal
        np.testing.assert_allclose(np.abs(s.contacts.normals[sel] @ n), 1.0, atol=1e-9)
        rel = (s.contacts.centroids[sel] @ n - js.offset()) / js.spacing
        np.testing.assert_allclose(rel, np.round(rel), atol=1e-9)
    # A block's slab index of each set holds its centroid between two planes.
    for k, js in enumerate(DIPPING):
        rel = (s.centroids @ js.normal - js.offset()) / js.spacing - s.cell_data[f"slab_{k}"]
        assert np.all((rel > 0) & (rel < 1))
    # set_law per set: the laws land on the right contacts.
    model = ffdem.Model(s, ffdem.Elastic(1e9, 1e8))
    model.set_law(tags == 1, ffdem.Elastic(5e9, 1e8))
    kn, _ = model.spring_stiffness()
    assert np.all(kn[tags == 1] == 5e9) and np.all(kn[tags != 1] == 1e9)


def test_region_faces_have_no_joint_set():
    """A cut polyhedral region: faces of the region are boundary, never contacts, and
    the boundary area equals the region's surface area."""
    pts = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [0, 0, 2]], dtype=float)
    faces = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]
    s = ffdem.cut_blocks((pts, faces), [ffdem.JointSet(0, 0, 0.5), ffdem.JointSet(90, 90, 0.5)])
    hull = ConvexHull(pts)
    np.testing.assert_allclose(s.volumes.sum(), hull.volume, rtol=1e-12)
    np.testing.assert_allclose(s.boundary.areas.sum(), hull.area, rtol=1e-12)
    assert np.all(s.contact_data["joint_set"] >= 0)


def test_restricted_set_splits_only_blocks_in_its_extent():
    """A non-persistent set (extent box) splits a block only if the block's centroid lies
    in the box; blocks outside keep their shape, and the split ones meet the unsplit
    neighbours over non-conforming faces (total volume is kept)."""
    region = ((0.0, 0.0, 0.0), (2.0, 1.0, 1.0))
    sets = [
        ffdem.JointSet(90, 90, 1.0),  # x = 1: two blocks
        ffdem.JointSet(0, 0, 0.25, extent=((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))),
    ]
    s = ffdem.cut_blocks(region, sets)
    left = s.centroids[:, 0] < 1.0
    assert left.sum() == 4 and (~left).sum() == 1
    np.testing.assert_allclose(s.volumes[left], 0.25, rtol=1e-12)
    np.testing.assert_allclose(s.volumes.sum(), 2.0, rtol=1e-12)
    tags = s.contact_data["joint_set"]
    assert (tags == 1).sum() == 3 and (tags == 0).sum() == 4  # 4 partial faces on x = 1
    np.testing.assert_allclose(s.contacts.areas[tags == 0].sum(), 1.0, rtol=1e-12)


def test_split_block_shares_vertices_and_closes_pieces():
    """Splitting a cube by an oblique plane gives two closed convex pieces whose volumes
    add up; a plane through a vertex only (no crossing) leaves the block alone."""
    from ffdem.geometry.cutting import box_region

    V, F = box_region((0, 0, 0), (1, 1, 1))
    n = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)
    parts = split_block((V, F, [-1] * 6), n, 0.4 * n.sum(), 1e-12, 0)
    assert parts is not None
    vols = [volume_centroid(p[0], p[1])[0] for p in parts]
    np.testing.assert_allclose(sum(vols), 1.0, rtol=1e-14)
    for p in parts:
        np.testing.assert_allclose(ConvexHull(p[0]).volume, volume_centroid(p[0], p[1])[0])
        assert p[2][-1] == 0
    assert split_block((V, F, [-1] * 6), n, 0.0, 1e-12, 0) is None


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dip": 95, "dip_direction": 0, "spacing": 1}, "dip must be within"),
        ({"dip": -1, "dip_direction": 0, "spacing": 1}, "dip must be within"),
        ({"dip": 30, "dip_direction": 0, "spacing": 0}, "spacing must be positive"),
        ({"dip": 30, "dip_direction": 0, "spacing": -2}, "spacing must be positive"),
        ({"dip": 30, "dip_direction": np.nan, "spacing": 1}, "dip_direction must be finite"),
        ({"dip": 30, "dip_direction": 0, "spacing": 1, "origin": (0, 0)}, "origin"),
        (
            {"dip": 30, "dip_direction": 0, "spacing": 1, "extent": ((0, 0, 0), (1, 0, 1))},
            "extent box is empty",
        ),
    ],
)
def test_bad_joint_set_is_refused_naming_it(kwargs, match):
    """Bad sets are refused when made; the message shows the set's own values."""
    with pytest.raises(ffdem.InputError, match=match) as err:
        ffdem.JointSet(**kwargs)
    assert f"dip={kwargs['dip']!r}" in str(err.value)


def test_bad_region_and_items_are_refused():
    """Degenerate boxes, flat or non-convex polyhedra and non-JointSet items: InputError."""
    js = [ffdem.JointSet(0, 0, 0.5)]
    with pytest.raises(ffdem.InputError, match="degenerate region"):
        ffdem.cut_blocks(((0, 0, 0), (1, 0, 1)), js)
    flat = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=float)
    with pytest.raises(ffdem.InputError, match="degenerate region"):
        ffdem.cut_blocks((flat, [[0, 1, 2], [1, 3, 2], [0, 2, 3], [0, 3, 1]]), js)
    # A cube with one vertex pushed in: not convex.
    from ffdem.geometry.cutting import box_region

    V, F = box_region((0, 0, 0), (1, 1, 1))
    V = V.copy()
    V[7] = [0.6, 0.6, 0.6]
    tri = [t for f in F for t in ([f[0], f[1], f[2]], [f[0], f[2], f[3]])]
    with pytest.raises(ffdem.InputError, match="not convex"):
        ffdem.cut_blocks((V, tri), js)
    with pytest.raises(ffdem.InputError, match=r"joint_sets\[1\]"):
        ffdem.cut_blocks(((0, 0, 0), (1, 1, 1)), [js[0], (30, 0, 1)])
    with pytest.raises(ffdem.InputError, match="region must be"):
        ffdem.cut_blocks(5, js)


def test_rigid_motion_of_nonconforming_cut_model_strains_no_joint():
    """Patch test on a non-conforming cut model (dipping sets, one limited to part of the
    region): a rigid motion of the whole assembly opens or slides no joint, so the
    internal force vanishes (relative 1e-12 of a deformed state's), and K annihilates
    the rigid modes. Fails if a contact polygon, centroid or normal is misplaced."""
    from ffdem.analyses import rigid_modes
    from ffdem.assembly import internal_force

    sets = [
        DIPPING[0],
        DIPPING[1],
        ffdem.JointSet(80, 20, 0.2, extent=((0.0, 0.0, 0.0), (0.6, 1.0, 0.8))),
    ]
    s = ffdem.cut_blocks(((0.0, 0.0, 0.0), (1.2, 1.0, 0.8)), sets)
    model = ffdem.Model(s, ffdem.Elastic(1e9, 4e8))
    kn, ks = model.spring_stiffness()
    D = face_frame_D(s.contacts.normals, kn, ks)
    rng = np.random.default_rng(7)
    T, R, x0 = rng.normal(size=3), rng.normal(size=3) * 1e-2, rng.normal(size=3)
    q = np.hstack([T + np.cross(R, s.centroids - x0), np.broadcast_to(R, (s.n_blocks, 3))])
    scale = np.abs(internal_force(s, q + rng.normal(size=q.shape) * 1e-3, D)).max()
    assert np.abs(internal_force(s, q, D)).max() <= 1e-12 * scale
    pattern = stiffness_pattern(s)
    K = pattern.to_csr(pattern.assemble_elastic(s, D))
    assert np.abs(K @ rigid_modes(s)).max() <= 1e-12 * abs(K).max()


def test_plane_grazing_a_vertex_leaves_the_block_whole():
    """A plane passing 1e-10 L from a corner (not through it) would cut off a chip of no
    mechanical meaning with vertices closer than from_polyhedra merges them: the block
    is left whole. One through the corner exactly does not cut either; one 1e-3 L off
    cuts a small corner tetrahedron of the right volume."""
    from ffdem.geometry.cutting import box_region

    V, F = box_region((0, 0, 0), (1, 1, 1))
    block = (V, F, [-1] * 6)
    n = np.ones(3) / np.sqrt(3.0)
    size = np.sqrt(3.0)
    for gap in (1e-10, 0.0):
        assert split_block(block, n, n.sum() - gap, 1e-12 * size, 0, graze=1e-8 * size) is None
    gap = 1e-3
    parts = split_block(block, n, n.sum() - gap, 1e-12 * size, 0, graze=1e-8 * size)
    assert parts is not None
    leg = gap * np.sqrt(3.0)  # the plane cuts the three edges at the corner this far in
    np.testing.assert_allclose(volume_centroid(parts[1][0], parts[1][1])[0], leg**3 / 6, rtol=1e-9)
    # Through cut_blocks: the grazing set leaves the volume tiled and the corner whole.
    js = ffdem.JointSet(54.735610317245346, 45.0, 10.0, origin=(1 - 1e-10, 1.0, 1.0))
    s = ffdem.cut_blocks(((0, 0, 0), (1, 1, 1)), [ffdem.JointSet(90, 90, 0.5), js])
    np.testing.assert_allclose(s.volumes.sum(), 1.0, rtol=1e-12)
    assert s.n_blocks == 2
