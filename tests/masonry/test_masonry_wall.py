"""Masonry walls from ``ffdem.masonry.wall`` (running and stack bond)."""

from __future__ import annotations

import numpy as np
import pytest

import ffdem

BRICK = (0.24, 0.115, 0.07)
KN, KS = 1e10, 4e9


def _top_pressure_model(system, p):
    """Base fixed, pressure p on the top faces of the top course, elastic joints."""
    model = ffdem.Model(system, ffdem.Elastic(KN, KS))
    model.fix(system.cell_sets["base"])
    b = system.boundary
    top = np.isin(b.blocks, system.cell_sets["top"]) & (b.normals[:, 2] > 1 - 1e-12)
    model.add_traction(top, (0.0, 0.0, -p))
    return model


def test_running_bond_under_top_pressure_is_uniform():
    """Under a uniform top pressure p a wall on a fixed base is in uniform compression:
    every bed joint closes by p/kn whatever its shape, head joints carry nothing, so
    every brick (full or half, resting on two bricks or one) has σ_zz = −p exactly.
    Bed joints are non-conforming (each brick sits on two), so this checks that their
    contact polygons tile the bed: each bed joint's area is the wall's plan area."""
    nc, nb, p = 6, 5, 2.5e5
    s = ffdem.masonry.wall(nc, nb, BRICK)
    L, t, h = nb * BRICK[0], BRICK[1], BRICK[2]
    c = s.contacts
    bed = np.abs(c.normals[:, 2]) > 1 - 1e-12
    levels = np.round(c.centroids[bed, 2] / h).astype(int)
    assert sorted(set(levels.tolist())) == list(range(nc))  # base joint and nc - 1 more
    for z in range(nc):
        np.testing.assert_allclose(c.areas[bed][levels == z].sum(), L * t, rtol=1e-12)
    r = ffdem.solve(_top_pressure_model(s, p))
    bricks = s.cell_sets["bricks"]
    np.testing.assert_allclose(r.stress[bricks, 2, 2], -p, rtol=1e-12)


def _brick_motion_at(u, rot, cells, centroids, point):
    """Displacement at ``point`` of a rigid body made of ``cells``: their mean."""
    d = point - centroids[cells]
    return (u[cells] + np.cross(rot[cells], d)).mean(axis=0)


