"""Checks of the Boussinesq half-space solution in ffdem.analytic."""

from __future__ import annotations

import numpy as np
import pytest

from ffdem.analytic import boussinesq
from ffdem.errors import InputError

G = 3.0e9
NU = 0.27
P = 2.5e4
LOAD = np.array([0.4, -1.1, 2.0])

# Interior points (depth > 0), including one on the load axis.
INTERIOR = LOAD + np.array(
    [
        [0.0, 0.0, -0.7],
        [0.3, 0.0, -0.5],
        [-0.4, 0.6, -1.2],
        [1.5, -2.0, -0.3],
        [0.05, 0.02, -0.01],
        [-3.0, 4.0, -5.0],
    ]
)


def _grad_u(points: np.ndarray, nu: float = NU) -> np.ndarray:
    """Central-difference gradient du_i/dx_j, shape (k, 3, 3), step relative to R."""
    R = np.linalg.norm(points - LOAD, axis=1)
    grad = np.empty((len(points), 3, 3))
    for j in range(3):
        step = np.zeros_like(points)
        step[:, j] = 1e-4 * R
        up, _ = boussinesq(points + step, LOAD, P, G, nu)
        um, _ = boussinesq(points - step, LOAD, P, G, nu)
        grad[:, :, j] = (up - um) / (2.0 * step[:, j : j + 1])
    return grad


def test_stress_matches_displacement_gradient() -> None:
    """Fails if the returned sigma is not Hooke's law applied to sym grad of the returned u."""
    grad = _grad_u(INTERIOR)
    eps = 0.5 * (grad + grad.transpose(0, 2, 1))
    lam = 2.0 * G * NU / (1.0 - 2.0 * NU)
    tr = np.trace(eps, axis1=1, axis2=2)
    sig_fd = 2.0 * G * eps + lam * tr[:, None, None] * np.eye(3)
    _, sig = boussinesq(INTERIOR, LOAD, P, G, NU)
    scale = np.abs(sig).max(axis=(1, 2))[:, None, None]
    assert np.all(np.abs(sig_fd - sig) <= 1e-6 * scale)


def test_incompressible_limit_divergence_free() -> None:
    """Fails if u is not volume-preserving (div u = 0) for nu = 0.5."""
    grad = _grad_u(INTERIOR, nu=0.5)
    div = np.trace(grad, axis1=1, axis2=2)
    scale = np.abs(grad).max(axis=(1, 2))
    assert np.all(np.abs(div) <= 1e-6 * scale)


def test_equilibrium() -> None:
    """Fails if the returned stress field has non-zero divergence (no body force) inside."""
    R = np.linalg.norm(INTERIOR - LOAD, axis=1)
    div = np.zeros((len(INTERIOR), 3))
    for j in range(3):
        step = np.zeros_like(INTERIOR)
        step[:, j] = 1e-4 * R
        _, sp = boussinesq(INTERIOR + step, LOAD, P, G, NU)
        _, sm = boussinesq(INTERIOR - step, LOAD, P, G, NU)
        div += (sp[:, :, j] - sm[:, :, j]) / (2.0 * step[:, j : j + 1])
    _, sig = boussinesq(INTERIOR, LOAD, P, G, NU)
    scale = np.abs(sig).max(axis=(1, 2)) / R
    assert np.all(np.abs(div) <= 1e-6 * scale[:, None])


def test_stress_symmetric() -> None:
    """Fails if the returned stress tensor is not symmetric."""
    _, sig = boussinesq(INTERIOR, LOAD, P, G, NU)
    np.testing.assert_array_equal(sig, sig.transpose(0, 2, 1))


def test_surface_traction_free() -> None:
    """Fails if the free surface z = z0 carries traction sigma . e_z away from the load."""
    rng = np.random.default_rng(0)
    xy = rng.uniform(-3.0, 3.0, size=(50, 2))
    pts = np.column_stack([xy[:, 0] + LOAD[0], xy[:, 1] + LOAD[1], np.full(50, LOAD[2])])
    _, sig = boussinesq(pts, LOAD, P, G, NU)
    scale = np.abs(sig).max()
    assert scale > 0.0
    np.testing.assert_allclose(sig[:, :, 2], 0.0, atol=1e-12 * scale)


