"""The block system of a subset of blocks (ffdem/geometry/subset.py): what an excavation leaves."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import ffdem
from ffdem.geometry.subset import ORIGINAL_ID, severed_loads, subset_system


def _closure(system, b: int) -> tuple[np.ndarray, float]:
    """``Σ A n`` (3,) and ``Σ_p w (p − x_b)·n / 3`` over every face of block ``b``.

    For a closed surface with outward normals the first is zero and the second
    the block's volume (the divergence theorem): a face listed with the wrong
    orientation, or one missing, breaks both.
    """
    c, bnd = system.contacts, system.boundary
    total = np.zeros(3)
    vol = 0.0
    x = system.centroids[b]
    for faces, sign in ((c, 1.0), (c, -1.0), (bnd, 1.0)):
        if faces is c:
            mine = np.flatnonzero(c.pairs[:, 0 if sign > 0 else 1] == b)
        else:
            mine = np.flatnonzero(bnd.blocks == b)
        for f in mine:
            n = sign * faces.normals[f]
            total += faces.areas[f] * n
            q = slice(faces.qp_offsets[f], faces.qp_offsets[f + 1])
            vol += float(np.sum(faces.qp_weights[q] * ((faces.qp_points[q] - x) @ n))) / 3.0
    return total, vol


def test_exposed_faces_close_every_kept_block():
    """Every kept block of a cut grid is still a closed surface with outward normals.

    The severed contacts become boundary faces of the kept block: turned over
    where the kept block was the contact's second block. Σ A n = 0 and the
    divergence-theorem volume equal the block's volume for every kept block,
    and each exposed face's vertex ring is counter-clockwise about its normal
    (its Newell normal is the stored one).
    """
    s = ffdem.box_grid((4, 3, 3), (1.0, 0.8, 1.2))
    keep = np.ones(s.n_blocks, dtype=bool)
    keep[[5, 6, 17, 18, 30]] = False
    new, sub = subset_system(s, keep)
    assert new.n_blocks == keep.sum()
    for b in range(new.n_blocks):
        total, vol = _closure(new, b)
        np.testing.assert_allclose(total, 0.0, atol=1e-12)
        assert vol == pytest.approx(new.volumes[b], rel=1e-12)
    bnd = new.boundary
    for f in sub.exposed:
        v = bnd.vertex_coords[bnd.vertex_offsets[f] : bnd.vertex_offsets[f + 1]]
        newell = 0.5 * np.cross(v, np.roll(v, -1, axis=0)).sum(axis=0)
        np.testing.assert_allclose(newell / np.linalg.norm(newell), bnd.normals[f], atol=1e-12)
        frame = np.stack([bnd.normals[f], bnd.tangents[f], bnd.bitangents[f]])
        assert np.linalg.det(frame) == pytest.approx(1.0)
        # outward: from the owner's centroid towards the face
        assert (bnd.centroids[f] - new.centroids[bnd.blocks[f]]) @ bnd.normals[f] > 0
    # one exposed face per severed contact, owned by its kept block
    assert len(sub.exposed) == len(sub.severed)
    owner = s.contacts.pairs[sub.severed, sub.severed_side]
    np.testing.assert_array_equal(bnd.blocks[sub.exposed], sub.block_map[owner])
    assert keep[owner].all() and not keep[s.contacts.pairs[sub.severed, 1 - sub.severed_side]].any()


def test_cut_grid_equals_the_smaller_grid():
    """A 3 × 1 × 2 grid without its last column is the 2 × 1 × 2 grid, contact for contact.

    The kept contacts come in their old order with their own quadrature
    points, so they are the smaller grid's exactly; its boundary holds the
    same faces (in another order: the exposed ones last), and an elastic solve
    of both gives the same bits.
    """
    big = ffdem.box_grid((3, 1, 2), 1.0)
    small = ffdem.box_grid((2, 1, 2), 1.0)
    keep = big.centroids[:, 0] < 2.0
    new, sub = subset_system(big, keep)
    np.testing.assert_array_equal(sub.blocks, [0, 1, 3, 4])
    np.testing.assert_array_equal(sub.block_map, [0, 1, -1, 2, 3, -1])
    a, b = new.contacts, small.contacts
    np.testing.assert_array_equal(a.pairs, b.pairs)
    for k in ("centroids", "normals", "tangents", "areas", "qp_points", "qp_weights", "qp_face"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    np.testing.assert_array_equal(new.centroids, small.centroids)
    np.testing.assert_array_equal(sub.point_map[sub.points], np.arange(len(sub.points)))
    assert len(sub.points) == len(a.qp_weights)

    def faces(system):
        bnd = system.boundary
        rows = np.c_[bnd.blocks, np.round(bnd.centroids, 12), np.round(bnd.normals, 12) + 0.0]
        return sorted(map(tuple, rows))

    assert faces(new) == faces(small)

    def solve(system):
        m = ffdem.Model(system, ffdem.Elastic(1e9, 4e8))
        m.fix([0, 1])
        m.add_gravity(2500.0)
        return ffdem.solve(m, method="direct", tol=1e-12)

    np.testing.assert_array_equal(solve(new).displacement, solve(small).displacement)


def test_groups_mesh_and_local_positions_follow_the_blocks():
    """cell_sets are renumbered, cell_data and contact_data taken at the kept rows.

    ``original_block_id`` gives each block's index in the first system, also
    through a subset of a subset; the drawing cells of removed blocks go; the
    model-local positions of a far-away (georeferenced) grid are the parent's
    rows, so lever arms keep their precision.
    """
    s = ffdem.box_grid((3, 2, 2), 1.0, origin=(5.0e5, 4.0e6, 100.0))
    keep = np.ones(s.n_blocks, dtype=bool)
    keep[[1, 7]] = False
    new, sub = subset_system(s, keep)
    for name, ids in s.cell_sets.items():
        want = sub.block_map[ids[keep[ids]]]
        np.testing.assert_array_equal(new.cell_sets[name], want, err_msg=name)
    np.testing.assert_array_equal(new.cell_data[ORIGINAL_ID], sub.blocks)
    cells = sum(len(c) for _, c in new.mesh_cells)
    assert cells == new.n_blocks
    (_, hexes), (_, old) = new.mesh_cells[0], s.mesh_cells[0]
    np.testing.assert_array_equal(hexes, old[keep])
    assert new.local_geometry is not None and s.local_geometry is not None
    np.testing.assert_array_equal(new.local.centroids, s.local.centroids[keep])
    np.testing.assert_array_equal(new.local.contact_qp, s.local.contact_qp[sub.points])
    exposed_q = np.concatenate(
        [np.arange(new.boundary.qp_offsets[f], new.boundary.qp_offsets[f + 1]) for f in sub.exposed]
    )
    np.testing.assert_allclose(
        new.local.boundary_qp[exposed_q] + new.local.origin,
        new.boundary.qp_points[exposed_q],
        rtol=0,
        atol=1e-9,
    )
    keep2 = np.ones(new.n_blocks, dtype=bool)
    keep2[0] = False
    newer, sub2 = subset_system(new, keep2)
    np.testing.assert_array_equal(newer.cell_data[ORIGINAL_ID], sub.blocks[sub2.blocks])
    # immutable and picklable like any system
    assert not newer.centroids.flags.writeable and not sub2.block_map.flags.writeable
    again = pickle.loads(pickle.dumps(newer))
    np.testing.assert_array_equal(again.boundary.normals, newer.boundary.normals)


def test_severed_loads_are_the_forces_on_the_kept_blocks():
    """The released loads of a uniform traction are its face resultants, with their moments.

    A uniform traction t on a severed face of area A acts on the face's
    first block as A t (second block: −A t) at the face centroid: the moment
    about the block centroid is (x_f − x_b) × A t, the dyad (x_f − x_b) ⊗ A t,
    and the couple about the face centroid is zero.
    """
    s = ffdem.box_grid((2, 1, 1), (2.0, 1.0, 1.5))
    t = np.array([-3.0e5, 1.0e4, 2.0e4])
    tau = np.tile(t, (len(s.contacts.qp_weights), 1))
    for removed, kept, sign in ((1, 0, 1.0), (0, 1, -1.0)):
        keep = np.ones(2, dtype=bool)
        keep[removed] = False
        _, sub = subset_system(s, keep)
        out = severed_loads(s, sub, tau)
        A = s.contacts.areas[0]
        F = sign * A * t
        r = s.contacts.centroids[0] - s.centroids[kept]
        np.testing.assert_allclose(out.loads[0, :3], F, rtol=1e-12)
        np.testing.assert_allclose(out.loads[0, 3:], np.cross(r, F), rtol=1e-12, atol=1e-6)
        np.testing.assert_allclose(out.dyads[0], np.outer(r, F), rtol=1e-12, atol=1e-6)
        np.testing.assert_allclose(out.couples[0], 0.0, atol=1e-6)


def test_bad_masks_are_refused():
    """Keeping no block, or a mask of the wrong kind, is an InputError."""
    s = ffdem.box_grid((2, 1, 1), 1.0)
    with pytest.raises(ffdem.InputError, match="at least one"):
        subset_system(s, np.zeros(2, dtype=bool))
    with pytest.raises(ffdem.InputError, match="boolean mask"):
        subset_system(s, [1, 0])
