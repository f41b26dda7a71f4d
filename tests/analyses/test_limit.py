"""Limit analysis (lower-bound LP) against closed forms, and the arch generator.

The LP is the gold reference of the incremental solver on collapse, so it is
checked here against closed forms to 1e-6: toppling (b/h), sliding (tan φ,
with cohesion), tension cut-off, the tetrahedral wedge on two planes, and the
semicircular arch's minimum thickness bracket.
"""

from __future__ import annotations

import numpy as np
import pytest

import ffdem
from ffdem.analyses.limit import LimitInfeasibleError, _triangulate, vertex_areas
from ffdem.masonry import arch
from ffdem.validation import hardcases as hc

RHO, G = 2500.0, 9.81
NT = ffdem.NoTension(kn=1e9, ks=1e9)
# Both routes: the exact cone program (Clarabel) and HiGHS LPs with cutting planes.
SOLVERS = pytest.mark.parametrize("solver", ["clarabel", "highs"])


def mc(phi: float, c: float = 0.0, t: float = 0.0, psi: float | None = None) -> ffdem.MohrCoulomb:
    return ffdem.MohrCoulomb(
        kn=1e9,
        ks=1e9,
        friction_angle=phi,
        cohesion=c,
        tensile_strength=t,
        dilation_angle=phi if psi is None else psi,
    )


def block_on_base(b: float, h: float, law, live_g=(G, 0.0, 0.0)):
    """A b × 1 × h block (block 1) on a fixed base (block 0): live and dead models."""
    s = ffdem.box_grid((1, 1, 2), (b, 1.0, h), origin=(0.0, 0.0, -h))
    live = ffdem.Model(s, law)
    live.fix([0])
    live.add_gravity(RHO, g=live_g)
    dead = ffdem.Model(s, law)
    dead.add_gravity(RHO)
    return s, live, dead


@pytest.mark.parametrize("b, h", [(1.0, 3.0), (1.0, 1.5), (0.5, 4.0)])
@SOLVERS
def test_toppling_is_b_over_h(b: float, h: float, solver: str) -> None:
    """A block on a no-tension base rocks about its edge at λ = b/h (weight W, push λW)."""
    _, live, dead = block_on_base(b, h, NT)
    r = ffdem.limit_analysis(live, dead, solver=solver)
    assert r.load_factor == pytest.approx(b / h, rel=1e-6)


@SOLVERS
def test_toppling_mechanism_is_a_rotation_about_the_edge(solver: str) -> None:
    """The mechanism of a toppling block: rotation about y; the pivot edge stays still."""
    s, live, dead = block_on_base(1.0, 3.0, NT)
    r = ffdem.limit_analysis(live, dead, solver=solver)
    v = r.mechanism[1]
    assert np.allclose(r.mechanism[0], 0.0)  # the fixed base does not move
    assert abs(v[4]) > 0 and np.allclose(v[[1, 3, 5]], 0.0, atol=1e-9)
    pivot = np.array([[1.0, y, 0.0] for y in (0.0, 1.0)])  # leeward base edge (push along +x)
    vel = v[:3] + np.cross(v[3:], pivot - s.centroids[1])
    assert np.allclose(vel, 0.0, atol=1e-8)
    assert np.max(np.linalg.norm(r.mechanism[:, :3], axis=1)) == pytest.approx(1.0)
    assert live.loads.ravel() @ r.mechanism.ravel() > 0  # the live load does positive work


@SOLVERS
def test_stack_topples_at_b_over_total_height(solver: str) -> None:
    """Three cubes under a lateral body force: the base joint governs, λ = b/H = 1/3."""
    sc, ref = hc.toppling(3)
    r = ffdem.limit_analysis(sc.live, sc.dead, solver=solver)
    assert r.load_factor == pytest.approx(ref, rel=1e-6)


