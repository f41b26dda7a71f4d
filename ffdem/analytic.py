"""Closed-form reference solutions used to validate the solver.

:func:`boussinesq` gives the displacement and stress in an isotropic linear
elastic half-space under a vertical point load on its free surface.
:func:`incline_factor_of_safety` and :func:`wedge_factor_of_safety` give the
limit-equilibrium factor of safety of a block sliding on one plane and of a
wedge sliding on two (Hoek & Bray), for the strength-reduction factor of
:func:`ffdem.factor_of_safety`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError

__all__ = ["boussinesq", "incline_factor_of_safety", "wedge_factor_of_safety"]


def _finite_scalar(value: object, name: str) -> float:
    try:
        out = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a real number, got {value!r}") from exc
    if not np.isfinite(out):
        raise InputError(f"{name} must be finite, got {out!r}")
    return out


def boussinesq(
    points: ArrayLike, load_point: ArrayLike, P: float, G: float, nu: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""Boussinesq solution: vertical point load on an elastic half-space.

    A vertical point load ``P`` acts at ``load_point`` on the free surface
    ``z = load_point[2]`` of the isotropic linear elastic half-space
    ``z < load_point[2]``. The global frame has its z axis up; ``P > 0``
    pushes down (in -z).

    With depth :math:`\zeta = z_0 - z \ge 0`, offsets :math:`x, y` from the
    load, :math:`r^2 = x^2 + y^2`, :math:`R^2 = r^2 + \zeta^2`, and
    :math:`c = P / (4 \pi G)`:

    .. math::

        u_x &= c\,x\,[\zeta/R^3 - (1-2\nu)/(R(R+\zeta))] \quad (u_y \text{ alike}),\\
        u_z &= -c\,[\zeta^2/R^3 + 2(1-\nu)/R].

    Stress (tension positive), with :math:`A = 1/(R(R+\zeta))`,
    :math:`B = (2R+\zeta)/(R^3(R+\zeta)^2)` and
    :math:`F = (1-2\nu)B - 3\zeta/R^5`:

    .. math::

        \sigma_{xx} &= \tfrac{P}{2\pi}[(1-2\nu)(\zeta/R^3 - A) + x^2 F],\quad
        \sigma_{yy} = \tfrac{P}{2\pi}[(1-2\nu)(\zeta/R^3 - A) + y^2 F],\\
        \sigma_{xy} &= \tfrac{P}{2\pi}\,x y F,\quad
        \sigma_{xz} = \tfrac{3P}{2\pi}\,x\zeta^2/R^5,\quad
        \sigma_{yz} = \tfrac{3P}{2\pi}\,y\zeta^2/R^5,\quad
        \sigma_{zz} = -\tfrac{3P}{2\pi}\,\zeta^3/R^5.

    These are the cylindrical components of Johnson, *Contact Mechanics*
    (1985), eq. 3.21, rotated to Cartesian axes (the :math:`1/r^2` terms
    are rewritten with :math:`r^2 = (R-\zeta)(R+\zeta)` so that the axis is
    regular) and reflected to a z-up frame, which flips the sign of
    :math:`u_z`, :math:`\sigma_{xz}` and :math:`\sigma_{yz}`.

    Parameters
    ----------
    points : array_like, shape (k, 3) or (3,)
        Field points in metres, on or below the surface (depth >= 0).
    load_point : array_like, shape (3,)
        Point of application of the load, in metres; its z is the surface.
    P : float
        Load in newtons; positive pushes down.
    G : float
        Shear modulus in pascals, > 0.
    nu : float
        Poisson's ratio, in (-1, 0.5].

    Returns
    -------
    u : ndarray, shape (k, 3)
        Displacement in metres, global frame (z up).
    sigma : ndarray, shape (k, 3, 3)
        Cauchy stress in pascals, tension positive, global frame.

    Raises
    ------
    InputError
        For non-finite input, bad shapes, ``G <= 0``, ``nu`` outside
        (-1, 0.5], or a point above the surface or at the load point (the
        message names the point index).
    """
    P = _finite_scalar(P, "P")
    G = _finite_scalar(G, "G")
    nu = _finite_scalar(nu, "nu")
    if G <= 0.0:
        raise InputError(f"shear modulus G must be > 0, got {G!r}")
    if not -1.0 < nu <= 0.5:
        raise InputError(f"Poisson's ratio nu must lie in (-1, 0.5], got {nu!r}")
    try:
        pts = np.asarray(points, dtype=np.float64)
        x0 = np.asarray(load_point, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"points and load_point must be numeric arrays: {exc}") from exc
    if x0.shape != (3,):
        raise InputError(f"load_point must have shape (3,), got {x0.shape}")
    if not np.all(np.isfinite(x0)):
        raise InputError(f"load_point must be finite, got {x0.tolist()}")
    if pts.ndim == 1:
        pts = pts.reshape(1, -1)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"points must have shape (k, 3) or (3,), got {np.shape(points)}")

    bad = np.flatnonzero(~np.all(np.isfinite(pts), axis=1))
    if bad.size:
        raise InputError(f"point {bad[0]} is not finite: {pts[bad[0]].tolist()}")
    x = pts[:, 0] - x0[0]
    y = pts[:, 1] - x0[1]
    zeta = x0[2] - pts[:, 2]
    bad = np.flatnonzero(zeta < 0.0)
    if bad.size:
        raise InputError(
            f"point {bad[0]} lies above the free surface z = {x0[2]!r} (depth {zeta[bad[0]]!r})"
        )
    R = np.sqrt(x * x + y * y + zeta * zeta)
    bad = np.flatnonzero(R == 0.0)
    if bad.size:
        raise InputError(f"point {bad[0]} coincides with the load point (singular)")

    m = 1.0 - 2.0 * nu
    R3 = R**3
    R5 = R3 * R * R
    Rz = R + zeta  # > 0 whenever R > 0 and zeta >= 0
    A = 1.0 / (R * Rz)
    B = (2.0 * R + zeta) / (R3 * Rz * Rz)
    F = m * B - 3.0 * zeta / R5

    c = P / (4.0 * np.pi * G)
    h = c * (zeta / R3 - m * A)
    u = np.empty((pts.shape[0], 3))
    u[:, 0] = h * x
    u[:, 1] = h * y
    u[:, 2] = -c * (zeta * zeta / R3 + 2.0 * (1.0 - nu) / R)

    s = P / (2.0 * np.pi)
    iso = m * (zeta / R3 - A)
    shear = 3.0 * s * zeta * zeta / R5
    sig = np.empty((pts.shape[0], 3, 3))
    sig[:, 0, 0] = s * (iso + x * x * F)
    sig[:, 1, 1] = s * (iso + y * y * F)
    sig[:, 2, 2] = -shear * zeta
    sig[:, 0, 1] = sig[:, 1, 0] = s * x * y * F
    sig[:, 0, 2] = sig[:, 2, 0] = shear * x
    sig[:, 1, 2] = sig[:, 2, 1] = shear * y
    return u, sig