def test_running_bond_nonconforming_equals_stiff_glued_half_bricks():
    """A running-bond wall built from whole bricks (non-conforming bed joints) and the
    same wall built conforming from half bricks whose internal (mid-brick) joints are
    10⁶ times stiffer must move alike: as the glue stiffens the two halves become one
    rigid brick, and the remaining difference is of order 1e-6. Load: self weight, a
    top pressure and a horizontal push at the top (shear and bending)."""
    nc, nb = 5, 4
    lb, t, h = BRICK
    s = ffdem.masonry.wall(nc, nb, BRICK)
    grid = ffdem.box_grid((2 * nb, 1, nc + 1), (lb / 2, t, h), origin=(0, 0, -h))
    g_course = np.round(grid.centroids[:, 2] / h - 0.5).astype(int)  # -1: base row

    def load(model, system, top, base):
        model.fix(base)
        model.add_gravity(1800.0)
        b = system.boundary
        up = np.isin(b.blocks, top) & (b.normals[:, 2] > 1 - 1e-12)
        model.add_traction(up, (2e4, 0.0, -1e5))
        return ffdem.solve(model)

    r_wall = load(ffdem.Model(s, ffdem.Elastic(KN, KS)), s, s.cell_sets["top"], s.cell_sets["base"])
    # Grid cells of one brick: even courses pair cells (0,1), (2,3)...; odd (1,2), (3,4)...
    gx = np.round(grid.centroids[:, 0] / (lb / 2) - 0.5).astype(int)
    brick_of = np.where(g_course % 2 == 0, gx // 2, (gx + 1) // 2)
    gm = ffdem.Model(grid, ffdem.Elastic(KN, KS))
    pa, pb = grid.contacts.pairs.T
    glued = (
        (np.abs(grid.contacts.normals[:, 0]) > 0.5)
        & (brick_of[pa] == brick_of[pb])
        & (g_course[pa] == g_course[pb])
        & (g_course[pa] >= 0)
    )
    assert glued.sum() == nc * nb - (nc // 2)  # every full brick has one glue joint
    gm.set_law(glued, ffdem.Elastic(1e6 * KN, 1e6 * KS))
    r_grid = load(gm, grid, np.flatnonzero(g_course == nc - 1), np.flatnonzero(g_course < 0))

    u_wall = r_wall.displacement[s.cell_sets["bricks"]]
    u_grid = []
    for b in s.cell_sets["bricks"]:
        cz = s.cell_data["course"][b]
        x = s.centroids[b, 0]
        cells = np.flatnonzero((g_course == cz) & (np.abs(grid.centroids[:, 0] - x) < 0.4 * lb))
        assert len(cells) in (1, 2)
        u_grid.append(
            _brick_motion_at(
                r_grid.displacement, r_grid.rotation, cells, grid.centroids, s.centroids[b]
            )
        )
    u_grid = np.array(u_grid)
    err = np.abs(u_wall - u_grid).max() / np.abs(u_grid).max()
    assert err < 1e-5, err


def test_stack_bond_and_running_bond_layout():
    """Stack bond: every course has n full bricks over each other. Running bond: odd
    courses have a half brick at each end, so both ends of the wall are straight."""
    nc, nb = 4, 3
    lb = BRICK[0]
    st = ffdem.masonry.wall(nc, nb, BRICK, bond="stack", base=False)
    assert st.n_blocks == nc * nb and "base" not in st.cell_sets
    np.testing.assert_allclose(st.volumes, np.prod(BRICK), rtol=1e-12)
    assert st.contacts.n_contacts == nc * (nb - 1) + (nc - 1) * nb  # all conforming
    rb = ffdem.masonry.wall(nc, nb, BRICK)
    course = rb.cell_data["course"]
    assert np.sum(course == 1) == nb + 1 and np.sum(course == 0) == nb
    pts = rb.mesh_points
    assert pts[:, 0].min() == 0.0 and np.isclose(pts[:, 0].max(), nb * lb, rtol=1e-15)
    half = (course == 1) & np.isclose(rb.volumes, np.prod(BRICK) / 2, rtol=1e-12)
    assert half.sum() == 2
    # Head joints: nb - 1 per even course, nb per odd one; all the others are bed joints.
    bed = rb.contact_data["bed_joint"]
    assert (~bed).sum() == sum(nb - 1 if c % 2 == 0 else nb for c in range(nc))
    np.testing.assert_allclose(np.abs(rb.contacts.normals[bed, 2]), 1.0)
    assert course[rb.cell_sets["base"][0]] == -1


def test_wall_with_opening():
    """A window two courses high through a running-bond wall: no brick reaches into it
    (bricks are cut back to its sides) and the bricks' volume is the wall's minus the
    window's."""
    nc, nb = 6, 5
    lb, t, h = BRICK
    window = (0.3, 2 * h, 0.9, 4 * h)
    s = ffdem.masonry.wall(nc, nb, BRICK, openings=[window])
    bricks = s.cell_sets["bricks"]
    expected = (nb * lb * nc * h - (window[2] - window[0]) * (window[3] - window[1])) * t
    np.testing.assert_allclose(s.volumes[bricks].sum(), expected, rtol=1e-12)
    c = s.centroids[bricks]
    inside = (
        (c[:, 0] > window[0])
        & (c[:, 0] < window[2])
        & (c[:, 2] > window[1])
        & (c[:, 2] < window[3])
    )
    assert not inside.any()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_courses": 0, "n_bricks": 3}, "n_courses"),
        ({"n_courses": 2, "n_bricks": 2.5}, "n_bricks"),
        ({"n_courses": 2, "n_bricks": 3, "brick": (0.2, 0.1)}, "brick"),
        ({"n_courses": 2, "n_bricks": 3, "brick": (0.2, -0.1, 0.05)}, "brick"),
        ({"n_courses": 2, "n_bricks": 3, "bond": "flemish"}, "bond"),
        ({"n_courses": 2, "n_bricks": 3, "openings": [(0.1, 0.03, 0.3, 0.14)]}, "bed joint"),
        ({"n_courses": 2, "n_bricks": 3, "openings": [(0.1, 0.0, 5.0, 0.07)]}, "leaves the wall"),
        ({"n_courses": 2, "n_bricks": 3, "openings": [(0.3, 0.0, 0.1, 0.07)]}, "x_min < x_max"),
        ({"n_courses": 2, "n_bricks": 3, "base_height": 0.0}, "base_height"),
    ],
)
def test_bad_wall_input(kwargs, match):
    """Bad counts, sizes, bonds and openings raise InputError naming the argument."""
    with pytest.raises(ffdem.InputError, match=match):
        ffdem.masonry.wall(**kwargs)