@pytest.mark.parametrize("phi", [10.0, 20.0, 35.0])
@SOLVERS
def test_sliding_is_tan_phi_and_dilates_at_phi(phi: float, solver: str) -> None:
    """A flat block slides at λ = tan φ; associative flow lifts it at the angle φ."""
    _, live, dead = block_on_base(4.0, 1.0, mc(phi))
    r = ffdem.limit_analysis(live, dead, solver=solver)
    assert r.load_factor == pytest.approx(np.tan(np.radians(phi)), rel=1e-6)
    v = r.mechanism[1]
    assert v[2] / v[0] == pytest.approx(np.tan(np.radians(phi)), rel=1e-5)
    assert r.info["cone_violation"] <= 1e-8 or "inner" in r.info["cone"]


@SOLVERS
def test_incline_with_cohesion(solver: str) -> None:
    """Gravity tilted by θ > φ and ramped by λ: λ = c A / (W (sin θ − cos θ tan φ))."""
    theta, phi, c = 40.0, 30.0, 2e3
    t = np.radians(theta)
    s, live, _ = block_on_base(2.0, 0.5, mc(phi, c), live_g=(G * np.sin(t), 0.0, -G * np.cos(t)))
    W, A = RHO * s.volumes[1] * G, 2.0
    exact = c * A / (W * (np.sin(t) - np.cos(t) * np.tan(np.radians(phi))))
    r = ffdem.limit_analysis(live, solver=solver)
    assert r.load_factor == pytest.approx(exact, rel=1e-6)


@SOLVERS
def test_tensile_strength_carries_uplift(solver: str) -> None:
    """A block glued by tensile strength T over area A, pulled up by λ P: λ P = T A + W."""
    T, P = 1e4, 1e4
    s = ffdem.box_grid((1, 1, 2), (2.0, 1.0, 0.5))
    live = ffdem.Model(s, mc(30.0, c=2e4, t=T))
    live.fix([0])
    live.add_force([1], (0.0, 0.0, P))
    dead = ffdem.Model(s, mc(30.0))
    dead.add_gravity(RHO)
    W = RHO * G * s.volumes[1]
    r = ffdem.limit_analysis(live, dead, solver=solver)
    assert r.load_factor == pytest.approx((T * 2.0 + W) / P, rel=1e-6)


@SOLVERS
def test_wedge_associative_closed_form_and_non_associative_below(solver: str) -> None:
    """Wedge on two planes, c > 0: ψ = φ matches the lifting mechanism to 1e-6; the
    approximate ψ = 0 iteration stays below it and close to Hoek–Bray's sliding value."""
    sc, assoc = hc.wedge(False)
    r = ffdem.limit_analysis(sc.live, solver=solver)
    assert r.load_factor == pytest.approx(assoc, rel=1e-6)
    sc0, hb = hc.wedge(True)
    r0 = ffdem.limit_analysis(sc0.live, flow="non-associative", solver=solver)
    assert r0.approximate
    assert r0.load_factor <= r.load_factor
    # The iteration is a heuristic; measured −1.5e-7 (Clarabel), −2.8e-5 (HiGHS).
    assert r0.load_factor == pytest.approx(hb, rel=1e-4)
    # The ψ = 0 mechanism slides along the line of intersection (no lift off the planes).
    v = r0.mechanism[0, :3]
    _, n1, n2 = hc.wedge_system()
    assert abs(v @ n1) < 1e-6 and abs(v @ n2) < 1e-6


def test_associative_flag_ignores_dilation() -> None:
    """flow="associative" (default) is the ψ = φ answer whatever the law's ψ."""
    sc0, _ = hc.wedge(True)
    sc, assoc = hc.wedge(False)
    r = ffdem.limit_analysis(sc0.live)
    assert not r.approximate
    assert r.load_factor == pytest.approx(assoc, rel=1e-6)