def test_vertical_force_balance_on_deep_plane() -> None:
    """Fails if the traction on a horizontal plane at depth d does not sum to (0, 0, -P)."""
    d = 0.8
    # r = d tan(t), t in [0, pi/2): Gauss-Legendre in t, uniform (periodic) rule in theta.
    tg, wg = np.polynomial.legendre.leggauss(200)
    t = 0.25 * np.pi * (tg + 1.0)
    wt = 0.25 * np.pi * wg
    r = d * np.tan(t)
    jac = d / np.cos(t) ** 2
    nth = 64
    th = 2.0 * np.pi * np.arange(nth) / nth + 0.1
    rr, tt = np.meshgrid(r, th, indexing="ij")
    w = (wt * jac * r)[:, None] * np.full(nth, 2.0 * np.pi / nth)[None, :]
    pts = np.column_stack(
        [
            LOAD[0] + (rr * np.cos(tt)).ravel(),
            LOAD[1] + (rr * np.sin(tt)).ravel(),
            np.full(rr.size, LOAD[2] - d),
        ]
    )
    _, sig = boussinesq(pts, LOAD, P, G, NU)
    force = (sig[:, :, 2] * w.ravel()[:, None]).sum(axis=0)  # sum of sigma . e_z dA
    np.testing.assert_allclose(force, [0.0, 0.0, -P], rtol=0.0, atol=1e-3 * P)


def test_axis_values() -> None:
    """Fails if on-axis settlement or sigma_zz has the wrong value or sign (e.g. 2P/2pi typo)."""
    depths = np.array([0.01, 0.5, 3.0])
    pts = LOAD + np.column_stack([np.zeros(3), np.zeros(3), -depths])
    u, sig = boussinesq(pts, LOAD, P, G, NU)
    np.testing.assert_allclose(u[:, 2], -P * (3.0 - 2.0 * NU) / (4.0 * np.pi * G * depths))
    np.testing.assert_allclose(u[:, :2], 0.0, atol=0.0)
    np.testing.assert_allclose(sig[:, 2, 2], -3.0 * P / (2.0 * np.pi * depths**2))
    # On the axis the state is axisymmetric: sigma_xx = sigma_yy, no shear.
    np.testing.assert_allclose(sig[:, 0, 0], sig[:, 1, 1])
    off = sig[:, [0, 0, 1], [1, 2, 2]]
    np.testing.assert_allclose(off, 0.0, atol=0.0)


def test_surface_displacement() -> None:
    """Fails if surface settlement is not P(1-nu)/(2 pi G r) downward with inward u_r."""
    r = np.array([0.2, 1.0, 4.0])
    pts = LOAD + np.column_stack([r, np.zeros(3), np.zeros(3)])
    u, _ = boussinesq(pts, LOAD, P, G, NU)
    np.testing.assert_allclose(u[:, 2], -P * (1.0 - NU) / (2.0 * np.pi * G * r))
    np.testing.assert_allclose(u[:, 0], -P * (1.0 - 2.0 * NU) / (4.0 * np.pi * G * r))


def test_translation_invariance() -> None:
    """Fails if the result depends on the load position other than through p - load_point."""
    shift = np.array([10.0, -7.0, 3.5])
    u1, s1 = boussinesq(INTERIOR, LOAD, P, G, NU)
    u2, s2 = boussinesq(INTERIOR + shift, LOAD + shift, P, G, NU)
    np.testing.assert_allclose(u2, u1, rtol=1e-9, atol=1e-12 * np.abs(u1).max())
    np.testing.assert_allclose(s2, s1, rtol=1e-9, atol=1e-12 * np.abs(s1).max())


def test_linearity_and_modulus_scaling() -> None:
    """Fails if u is not linear in P and 1/G, or sigma is not linear in P and free of G."""
    u1, s1 = boussinesq(INTERIOR, LOAD, P, G, NU)
    u2, s2 = boussinesq(INTERIOR, LOAD, -2.0 * P, G, NU)
    u3, s3 = boussinesq(INTERIOR, LOAD, P, 5.0 * G, NU)
    np.testing.assert_allclose(u2, -2.0 * u1, rtol=1e-12)
    np.testing.assert_allclose(s2, -2.0 * s1, rtol=1e-12)
    np.testing.assert_allclose(u3, u1 / 5.0, rtol=1e-12)
    np.testing.assert_allclose(s3, s1, rtol=1e-12)


