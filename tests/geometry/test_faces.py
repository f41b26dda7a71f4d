"""Face geometry and quadrature."""

from __future__ import annotations

import numpy as np
import pytest

from ffdem import InputError
from ffdem.geometry.faces import build_faces


def _exact_moments(poly: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Area, first and second moments of a planar polygon by exact triangle formulas."""
    c0 = poly[0]
    A = 0.0
    S1 = np.zeros(3)
    S2 = np.zeros((3, 3))
    n = np.cross(poly[1] - poly[0], poly[2] - poly[0])
    n /= np.linalg.norm(n)
    for i in range(1, len(poly) - 1):
        v = np.array([c0, poly[i], poly[i + 1]])
        a = 0.5 * np.dot(np.cross(v[1] - v[0], v[2] - v[0]), n)
        s = v.sum(axis=0)
        A += a
        S1 += a * s / 3
        S2 += a / 12 * (v.T @ v + np.outer(s, s))
    return A, S1, S2


def _random_plane(rng: np.random.Generator, uv: np.ndarray) -> np.ndarray:
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return rng.normal(size=3) + uv[:, :1] * Q[:, 0] + uv[:, 1:2] * Q[:, 1]


POLYGONS = {
    "triangle": np.array([[0.0, 0.0], [2.0, 0.3], [0.4, 1.7]]),
    "skew quad": np.array([[0.0, 0.0], [2.0, 0.2], [2.5, 1.8], [-0.3, 1.2]]),
    "non-convex quad": np.array([[0.0, 0.0], [2.0, 0.0], [0.6, 0.5], [0.0, 2.0]]),
    "non-convex quad, reflex first": np.array([[0.6, 0.5], [0.0, 2.0], [0.0, 0.0], [2.0, 0.0]]),
    "pentagon": np.array([[0.0, 0.0], [2.0, 0.0], [2.6, 1.0], [1.0, 2.0], [-0.4, 1.0]]),
    "hexagon": np.array([[np.cos(t), np.sin(t)] for t in np.linspace(0, 2 * np.pi, 7)[:-1]]),
}


@pytest.mark.parametrize("rule", ["lobatto", "gauss"])
@pytest.mark.parametrize("name", list(POLYGONS))
def test_quadrature_exact_for_degree_two(name: str, rule: str, rng: np.random.Generator) -> None:
    """Each rule integrates 1, x and x xᵀ exactly: the face-spring integrand is quadratic,
    so both rules give the same elastic stiffness."""
    poly = _random_plane(rng, POLYGONS[name])
    f = build_faces(np.array([0, len(poly)]), poly, rule=rule)
    A, S1, S2 = _exact_moments(poly)
    w, p = f.qp_weights, f.qp_points
    assert np.isclose(w.sum(), A, rtol=1e-13)
    assert np.isclose(f.areas[0], A, rtol=1e-13)
    np.testing.assert_allclose(w @ p, S1, rtol=1e-12, atol=1e-12 * A)
    np.testing.assert_allclose((w[:, None] * p).T @ p, S2, rtol=1e-12, atol=1e-12 * A)
    np.testing.assert_allclose(f.centroids[0], S1 / A, atol=1e-12)
    # Frame: unit, right-handed, normal by the right-hand rule on the vertex order.
    n, s, t = f.normals[0], f.tangents[0], f.bitangents[0]
    np.testing.assert_allclose(np.linalg.det(np.array([n, s, t])), 1.0, atol=1e-12)
    assert np.dot(np.cross(poly[1] - poly[0], poly[2] - poly[1]), n) > 0


@pytest.mark.parametrize(("rule", "counts"), [("gauss", [4, 6]), ("lobatto", [9, 14])])
def test_quad_point_counts_and_nonconvex_falls_back(rule: str, counts: list[int]) -> None:
    """Convex quads use 2 × 2 Gauss or 3 × 3 Gauss–Lobatto points; a non-convex quad is
    split into two triangles (3 or 7 points each) so that all weights stay positive."""
    polys = [POLYGONS["skew quad"], POLYGONS["non-convex quad"]]
    coords = np.concatenate([np.c_[p, np.zeros(len(p))] for p in polys])
    f = build_faces(np.array([0, 4, 8]), coords, rule=rule)
    assert list(np.diff(f.qp_offsets)) == counts
    assert np.all(f.qp_face == np.repeat([0, 1], counts))
    assert np.all(f.qp_weights > 0)


@pytest.mark.parametrize("name", list(POLYGONS))
def test_lobatto_rule_has_every_vertex(name: str) -> None:
    """A hinge forms at an edge only if the resultant of the compressed points can reach it:
    the default rule must carry a point with positive weight at every polygon vertex
    (the convex hull of its points is then the whole face)."""
    poly = np.c_[POLYGONS[name], np.zeros(len(POLYGONS[name]))]
    f = build_faces(np.array([0, len(poly)]), poly)
    for v in poly:
        at = np.linalg.norm(f.qp_points - v, axis=1) < 1e-12
        assert at.any() and f.qp_weights[at].sum() > 0, v


def test_lobatto_quad_is_exact_for_cubics(rng: np.random.Generator) -> None:
    """3 × 3 Gauss–Lobatto is exact for degree 3 per direction: x³ and x²y on a rectangle."""
    rect = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [2.0, 1.5, 0.0], [0.0, 1.5, 0.0]])
    f = build_faces(np.array([0, 4]), rect)
    x, y = f.qp_points[:, 0], f.qp_points[:, 1]
    assert np.isclose(f.qp_weights @ x**3, 2.0**4 / 4 * 1.5, rtol=1e-13)
    assert np.isclose(f.qp_weights @ (x**2 * y), 8 / 3 * 1.5**2 / 2, rtol=1e-13)


def test_bad_rule_rejected() -> None:
    """Unknown rules and too few points (inexact stiffness) are InputErrors."""
    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=float)
    with pytest.raises(InputError, match="unknown face rule"):
        build_faces(np.array([0, 3]), tri, rule="newton-cotes")
    with pytest.raises(InputError, match=">= 3 for the 'lobatto' rule"):
        build_faces(np.array([0, 3]), tri, quad_order=2)


def test_non_planar_face_rejected() -> None:
    """A warped quad is rejected, naming the face."""
    quad = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0.05], [0, 1, 0]], dtype=float)
    with pytest.raises(InputError, match="face 0 is not planar"):
        build_faces(np.array([0, 4]), quad)
    # Within tolerance it is accepted.
    build_faces(np.array([0, 4]), quad, planarity_tol=0.1)


def test_degenerate_and_nonfinite_faces_rejected() -> None:
    """Zero-area polygons and NaN vertices raise InputError naming the face."""
    line = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], dtype=float)
    ok = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=float)
    with pytest.raises(InputError, match="face 1 has zero area"):
        build_faces(np.array([0, 3, 6]), np.vstack([ok, line]))
    bad = ok.copy()
    bad[2, 1] = np.nan
    with pytest.raises(InputError, match="face 1 has a non-finite"):
        build_faces(np.array([0, 3, 6]), np.vstack([ok, bad]))