@pytest.mark.parametrize("n", [40])
@SOLVERS
def test_arch_minimum_thickness_bracket(n: int, solver: str) -> None:
    """Semicircular arch, self-weight only: above t/R ≈ 0.1075 it stands for any multiple of
    its weight (λ unbounded); below it only λ = 0 is admissible."""
    above, _ = hc.arch_scene(n, 0.1075 * 1.01, "self")
    r = ffdem.limit_analysis(above.live, solver=solver)
    assert r.unbounded and r.load_factor == np.inf
    below, _ = hc.arch_scene(n, 0.1075 * 0.99, "self")
    r = ffdem.limit_analysis(below.live, solver=solver)
    assert not r.unbounded and r.load_factor == pytest.approx(0.0, abs=1e-9)
    assert np.any(r.mechanism)  # the collapse mechanism under its own weight


def test_arch_lateral_mechanism_moves_the_arch_only() -> None:
    """Arch under a lateral body force after its weight: abutments still, voussoirs sway."""
    sc, _ = hc.arch_scene(16, 0.15, "lateral")
    r = ffdem.limit_analysis(sc.live, sc.dead)
    assert 0.1 < r.load_factor < 0.2
    ab = sc.live.system.cell_sets["abutments"]
    assert np.allclose(r.mechanism[ab], 0.0)
    vous = sc.live.system.cell_sets["voussoirs"]
    assert np.mean(r.mechanism[vous, 0]) > 0  # sways with the load (+x)


@SOLVERS
def test_elastic_contacts_are_rigid_bonds(solver: str) -> None:
    """Elastic joints have unlimited strength: a glued block never collapses (λ = ∞)."""
    _, live, dead = block_on_base(1.0, 3.0, ffdem.Elastic(kn=1e9, ks=1e9))
    r = ffdem.limit_analysis(live, dead, solver=solver)
    assert r.unbounded and np.isinf(r.load_factor) and not np.any(r.mechanism)


@SOLVERS
def test_dead_load_collapse_raises(solver: str) -> None:
    """Dead loads that no contact forces carry: LimitInfeasibleError, a SolverError."""
    _, live, _ = block_on_base(4.0, 1.0, mc(20.0))
    dead = ffdem.Model(live.system, mc(20.0))
    dead.add_gravity(RHO, g=(G, 0.0, -G))  # pushed at 45° > φ
    with pytest.raises(LimitInfeasibleError, match="dead loads"):
        ffdem.limit_analysis(live, dead, solver=solver)
    assert issubclass(LimitInfeasibleError, ffdem.SolverError)


@SOLVERS
def test_dead_loads_propped_by_the_live_ones_raise(solver: str) -> None:
    """A block pushed down a plane at 40° > φ = 30° by its weight (dead) and pushed
    back up-slope by a live force: equilibrium needs λ in an interval [λ_min, λ_max]
    with λ_min = W (sin θ − cos θ tan φ) / P > 0, so the block slides off under its
    dead load before any live load acts. The maximum alone (λ_max) used to be
    returned; it must be LimitInfeasibleError. Below φ (θ = 25°) the block stands
    alone and λ_max is the closed form of sliding up-slope, W (sin θ + cos θ tan φ) / P."""
    s = ffdem.box_grid((1, 1, 2), (2.0, 2.0, 0.5))
    P = 1e4
    for theta in (40.0, 25.0):
        t = np.radians(theta)
        dead = ffdem.Model(s, mc(30.0))
        dead.fix([0])
        dead.add_gravity(RHO, g=(G * np.sin(t), 0.0, -G * np.cos(t)))
        live = ffdem.Model(s, mc(30.0))
        live.fix([0])
        live.add_force([1], (-P, 0.0, 0.0))
        W = RHO * s.volumes[1] * G
        if theta > 30.0:
            with pytest.raises(LimitInfeasibleError, match="dead loads alone"):
                ffdem.limit_analysis(live, dead, solver=solver)
        else:
            r = ffdem.limit_analysis(live, dead, solver=solver)
            exact = W * (np.sin(t) + np.cos(t) * np.tan(np.radians(30.0))) / P
            assert r.load_factor == pytest.approx(exact, rel=1e-6)


