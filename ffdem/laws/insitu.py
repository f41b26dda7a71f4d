"""In-situ (initial) stress: the stressed state a model starts from.

``model.set_initial_stress(sigma)`` describes a stress field σ(x) that the
model carries before any displacement (3DEC's ``insitu``). It enters as

- an initial traction ``τ₀(p) = σ(p) n`` at every contact point (n from
  ``pairs[:, 0]`` to ``pairs[:, 1]``, tension positive: the convention of the
  spring traction τ = D δ, to which it is added);
- an initial block stress ``σ₀ = σ(x_c)`` of every deformable block (the
  block average for a field linear in position), added to ``C : ε``.

Its internal force and equilibrium check are in :mod:`ffdem.assembly.insitu`.

Nonlinear joints (Mohr–Coulomb, no-tension) carry τ₀ in their history: the
spring is ``τ = k (δ − g)``, so a traction τ₀ held at δ = 0 is the
eigen-displacement ``g₀ = −τ₀ / k`` (:func:`carrying_history`,
:func:`insitu_history`), and the return mapping, unchanged, sees the total
traction. :func:`check_held` refuses a start state outside the joints'
strength. :func:`geostatic` gives the usual field ``σ_v = −ρ g d``,
``σ_h = K0 σ_v`` (docs/stages.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry import BlockSystem
from ..geometry.faces import FloatArray
from .constitutive import OPEN, SLIP, History, PointLaw, evaluate, to_local


@dataclass(frozen=True, eq=False)
class InitialState:
    """The in-situ state of a model and the loads it was set against.

    Attributes
    ----------
    tractions : (Q, 3) float, Pa
        ``σ(p) n`` at every contact quadrature point.
    block_stress : (N, 3, 3) float, Pa
        ``σ(x_c)`` of every block (used for deformable blocks).
    loads : (N, 6) float, N and N·m
        The model's loads when the state was set (what it must balance).
    load_dyads : (N, 3, 3) float, N·m
        Their Love–Weber dyads.
    tol : float
        Accepted relative imbalance.
    """

    tractions: FloatArray
    block_stress: FloatArray
    loads: FloatArray
    load_dyads: FloatArray
    tol: float


def evaluate_stress(
    sigma: FloatArray | Callable[[FloatArray], FloatArray], points: FloatArray
) -> FloatArray:
    """σ at points (k, 3) as (k, 3, 3), from a (3, 3) tensor or a callable; checked."""
    k = len(points)
    if callable(sigma):
        val = _real(sigma(points), "initial stress (the callable's result)")
    else:
        arr = _real(sigma, "initial stress")
        if arr.shape != (3, 3):
            raise InputError(
                f"initial stress must be a (3, 3) tensor or a callable, got {arr.shape}"
            )
        val = np.broadcast_to(arr, (k, 3, 3))
    if val.shape != (k, 3, 3):
        raise InputError(f"initial stress must be (3, 3) or return ({k}, 3, 3), got {val.shape}")
    if not np.all(np.isfinite(val)):
        raise InputError("initial stress has non-finite values")
    asym = np.abs(val - np.swapaxes(val, 1, 2)).max(initial=0.0)
    if asym > 1e-9 * max(np.abs(val).max(initial=0.0), 1e-300):
        raise InputError(f"initial stress must be symmetric (max |σ − σᵀ| = {asym:.3g} Pa)")
    return np.array(val)


def _real(values: Any, what: str) -> FloatArray:
    """``values`` as float64, or an InputError naming ``what``.

    A string (``"geostatic"``), ``None``, complex numbers or a ragged nested
    list are refused here by name; ``np.asarray(..., float)`` would raise a
    bare ``ValueError`` or drop the imaginary part.
    """
    if isinstance(values, (str, bytes)) or values is None:
        raise InputError(
            f"{what} must be numbers, got {values!r}: give a (3, 3) tensor (Pa) or a callable "
            "f(points (q, 3)) -> (q, 3, 3), e.g. a geostatic σ_zz = ρ g (z − z_top), "
            'σ_xx = σ_yy = K0 σ_zz (docs/models.md, "In-situ stress")'
        )
    try:
        arr = np.asarray(values)
    except (TypeError, ValueError) as exc:  # ragged nested sequences
        raise InputError(f"{what} must be a regular array of numbers: {exc}") from exc
    if arr.dtype.kind not in "biuf":
        got = "complex values" if arr.dtype.kind == "c" else f"an array of {arr.dtype}"
        raise InputError(f"{what} must be real numbers, got {got}")
    return np.asarray(arr, dtype=np.float64)


def initial_state(system: BlockSystem, sigma: Any) -> tuple[FloatArray, FloatArray]:
    """Contact-point tractions τ₀ (Q, 3), Pa, and block stresses σ₀ (N, 3, 3), Pa."""
    c = system.contacts
    s_pts = evaluate_stress(sigma, c.qp_points)
    tau0 = np.einsum("qij,qj->qi", s_pts, c.normals[c.qp_face])
    return tau0, evaluate_stress(sigma, system.centroids)


def geostatic(
    density: float,
    z_top: float,
    K0: float | tuple[float, float] = 0.5,
    g: float = 9.81,
    direction: Any = (1.0, 0.0, 0.0),
) -> Callable[[FloatArray], FloatArray]:
    """A geostatic stress field σ(points) for :meth:`ffdem.Model.set_initial_stress`.

    ``σ_v = −ρ g d`` with ``d = max(z_top − z, 0)`` the depth (tension positive,
    so compression is negative), and horizontal principal stresses
    ``σ_H = K_H σ_v`` along ``direction`` and ``σ_h = K_h σ_v`` across it.

    Parameters
    ----------
    density : float, kg/m³
        The density of the overburden; the model's gravity (``add_gravity``)
        must use the same density and ``g`` for the state to be balanced.
    z_top : float, m
        Height of the ground surface (zero stress).
    K0 : float or (K_H, K_h)
        Ratio of horizontal to vertical stress; one number for both horizontal
        directions, or the pair along ``direction`` and across it.
    g : float, m/s²
        Acceleration of gravity (its magnitude; gravity acts along −z).
    direction : (3,) or (2,) float
        Horizontal direction of the principal stress ``σ_H`` (default +x).

    Returns
    -------
    callable
        ``f(points (q, 3)) -> (q, 3, 3)``, Pa. Points above ``z_top`` get
        zero stress (the field is then not linear there: keep the model below
        its surface for an exactly balanced state).

    Raises
    ------
    InputError
        A negative or non-finite density, g, z_top or K0, or a direction that
        is not horizontal and non-zero.
    """
    rho = _scalar(density, "density", 0.0)
    gv = _scalar(g, "g", 0.0)
    top = _scalar(z_top, "z_top", -np.inf)
    k = _real(K0, "K0").ravel()
    if k.shape not in ((1,), (2,)) or not np.all(np.isfinite(k)) or np.any(k < 0):
        raise InputError(f"K0 must be one number >= 0 or a pair (K_H, K_h), got {K0!r}")
    kH, kh = (float(k[0]), float(k[-1]))
    d = _real(direction, "direction").ravel()
    if d.shape == (2,):
        d = np.r_[d, 0.0]
    if d.shape != (3,) or not np.all(np.isfinite(d)) or abs(d[2]) > 1e-12 * np.linalg.norm(d):
        raise InputError(f"direction must be a horizontal vector (x, y[, 0]), got {direction!r}")
    n = float(np.linalg.norm(d[:2]))
    if n == 0.0:
        raise InputError("direction must be a non-zero horizontal vector")
    e1 = np.array([d[0] / n, d[1] / n, 0.0])
    e2 = np.array([-e1[1], e1[0], 0.0])
    # σ = σ_v (K_H e1 e1ᵀ + K_h e2 e2ᵀ + e_z e_zᵀ): one constant shape times σ_v(z).
    shape = kH * np.outer(e1, e1) + kh * np.outer(e2, e2)
    shape[2, 2] = 1.0

    def sigma(points: FloatArray) -> FloatArray:
        p = _real(points, "points")
        sv = -rho * gv * np.maximum(top - p[:, 2], 0.0)
        return sv[:, None, None] * shape

    return sigma


def _scalar(value: Any, what: str, least: float) -> float:
    """A finite float >= ``least`` (``-inf``: any finite), or an InputError naming ``what``."""
    arr = _real(value, what)
    if arr.shape != () or not np.isfinite(arr) or arr < least:
        bound = "" if least == -np.inf else f" >= {least:g}"
        raise InputError(f"{what} must be one finite number{bound}, got {value!r}")
    return float(arr)


def carrying_history(
    law: PointLaw,
    tau_local: FloatArray,
    delta_local: FloatArray | None = None,
    failed: np.ndarray | None = None,
) -> History:
    """The point history whose springs carry ``tau_local`` at ``delta_local``.

    The joint law's spring is ``τ = k (δ − g)`` with ``g`` the plastic
    displacement (:mod:`ffdem.laws.constitutive`), so a traction τ₀ held at
    the displacement δ is the eigen-displacement ``g = δ − τ₀ / k``
    (``−τ₀ / k`` at δ = 0, an in-situ state). The return mapping is then the
    law's own: a strength check sees the total traction.

    Parameters
    ----------
    law : PointLaw
    tau_local : (Q, 3) float, Pa
        Tractions ``(σ_n, τ_s, τ_t)`` in the face frames.
    delta_local : (Q, 3) float, m, optional
        Relative displacements in the face frames (default zero).
    failed : (Q,) bool, optional
        Failed flags to keep (default none failed).
    """
    k = np.stack([law.kn, law.ks, law.ks], axis=1)
    g = -np.asarray(tau_local, dtype=float) / k
    if delta_local is not None:
        g = g + delta_local
    flags = np.zeros(len(k), dtype=bool) if failed is None else np.array(failed, dtype=bool)
    return History(failed=flags, plastic=g)


#: Excess over a joint's strength, relative to the largest traction of the start
#: state, that :func:`check_held` takes for rounding rather than a violation.
HELD_TOL = 1e-9


def check_held(
    system: BlockSystem,
    law: PointLaw,
    delta_local: FloatArray,
    history: History,
    was_open: np.ndarray | None,
    what: str,
) -> None:
    """Raise :class:`InputError` where the joints cannot hold the start state.

    The law is evaluated at the start (``delta_local`` with ``history``): a
    point that slides, or opens without having been open (``was_open``), holds
    a traction outside its strength. A nonlinear solve from such a state
    would release the excess at once, not along the load ramp, so it is
    refused (3DEC lets such a joint yield while it cycles to equilibrium;
    docs/stages.md, "In-situ stress with nonlinear joints").

    Parameters
    ----------
    what : str
        What the state is, for the message (``"the in-situ stress"``).
    """
    resp = evaluate(law, delta_local, history)
    bad = resp.state == SLIP
    bad |= (resp.state == OPEN) & (True if was_open is None else ~was_open)
    if not bad.any():
        return
    c = system.contacts
    k = np.stack([law.kn, law.ks, law.ks], axis=1)
    tau = k * (delta_local - history.plastic)  # the traction the start asks the law to hold
    shear = np.linalg.norm(tau[:, 1:], axis=1)
    c_now = np.where(history.failed, law.res_cohesion, law.cohesion)
    excess = np.where(
        resp.state == SLIP,
        shear - (c_now - tau[:, 0] * law.tan_phi),
        tau[:, 0] - np.where(history.failed, law.res_tensile, law.tensile),
    )
    # A converged state carried over sits on its yield surfaces to the rounding of
    # k (δ − g), two large numbers that cancel: an excess below HELD_TOL of the largest
    # traction is that rounding (the law's next evaluation returns it), not a violation.
    bad &= excess > HELD_TOL * float(np.abs(tau).max(initial=0.0))
    if not bad.any():
        return
    p = int(np.flatnonzero(bad)[np.argmax(excess[bad])])
    f = int(c.qp_face[p])
    a, b = (int(x) for x in c.pairs[f])
    kind = "shear" if resp.state[p] == SLIP else "tensile"
    raise InputError(
        f"{what} exceeds the joints' strength at {int(bad.sum())} contact point(s); the "
        f"worst is point {p} of contact {f} (blocks {a} and {b}): σ_n = {tau[p, 0]:.4g} Pa, "
        f"|τ| = {shear[p]:.4g} Pa, {kind} strength exceeded by {excess[p]:.4g} Pa. Give "
        "those joints the strength to hold it, or a state they can hold (docs/stages.md)"
    )


def insitu_history(
    system: BlockSystem, law: PointLaw, tau0: FloatArray, R: FloatArray | None = None
) -> History:
    """The history that starts nonlinear joints in the in-situ state τ₀ (Q, 3), global.

    ``g₀ = −τ₀ / k`` in each face frame (:func:`carrying_history`), checked
    against the joints' strengths (:func:`check_held`). Its ``plastic`` holds
    that offset: the plastic displacement a solve adds is ``plastic − g₀``.

    Raises
    ------
    InputError
        The in-situ tractions exceed the strength of some joint.
    """
    history = carrying_history(law, to_local(system, tau0, R))
    check_held(system, law, np.zeros_like(history.plastic), history, None, "the in-situ stress")
    return history