def _angle_deg(value: object, name: str, upper: float = 90.0) -> float:
    v = _finite_scalar(value, name)
    if not 0.0 <= v < upper:
        raise InputError(f"{name} must lie in [0, {upper:g}) degrees, got {v!r}")
    return v


def incline_factor_of_safety(
    dip: float, friction_angle: float, cohesion: float = 0.0, area: float = 1.0, weight: float = 1.0
) -> float:
    r"""Factor of safety of a block sliding on a plane (limit equilibrium, dry).

    A block of weight ``W`` rests on a plane dipping at α, in contact over the
    area ``A``; the plane has Coulomb friction φ and cohesion c. Dividing the
    strengths by F (:math:`\tan φ_F = \tan φ / F`, :math:`c_F = c / F`), the
    block is at the limit when the shear strength equals the driving force:

    .. math::

        F = \frac{c A + W \cos α \tan φ}{W \sin α},

    which for c = 0 is :math:`\tan φ / \tan α`, whatever the weight.

    Parameters
    ----------
    dip : float
        α in degrees, in (0, 90).
    friction_angle : float
        φ in degrees, in [0, 90).
    cohesion : float
        c in Pa, >= 0.
    area : float
        A in m², > 0.
    weight : float
        W in N, > 0.

    Returns
    -------
    float
        F (dimensionless).

    Raises
    ------
    InputError
        Non-finite or out-of-range input.
    """
    a = _angle_deg(dip, "dip")
    if a == 0.0:
        raise InputError("dip must be > 0: a block on a level plane has no driving force")
    phi = _angle_deg(friction_angle, "friction_angle")
    c = _finite_scalar(cohesion, "cohesion")
    A = _finite_scalar(area, "area")
    W = _finite_scalar(weight, "weight")
    if c < 0 or A <= 0 or W <= 0:
        raise InputError(f"need cohesion >= 0, area > 0 and weight > 0, got {c!r}, {A!r}, {W!r}")
    ar, pr = np.radians(a), np.radians(phi)
    return float((c * A + W * np.cos(ar) * np.tan(pr)) / (W * np.sin(ar)))