def test_solvers_agree_on_the_wall_and_auto_picks_clarabel() -> None:
    """The two routes agree to 1e-6 on a 20-brick push-over; "auto" uses Clarabel."""
    sc, _ = hc.wall(4, 4)
    a = ffdem.limit_analysis(sc.live, sc.dead, solver="clarabel")
    b = ffdem.limit_analysis(sc.live, sc.dead, solver="highs")
    assert a.load_factor == pytest.approx(b.load_factor, rel=1e-6)
    assert "Clarabel" in ffdem.limit_analysis(sc.live, sc.dead).info["cone"]
    assert "pyramid" in b.info["cone"]


def test_input_errors() -> None:
    """Bad arguments name what is wrong."""
    s, live, dead = block_on_base(1.0, 1.0, NT)
    other = ffdem.Model(ffdem.box_grid((1, 1, 2), 1.0), NT)
    with pytest.raises(ffdem.InputError, match="same BlockSystem"):
        ffdem.limit_analysis(live, other)
    with pytest.raises(ffdem.InputError, match="flow"):
        ffdem.limit_analysis(live, dead, flow="tresca")
    with pytest.raises(ffdem.InputError, match="solver"):
        ffdem.limit_analysis(live, dead, solver="gurobi")
    with pytest.raises(ffdem.InputError, match="facets"):
        ffdem.limit_analysis(live, dead, facets=3)
    with pytest.raises(ffdem.InputError, match="Model"):
        ffdem.limit_analysis(s)  # type: ignore[arg-type]
    empty = ffdem.Model(s, NT)
    with pytest.raises(ffdem.InputError, match="no loads"):
        ffdem.limit_analysis(empty)


def test_tributary_areas_sum_to_contact_areas_and_nonconvex_split() -> None:
    """Vertex areas sum to each contact's area; an L-shaped polygon is ear-clipped."""
    sc, _ = hc.arch_scene(8, 0.2, "lateral")
    c = sc.live.system.contacts
    w = vertex_areas(sc.live)
    per = np.add.reduceat(w, c.vertex_offsets[:-1])
    assert np.allclose(per, c.areas, rtol=1e-12)
    L = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)
    tris = _triangulate(L)

    def tri_area(i: int, j: int, k: int) -> float:
        (ax, ay), (bx, by) = L[j] - L[i], L[k] - L[i]
        return 0.5 * abs(ax * by - ay * bx)

    area = sum(tri_area(*t) for t in tris)
    assert len(tris) == 4 and area == pytest.approx(3.0)


def test_as_result_writes_vtu(tmp_path) -> None:
    """The mechanism goes to VTU through a Result-like view."""
    sc, _ = hc.arch_scene(8, 0.15, "lateral")
    r = ffdem.limit_analysis(sc.live, sc.dead)
    res = r.as_result(sc.live)
    assert np.array_equal(res.displacement, r.mechanism[:, :3])
    assert set(np.unique(res.contact_state)) <= {0, 1, 2} and np.any(res.contact_state == 2)
    blocks, contacts = ffdem.write_vtu(tmp_path / "mech", sc.live, res)
    assert blocks.is_file() and contacts.is_file()
    assert set(r.fields()) == {"velocity", "angular_velocity"}


# -- masonry.arch -----------------------------------------------------------------


def test_arch_geometry() -> None:
    """Voussoir volumes are chord trapezoids × depth; joints are the n − 1 (+ 2) contacts."""
    n, R, t, d = 12, 2.0, 0.3, 0.5
    s = arch(n, R, t, d, abutment_height=0.4)
    dth = np.pi / n
    ring = 0.5 * ((R + t / 2) ** 2 - (R - t / 2) ** 2) * np.sin(dth) * d
    assert np.allclose(s.volumes[:n], ring, rtol=1e-12)
    assert np.allclose(s.volumes[n:], t * 0.4 * d)
    assert s.contacts.n_contacts == n + 1
    assert list(s.cell_sets["springings"]) == [0, n - 1]
    assert list(s.cell_sets["abutments"]) == [n, n + 1]
    assert np.allclose(s.centroids[:n, 1], d / 2)
    assert s.centroids[0, 0] < 0 < s.centroids[n - 1, 0]


