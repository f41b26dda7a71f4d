"""Water pressure on faces as block loads (ffdem/assembly/water.py).

Why: the water is a dead load computed once, so every solver is only as right
as these loads. Archimedes gives the exact answer for any closed block under
a planar table (``∮ −p n dA = γ_w V_wet e_z``, through the wet centroid), so
the face integration, the clipping at the table and the lever arms are all
checked against it to 1e-10; the contact water must be equal and opposite on
the two blocks; the dyads must give the mean stress of a block under water
(``−p(x_c) I``, from the divergence theorem).
"""

from __future__ import annotations

import numpy as np
import pytest

import ffdem
from ffdem.assembly.water import clip_polygons, fan_rule, uplift
from ffdem.masonry import wall
from ffdem.validation.water import tetrahedron_error

GW = 9810.0


def _model(s: ffdem.BlockSystem) -> ffdem.Model:
    return ffdem.Model(s, ffdem.Elastic(1e9, 1e9))


def _polygon_moments(P: np.ndarray) -> tuple[float, np.ndarray, float]:
    """Area, first moment and ∫x² of a simple polygon in the plane z = 0 (Green's theorem)."""
    x, y = P[:, 0], P[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cr = x * yn - xn * y
    area = cr.sum() / 2
    first = np.array([((x + xn) * cr).sum() / 6, ((y + yn) * cr).sum() / 6])
    xx = ((x * x + x * xn + xn * xn) * cr).sum() / 12
    return float(area), first, float(xx)


@pytest.mark.parametrize(
    "poly",
    [
        [[0, 0], [2, 0], [2, 1], [0, 1]],
        [[0, 0], [3, 0], [3, 2], [2, 2], [2, 0.5], [1, 0.5], [1, 2], [0, 2]],  # a U: non-convex
        [[0, 0], [2, -1], [3, 1], [1, 3], [-1, 1.5]],
    ],
    ids=["rectangle", "U-shape", "pentagon"],
)
@pytest.mark.parametrize("cut", [0.3, 1.0, 1.7])
def test_clipped_fan_rule_integrates_degree_two_exactly(poly, cut) -> None:
    """The part of a polygon below y = cut (convex or not), fanned with the edge-midpoint
    rule: area, first moment and ∫x² equal Green's-theorem values of the clipped region,
    which shapely computes independently."""
    import shapely

    P2 = np.array(poly, dtype=float)
    P = np.column_stack([P2, np.zeros(len(P2))])
    offs, out = clip_polygons(np.array([0, len(P)]), P, cut - P[:, 1])
    pts, w, _ = fan_rule(offs, out, np.array([[0.0, 0.0, 1.0]]))
    region = shapely.Polygon(P2).intersection(shapely.box(-10, -10, 10, cut))
    area = sum(g.area for g in getattr(region, "geoms", [region]))
    first = sum(np.array(g.centroid.coords[0]) * g.area for g in getattr(region, "geoms", [region]))
    xx = sum(
        _polygon_moments(np.array(shapely.geometry.polygon.orient(g, 1.0).exterior.coords)[:-1])[2]
        for g in getattr(region, "geoms", [region])
    )
    assert w.sum() == pytest.approx(area, rel=1e-13)
    assert (w[:, None] * pts[:, :2]).sum(axis=0) == pytest.approx(first, rel=1e-12, abs=1e-13)
    assert (w * pts[:, 0] ** 2).sum() == pytest.approx(xx, rel=1e-12)


def _archimedes_error(s: ffdem.BlockSystem, level: float) -> float:
    """Worst error of every block's water force and moment against γ_w V (fully wet)."""
    m = _model(s)
    m.set_water(level=level)
    assert m.water is not None
    F = m.water.loads
    want = GW * s.volumes
    scale = want.max()
    return float(
        max(
            np.abs(F[:, 2] - want).max() / scale,
            np.abs(F[:, :2]).max() / scale,
            np.abs(F[:, 3:]).max() / (scale * s.length_scale),
        )
    )


@pytest.mark.parametrize(
    "build",
    [
        lambda: ffdem.box_grid((2, 2, 3), (1.0, 2.0, 0.5)),
        lambda: ffdem.box_grid((2, 2, 2), 1.0, origin=(6e5, 4.2e6, 150.0)),
        lambda: ffdem.cut_blocks(
            ((0, 0, 0), (2, 1.5, 1)), [ffdem.JointSet(30, 60, 0.7), ffdem.JointSet(0, 0, 0.5)]
        ),
        lambda: wall(4, 3, (0.5, 0.3, 0.25), bond="running"),
    ],
    ids=["boxes", "georeferenced", "jointed", "running-bond wall"],
)
def test_every_submerged_block_feels_its_buoyancy(build) -> None:
    """Contacts (conforming or not) push blocks apart, boundary faces press inwards: each
    block of a submerged assembly gets exactly γ_w V_b upwards and no moment (1e-10)."""
    s = build()
    assert _archimedes_error(s, float(s.mesh_points[:, 2].max()) + 2.0) < 1e-10


def test_partly_submerged_blocks_feel_the_wet_volume() -> None:
    """A table through the middle of a block row: each block gets γ_w times its wet
    volume, and the vertical joint the table crosses carries the triangular thrust
    γ_w d²/2 per metre (its faces are cut at the table; the face rule alone is 5 % off)."""
    s = ffdem.box_grid((2, 1, 2), (1.0, 1.0, 2.0))
    m = _model(s)
    m.set_water(level=2.7)
    assert m.water is not None
    wet = np.clip(2.7 - (s.centroids[:, 2] - 1.0), 0.0, 2.0) * 1.0
    assert m.water.loads[:, 2] == pytest.approx(GW * wet, rel=1e-12)
    c = s.contacts
    upper = np.flatnonzero((np.abs(c.normals[:, 0]) > 0.5) & (c.centroids[:, 2] > 2.0))
    assert len(upper) == 1
    assert uplift(m.water, s)[upper[0]] == pytest.approx(GW * 0.7**2 / 2, rel=1e-12)


def test_tetrahedron_on_its_apex_half_under_water() -> None:
    """Three faces cut obliquely by the table: force γ_w V (d/h)³ at the wet centroid, the
    moment about the block centroid included (closed form), to 1e-10."""
    assert tetrahedron_error() < 1e-10


def test_contact_water_is_equal_and_opposite() -> None:
    """Water in one joint only (a pressure callable): the two blocks get opposite forces
    and dyads; the uplift is ∫ p dA and the force acts along the contact normal."""
    s = ffdem.box_grid((1, 1, 2), 1.0)
    m = _model(s)
    m.set_water(pressure=lambda p: 1e3 + 2e3 * p[:, 0], contacts=[0])
    w = m.water
    assert w is not None
    assert w.loads[0, :3] == pytest.approx(-w.loads[1, :3], abs=1e-9)
    assert w.loads[1, :3] == pytest.approx([0.0, 0.0, 2e3], rel=1e-12)  # ∫(1e3 + 2e3 x) dA
    # the resultant acts at the centroid of the trapezoidal load, x = (1/2 + 2/3)/2 … about
    # the block centroid x = 0.5: M_y = (x̄ − 0.5) F_z on the upper block (z-force, x-arm).
    xbar = (1e3 * 0.5 + 2e3 / 3) / 2e3
    assert w.loads[1, 4] == pytest.approx(-(xbar - 0.5) * 2e3, rel=1e-12)
    assert np.abs(w.loads[:, :3].sum(axis=0)).max() < 1e-9


def test_boundary_water_is_the_traction_minus_p_n() -> None:
    """On boundary faces the water is add_traction of −p n: the same loads, dyads and
    couples (to rounding)."""
    s = ffdem.box_grid((2, 1, 1), (1.0, 1.0, 2.0))

    def p(x):
        return GW * np.maximum(5.0 - x[:, 2], 0.0)

    m = _model(s)
    m.set_water(pressure=p, boundary=np.arange(s.boundary.n_faces))
    ref = _model(s)
    b = s.boundary
    for f in range(b.n_faces):
        n = b.normals[f]
        ref.add_traction([f], lambda x, n=n: -p(x)[:, None] * n)
    assert m.loads == pytest.approx(ref.loads, rel=1e-12, abs=1e-9)
    assert m.load_dyads == pytest.approx(ref.load_dyads, rel=1e-12, abs=1e-9)
    assert m.load_couples == pytest.approx(ref.load_couples, rel=1e-12, abs=1e-9)


def test_dyads_give_the_mean_stress_of_a_submerged_block() -> None:
    """(1/V) Σ r ⊗ F of the water on a closed block is −p(x_c) I (divergence theorem)."""
    s = ffdem.cut_blocks(((0, 0, 0), (2, 1.5, 1)), [ffdem.JointSet(30, 60, 0.7)])
    m = _model(s)
    m.set_water(level=4.0)
    assert m.water is not None
    mean = m.water.load_dyads / s.volumes[:, None, None]
    pc = GW * (4.0 - s.centroids[:, 2])
    want = -pc[:, None, None] * np.eye(3)
    assert np.abs(mean - want).max() < 1e-9 * pc.max()