def test_single_point_shape_and_vectorised_agreement() -> None:
    """Fails if a (3,) point does not give (1,3),(1,3,3) equal to the batched result."""
    u_all, s_all = boussinesq(INTERIOR, LOAD, P, G, NU)
    u, s = boussinesq(INTERIOR[2], LOAD, P, G, NU)
    assert u.shape == (1, 3) and s.shape == (1, 3, 3)
    np.testing.assert_array_equal(u[0], u_all[2])
    np.testing.assert_array_equal(s[0], s_all[2])


@pytest.mark.parametrize(
    ("bad_point", "pattern"),
    [
        (LOAD + [0.1, 0.0, 1e-3], "point 2"),  # above the surface
        (LOAD, "point 2"),  # at the load point
        ([np.nan, 0.0, 0.0], "point 2"),  # non-finite
        ([0.0, np.inf, 0.0], "point 2"),
    ],
)
def test_invalid_points_name_index(bad_point: object, pattern: str) -> None:
    """Fails if a bad point is accepted or the error does not name its index."""
    pts = np.array([INTERIOR[0], INTERIOR[1], bad_point, INTERIOR[3]], dtype=float)
    with pytest.raises(InputError, match=pattern):
        boussinesq(pts, LOAD, P, G, NU)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"G": 0.0},
        {"G": -1.0},
        {"G": np.inf},
        {"nu": 0.5000001},
        {"nu": -1.0},
        {"nu": np.nan},
        {"P": np.nan},
        {"load_point": [0.0, np.nan, 0.0]},
        {"load_point": [0.0, 0.0]},
        {"points": np.zeros((2, 2))},
    ],
)
def test_invalid_parameters(kwargs: dict[str, object]) -> None:
    """Fails if an invalid modulus, Poisson's ratio, load or shape is accepted silently."""
    args: dict[str, object] = {
        "points": INTERIOR,
        "load_point": LOAD,
        "P": P,
        "G": G,
        "nu": NU,
    }
    args.update(kwargs)
    with pytest.raises(InputError):
        boussinesq(**args)  # type: ignore[arg-type]


def test_surface_points_valid_and_input_error_is_value_error() -> None:
    """Fails if surface points (depth 0, r > 0) are rejected or InputError is not a ValueError."""
    u, s = boussinesq(LOAD + [1.0, 0.0, 0.0], LOAD, P, G, 0.5)
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(s))
    assert issubclass(InputError, ValueError)


@pytest.mark.parametrize(("radius", "nu"), [(0.05, NU), (1.0, NU), (7.0, 0.0), (2.0, 0.5)])
def test_vertical_force_across_hemisphere(radius: float, nu: float) -> None:
    """Fails if the traction on a hemisphere around the load does not balance P.

    The material outside a hemisphere of radius a centred on the load pulls on it with
    ∫ σ n dA over the curved surface (the flat part is the free surface), which must
    balance the load (0, 0, -P): the integral is (0, 0, +P) for every a and ν.
    """
    # phi from the -z axis in [0, pi/2] (Gauss-Legendre), theta periodic (uniform rule).
    pg, wg = np.polynomial.legendre.leggauss(80)
    phi = 0.25 * np.pi * (pg + 1.0)
    wphi = 0.25 * np.pi * wg
    nth = 48
    th = 2.0 * np.pi * (np.arange(nth) + 0.3) / nth
    pp, tt = np.meshgrid(phi, th, indexing="ij")
    n = np.column_stack(
        [(np.sin(pp) * np.cos(tt)).ravel(), (np.sin(pp) * np.sin(tt)).ravel(), -np.cos(pp).ravel()]
    )
    w = (wphi * radius**2 * np.sin(phi))[:, None] * np.full(nth, 2.0 * np.pi / nth)[None, :]
    _, sig = boussinesq(LOAD + radius * n, LOAD, P, G, nu)
    force = (np.einsum("kij,kj->ki", sig, n) * w.ravel()[:, None]).sum(axis=0)
    np.testing.assert_allclose(force, [0.0, 0.0, P], rtol=0.0, atol=1e-9 * P)