def test_pointed_arch_is_symmetric_and_stands() -> None:
    """A pointed arch: mirror-symmetric voussoirs, apex joint on x = 0, stands under its weight."""
    s = arch(10, 1.0, 0.15, 0.5, shape="pointed", abutment_height=0.2)
    assert np.allclose(s.volumes[:5], s.volumes[9::-1][:5])
    assert np.allclose(s.centroids[:5, 0], -s.centroids[9:4:-1, 0])
    m = ffdem.Model(s, NT)
    m.fix(s.cell_sets["abutments"])
    m.add_gravity(RHO)
    assert ffdem.limit_analysis(m).unbounded


def test_arch_input_errors() -> None:
    with pytest.raises(ffdem.InputError, match="even"):
        arch(9, shape="pointed")
    with pytest.raises(ffdem.InputError, match="twice the radius"):
        arch(8, 1.0, 2.5)
    with pytest.raises(ffdem.InputError, match="shape"):
        arch(8, shape="gothic")
    with pytest.raises(ffdem.InputError, match="n_voussoirs"):
        arch(1)


def test_rectangle_corners_get_a_quarter_and_bending_with_tension() -> None:
    """A rectangular contact gives A/4 to each corner, so a bonded joint (tension T, no
    friction limit in compression) rocks about its edge at the rigid-plastic moment:
    λ W h/2 = W b/2 + T A b/2 for a b × 1 × h block pushed sideways by λ W."""
    b, h, T = 1.0, 2.0, 2e3
    s, live, dead = block_on_base(b, h, mc(45.0, c=1e9, t=T))
    w = vertex_areas(live)
    assert np.allclose(w, b * 1.0 / 4)
    W = RHO * G * s.volumes[1]
    r = ffdem.limit_analysis(live, dead)
    assert r.load_factor == pytest.approx((W * b / 2 + T * b * b / 2) / (W * h / 2), rel=1e-6)


def test_arch_minimum_thickness_200_voussoirs() -> None:
    """With 200 voussoirs the LP minimum thickness brackets 0.10747 to ±1e-4:
    t/R = 0.1074 does not carry the self-weight, 0.1076 does (Milankovitch ≈ 0.1075)."""
    below, _ = hc.arch_scene(200, 0.1074, "self")
    assert ffdem.limit_analysis(below.live).load_factor == pytest.approx(0.0, abs=1e-9)
    above, _ = hc.arch_scene(200, 0.1076, "self")
    assert ffdem.limit_analysis(above.live).unbounded


def test_non_convex_contact_dart() -> None:
    """A prism on a dart-shaped (non-convex) base: the areas come from ear clipping and sum
    to the contact area, and the block topples about the base's extreme points: the
    edge x = 0 (push along −x) and the tip vertex x = 2 (push along +x), λ = lever / z_c."""
    import meshio

    dart = [(0.0, 0.0), (2.0, 1.0), (0.0, 2.0), (0.5, 1.0)]  # reflex corner at (0.5, 1)
    pts = np.array([(x, y, z) for z in (-1.0, 0.0, 1.5) for x, y in dart])
    s = ffdem.from_meshio(
        meshio.Mesh(pts, [("hexahedron", np.array([np.arange(8), np.arange(4, 12)]))])
    )
    dead = ffdem.Model(s, NT)
    dead.add_gravity(RHO)
    w = vertex_areas(dead)
    assert w.sum() == pytest.approx(s.contacts.areas[0]) and np.all(w > 0)
    xc, zc = s.centroids[1, 0], s.centroids[1, 2]
    for sign, lever in ((-1.0, xc), (1.0, 2.0 - xc)):
        live = ffdem.Model(s, NT)
        live.fix([0])
        live.add_gravity(RHO, g=(sign * G, 0.0, 0.0))
        assert ffdem.limit_analysis(live, dead).load_factor == pytest.approx(lever / zc, rel=1e-6)
