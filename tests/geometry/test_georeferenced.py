"""Georeferenced coordinates: geometry must not depend on where the model sits.

Rock-engineering models live at coordinates of 1e5 … 1e7 m. Areas, normals, volumes and
quadrature weights are formed from model-local and face-local differences, and the lever
arms (point − centroid) of the assembly and the loads from model-local positions
(``BlockSystem.local``), so every result is the same at any offset (docs/geometry.md,
"Georeferenced coordinates"). Global positions near 1e7 m only resolve 1.9e-9 m; a lever
arm formed from them would be off by that much.
"""

from __future__ import annotations

import meshio
import numpy as np
from conftest import global_K, hex_to_tets
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ffdem


def _column(origin, shape=(1, 1, 2), h=0.37):
    s = ffdem.box_grid(shape, h, origin=origin)
    m = ffdem.Model(s, ffdem.Elastic.from_continuum(2e9, 0.25, h))
    m.fix(s.centroids[:, 2] < s.centroids[:, 2].min() + 1e-6 * h)
    m.add_traction(s.boundary.normals[:, 2] > 0.5, (0.0, 0.0, -1e5))
    return s, m, ffdem.solve(m)


def test_georeferenced_box_grid_contact_area_and_column_answer() -> None:
    """Issue: at origin (3.2e6, 1.05e7, 0) the contact area was 0.140625 instead of 0.1369
    and uz 2.6 % off. Now the area is 0.1369 to 1e-12 and the displacements, rotations and
    stresses equal those at the origin (1e-12; the closed form F L / (E A) for uz)."""
    s0, _, r0 = _column((0.0, 0.0, 0.0))
    for origin in [(3.2e6, 1.05e7, 0.0), (512345.67, 4498765.43, 120.5)]:
        s, _, r = _column(origin)
        np.testing.assert_allclose(s.contacts.areas, [0.1369], rtol=1e-12)
        np.testing.assert_allclose(s.boundary.areas, s0.boundary.areas, rtol=1e-12)
        np.testing.assert_allclose(r.displacement, r0.displacement, rtol=1e-12, atol=1e-20)
        np.testing.assert_allclose(r.rotation, r0.rotation, rtol=1e-12, atol=1e-20)
        np.testing.assert_allclose(r.stress, r0.stress, rtol=1e-12, atol=1e-9)
    # The closed form: one joint of kn = E/h under 1e5 Pa shortens by 1e5 h / E.
    np.testing.assert_allclose(r0.displacement[1, 2], -1e5 * 0.37 / 2e9, rtol=1e-12)


def _rotated_tets(offset: np.ndarray, seed: int = 3):
    g = ffdem.box_grid((2, 2, 2), 1.0)
    rng = np.random.default_rng(seed)
    pts = g.mesh_points + rng.uniform(-0.1, 0.1, g.mesh_points.shape)
    tets = hex_to_tets(pts, g.mesh_cells[0][1])
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return pts @ q.T + offset, tets


def test_offset_rotated_tetra_mesh_is_not_refused_as_non_planar() -> None:
    """Issue: tetra or rotated meshes offset by >= 1e5 m were refused as 'not planar' (even
    triangles). Now they import, with the areas and volumes of the same mesh at the origin."""
    for off in (1e5, 3e6, 1e7):
        o = np.array([off, -0.7 * off, 0.3 * off])
        P, tets = _rotated_tets(o)
        far = ffdem.from_meshio(meshio.Mesh(P, [("tetra", tets)]))
        near = ffdem.from_meshio(meshio.Mesh(P - o, [("tetra", tets)]))  # exact shift back
        np.testing.assert_allclose(far.volumes, near.volumes, rtol=1e-12)
        np.testing.assert_allclose(far.contacts.areas, near.contacts.areas, rtol=1e-12)
        np.testing.assert_allclose(far.contacts.normals, near.contacts.normals, atol=1e-12)


def _rel(a, b) -> float:
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    offset=st.tuples(*[st.floats(-1e7, 1e7, allow_nan=False)] * 3),
    h=st.floats(0.2, 5.0),
    nz=st.integers(2, 4),
)
def test_translation_invariance_property(offset, h, nz) -> None:
    """Property: a block column under a top load at any offset up to 1e7 m has the areas,
    normals and quadrature weights of the same column at the origin (1e-12), and its K,
    displacement and stress agree to 1e-9."""
    o = np.array(offset)
    s0, m0, r0 = _column((0.0, 0.0, 0.0), (1, 2, nz), h)
    s1, m1, r1 = _column(o, (1, 2, nz), h)
    for a, b in ((s1.contacts, s0.contacts), (s1.boundary, s0.boundary)):
        np.testing.assert_allclose(a.areas, b.areas, rtol=1e-12)
        np.testing.assert_allclose(a.normals, b.normals, atol=1e-12)
        np.testing.assert_allclose(a.qp_weights, b.qp_weights, rtol=1e-12)
    np.testing.assert_allclose(s1.local.centroids, s0.local.centroids, rtol=0, atol=1e-15)
    bound = 1e-9
    K0, _ = global_K(m0)
    K1, _ = global_K(m1)
    assert abs(K1 - K0).max() <= bound * abs(K0).max()
    assert _rel(r1.displacement, r0.displacement) <= bound
    assert _rel(r1.stress, r0.stress) <= bound


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    offset=st.tuples(*[st.floats(-1e7, 1e7, allow_nan=False)] * 3),
    seed=st.integers(0, 2**16),
)
def test_translation_invariance_property_rotated_tetra_mesh(offset, seed) -> None:
    """Property: a rotated, perturbed tetra mesh at any offset up to 1e7 m, fixed at its
    lowest blocks and loaded by gravity and a lateral force, gives the displacement and K of
    the same (rounded) points moved back to the origin, to 1e-9."""
    o = np.array(offset)
    P, tets = _rotated_tets(o, seed)
    results = []
    systems = [ffdem.from_meshio(meshio.Mesh(pts, [("tetra", tets)])) for pts in (P, P - o)]
    z = systems[1].centroids @ [0.3, -0.2, 0.93]
    top = int(np.argmax(z))
    # The load point is an input: at 4e6 m it is rounded to ~5e-10 m, which alone moves the
    # rotation by ~3e-9. Both models get the same rounded point (p - o is exact, as P - o).
    point = systems[0].centroids[top] + 0.1
    for s, shift in zip(systems, (np.zeros(3), o), strict=True):
        m = ffdem.Model(s, ffdem.Elastic(1e9, 4e8))
        m.fix(z < np.sort(z)[4])
        m.add_gravity(2500.0)
        m.add_force(top, (1e4, 2e3, 0.0), point=point - shift)
        results.append((s, global_K(m)[0], ffdem.solve(m)))
    (s1, K1, r1), (s0, K0, r0) = results
    np.testing.assert_allclose(s1.contacts.areas, s0.contacts.areas, rtol=1e-12)
    np.testing.assert_allclose(s1.contacts.normals, s0.contacts.normals, atol=1e-12)
    assert abs(K1 - K0).max() <= 1e-9 * abs(K0).max()
    assert _rel(r1.displacement, r0.displacement) <= 1e-9
    assert _rel(r1.rotation, r0.rotation) <= 1e-9