def wedge_factor_of_safety(
    normals: ArrayLike,
    areas: ArrayLike,
    weight: ArrayLike,
    friction_angles: ArrayLike,
    cohesions: ArrayLike = (0.0, 0.0),
) -> float:
    r"""Factor of safety of a wedge sliding on two planes (Hoek & Bray, dry).

    The wedge slides along the line of intersection of its two planes, in
    contact with both; the normal forces are then fixed by the equilibrium
    across that line, and the shear strength of each plane acts against the
    sliding (Hoek & Bray, *Rock Slope Engineering*, 3rd ed. 1981, ch. 8;
    Wyllie & Mah 2004, ch. 7). In vector form, with :math:`n_i` the unit normals
    pointing into the wedge, :math:`e` the unit vector along :math:`n_1 \times
    n_2` with :math:`W \cdot e > 0` (down the line) and :math:`W_\perp = W -
    (W \cdot e) e`, the normal forces solve :math:`N_1 n_1 + N_2 n_2 =
    -W_\perp` and

    .. math::

        F = \frac{c_1 A_1 + c_2 A_2 + N_1 \tan φ_1 + N_2 \tan φ_2}{W \cdot e}.

    Parameters
    ----------
    normals : (2, 3) float
        Unit normals of the two planes, pointing into the wedge (scaled to unit
        length here).
    areas : (2,) float
        Contact areas, m², > 0.
    weight : (3,) float
        The weight (or any driving force) of the wedge, N.
    friction_angles : (2,) float
        Degrees, in [0, 90).
    cohesions : (2,) float
        Pa, >= 0.

    Returns
    -------
    float
        F; ``inf`` when the force has no component down the line.

    Raises
    ------
    InputError
        Bad shapes or values, parallel planes, or a wedge that would leave one
        plane (a negative normal force: it slides on one plane or lifts off,
        and this formula does not apply).
    """
    try:
        n = np.array(normals, dtype=np.float64)
        A = np.asarray(areas, dtype=np.float64)
        W = np.asarray(weight, dtype=np.float64)
        phi = np.asarray(friction_angles, dtype=np.float64)
        c = np.asarray(cohesions, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"wedge_factor_of_safety: non-numeric input ({exc})") from exc
    shapes = {"normals": (n, (2, 3)), "areas": (A, (2,)), "weight": (W, (3,)),
              "friction_angles": (phi, (2,)), "cohesions": (c, (2,))}  # fmt: skip
    for name, (arr, shape) in shapes.items():
        if arr.shape != shape:
            raise InputError(f"{name} must have shape {shape}, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{name} must be finite, got {arr.tolist()}")
    if np.any(A <= 0) or np.any(c < 0) or np.any(phi < 0) or np.any(phi >= 90):
        raise InputError("need areas > 0, cohesions >= 0 and friction angles in [0, 90)")
    length = np.linalg.norm(n, axis=1)
    if np.any(length == 0):
        raise InputError("normals must be non-zero vectors")
    n = n / length[:, None]
    e = np.cross(n[0], n[1])
    if np.linalg.norm(e) < 1e-9:
        raise InputError("the two planes are parallel: no line of intersection")
    e /= np.linalg.norm(e)
    if W @ e < 0:
        e = -e
    drive = float(W @ e)
    w_perp = W - drive * e
    N = np.linalg.lstsq(n.T, -w_perp, rcond=None)[0]
    if np.any(N < 0):
        k = int(np.argmin(N))
        raise InputError(
            f"the wedge leaves plane {k + 1} (normal force {N[k]:.4g} N < 0): it does not "
            "slide on both planes"
        )
    if drive <= 0:
        return float("inf")
    return float((c @ A + N @ np.tan(np.radians(phi))) / drive)
