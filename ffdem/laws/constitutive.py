"""The joint constitutive function, evaluated at every contact quadrature point.

One vectorised function, :func:`evaluate`, maps the relative displacement of
every point (in its face frame) and the point's committed history to the
traction, the consistent tangent and the updated history. The implicit Newton
solve and the explicit dynamic relaxation both call it, so both follow the
same law.

Face frame and signs: components are ``(n, s, t)`` with n the contact normal
from ``pairs[:, 0]`` to ``pairs[:, 1]``. ``δ_n > 0`` is opening, and the normal
traction ``σ_n`` is tension positive (the API convention). The spring is

    σ = k (δ − g),     k = diag(k_n, k_s, k_s),

with g the plastic displacement of the point (dilation in g_n, slip in g_s, g_t).

Return mapping (3DEC's Mohr–Coulomb joint, docs/theory.md §12.6), with the strengths of
the point (peak until it first fails, residual after):

1. shear: a trial ``‖τ‖ > c − σ_n tan φ`` slides. The point fails, its
   strengths drop to the residual values, and the traction returns radially
   onto the residual surface. With dilation ψ the plastic multiplier is

       Δγ = (‖τ_tr‖ + σ_n,tr tan φ − c_r) / (k_s + k_n tan φ tan ψ),

   ``g_s += Δγ m`` (m the trial shear direction) and ``g_n += Δγ tan ψ``;
   the returned ``σ_n = σ_n,tr − k_n tan ψ Δγ``.
2. tension: a point opens when its σ_n exceeds T — the trial σ_n of a point
   that does not slide, the returned σ_n (against the residual T) of one that
   does, since dilation lowers σ_n — or when a sliding point's returned
   shear limit is negative (beyond the cone's apex). An open point returns
   onto the tension cut-off of its residual surface, the closest point of the
   convex set ``σ_n ≤ T_r, ‖τ‖ ≤ c_r − σ_n tan φ``: ``σ_n = T* = min(T_r,
   c_r / tan φ)`` and the shear of the trial, capped at ``c_r − T* tan φ``
   (radial return, plastic slip). With the default residual strengths (0), and
   at every NoTension point, that is zero traction and tangent with the shear
   spring reset (g_s := δ_s), so that a closing point starts unstressed in
   shear from where it closes; g_n is kept, so a point re-closes where it
   opened. The cut-off return keeps the step's potential convex when cohesion
   outlives the tension cut-off (docs/nonlinear.md, "Cohesion at the tension
   cut-off").

The tangent is the exact derivative of this map, including the dτ_lim/dσ_n
term that GEOS once missed; it is nonsymmetric whenever ψ ≠ φ.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..geometry import BlockSystem
from ..geometry.faces import FloatArray
from .joint_laws import Elastic, JointLaw, MohrCoulomb, NoTension
from .pool import ArrayPool, empty

#: Point states reported by :func:`evaluate`.
STICK, SLIP, OPEN = 0, 1, 2


@dataclass(frozen=True)
class PointLaw:
    """Law parameters at every contact quadrature point, arrays of shape (Q,).

    Attributes
    ----------
    kn, ks : Pa/m
    tan_phi, tan_psi : friction and dilation, as tangents
    cohesion, tensile : Pa, peak strengths
    res_cohesion, res_tensile : Pa, strengths after first failure
    shear_limited : bool
        The point has a Mohr–Coulomb shear limit.
    tension_limited : bool
        The point has a tensile limit (MohrCoulomb or NoTension).
    """

    kn: FloatArray
    ks: FloatArray
    tan_phi: FloatArray
    tan_psi: FloatArray
    cohesion: FloatArray
    tensile: FloatArray
    res_cohesion: FloatArray
    res_tensile: FloatArray
    shear_limited: np.ndarray
    tension_limited: np.ndarray

    @property
    def n_points(self) -> int:
        return len(self.kn)


@dataclass(frozen=True)
class History:
    """Committed history of every point.

    Attributes
    ----------
    failed : (Q,) bool
        The point has failed in tension or shear (residual strengths apply).
    plastic : (Q, 3) float, m
        Plastic displacement ``(g_n, g_s, g_t)`` in the face frame.
    """

    failed: np.ndarray
    plastic: FloatArray

    @classmethod
    def initial(cls, n_points: int) -> History:
        """Unfailed points with no plastic displacement."""
        return cls(failed=np.zeros(n_points, dtype=bool), plastic=np.zeros((n_points, 3)))

    @property
    def slip(self) -> FloatArray:
        """(Q, 2) accumulated plastic slip, m."""
        return self.plastic[:, 1:]


@dataclass(frozen=True)
class Response:
    """What :func:`evaluate` returns.

    Attributes
    ----------
    traction : (Q, 3) float, Pa
        ``(σ_n, τ_s, τ_t)``, tension positive.
    tangent : (Q, 3, 3) float, Pa/m
        ``∂traction/∂δ`` in the face frame.
    history : History
        History after this evaluation (commit it once the step converges).
    state : (Q,) int
        :data:`STICK`, :data:`SLIP` or :data:`OPEN`.
    opening : (Q,) float, m
        ``δ_n − g_n`` of open points, 0 elsewhere.
    """

    traction: FloatArray
    tangent: FloatArray
    history: History
    state: np.ndarray
    opening: FloatArray

    def tangent_at(self, points: np.ndarray) -> FloatArray:
        """``tangent[points]``, (k, 3, 3) Pa/m, for the (k,) int point indices ``points``.

        A response of the numba law (:class:`_InelasticTangents`) forms it without
        the (Q, 3, 3) array of every point's tangent.
        """
        return np.asarray(self.tangent[points])


class _InelasticTangents(Response):
    """A :class:`Response` that keeps the tangent only at its sliding and open points.

    A sticking point's tangent is the elastic ``diag(k_n, k_s, k_s)``; the full
    (Q, 3, 3) array (72 bytes a point, the largest output of the law, written
    to fresh memory at every evaluation) is formed on first use of
    :attr:`tangent`, with the same values. A Newton iteration reads only the
    points of the contacts that slide or open (:meth:`tangent_at`), and the
    trials its line search rejects none at all.
    """

    def __init__(
        self,
        traction: FloatArray,
        tangent: FloatArray | None,
        history: History,
        state: np.ndarray,
        opening: FloatArray,
        parts: tuple[FloatArray, FloatArray, np.ndarray, FloatArray] | None = None,
    ) -> None:
        # The fields as a Response's (so dataclasses.replace works, with the whole
        # tangent); ``parts``: kn, ks (Q,) of every point, the inelastic points
        # (ascending) and their tangents (k, 3, 3), for a ``tangent`` of None.
        super().__init__(traction, tangent, history, state, opening)  # type: ignore[arg-type]
        self.__dict__["_parts"] = parts

    @property
    def tangent(self) -> FloatArray:
        full = self.__dict__.get("_tangent")
        if full is None:
            kn, ks, points, tangents = self.__dict__["_parts"]
            full = np.zeros((len(kn), 3, 3))
            full[:, 0, 0] = kn
            full[:, 1, 1] = ks
            full[:, 2, 2] = ks
            full[points] = tangents
            self.__dict__["_tangent"] = full
        return np.asarray(full)

    @tangent.setter
    def tangent(self, value: FloatArray | None) -> None:
        # The dataclass __init__ sets the field (None: formed on first use).
        self.__dict__["_tangent"] = value

    def tangent_at(self, points: np.ndarray) -> FloatArray:
        if self.__dict__.get("_tangent") is not None:
            return super().tangent_at(points)
        kn, ks, inelastic, tangents = self.__dict__["_parts"]
        points = np.asarray(points, dtype=np.int64)
        out = np.zeros((len(points), 3, 3))
        out[:, 0, 0] = kn[points]
        out[:, 1, 1] = ks[points]
        out[:, 2, 2] = ks[points]
        if len(inelastic):
            at = np.minimum(np.searchsorted(inelastic, points), len(inelastic) - 1)
            hit = inelastic[at] == points
            out[hit] = tangents[at[hit]]
        return out


def _law_arrays(law: JointLaw) -> tuple[float, ...]:
    if isinstance(law, Elastic):
        return (law.kn, law.ks, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    if isinstance(law, NoTension):
        return (law.kn, law.ks, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    if isinstance(law, MohrCoulomb):
        return (
            law.kn,
            law.ks,
            float(np.tan(np.radians(law.friction_angle))),
            float(np.tan(np.radians(law.dilation_angle))),
            law.cohesion,
            law.tensile_strength,
            law.residual_cohesion,
            law.residual_tensile_strength,
            1.0,
            1.0,
        )
    raise TypeError(f"unknown law {type(law).__name__}")  # pragma: no cover - Model checks


def point_laws(laws: list[JointLaw], law_index: np.ndarray, system: BlockSystem) -> PointLaw:
    """Per-point parameters from a model's laws and its per-contact law index (M,)."""
    table = np.array([_law_arrays(law) for law in laws])
    rows = table[law_index[system.contacts.qp_face]]
    return PointLaw(
        kn=rows[:, 0].copy(),
        ks=rows[:, 1].copy(),
        tan_phi=rows[:, 2].copy(),
        tan_psi=rows[:, 3].copy(),
        cohesion=rows[:, 4].copy(),
        tensile=rows[:, 5].copy(),
        res_cohesion=rows[:, 6].copy(),
        res_tensile=rows[:, 7].copy(),
        shear_limited=rows[:, 8] > 0,
        tension_limited=rows[:, 9] > 0,
    )


def evaluate(
    law: PointLaw,
    delta: FloatArray,
    history: History,
    use_numba: bool | None = None,
    pool: ArrayPool | None = None,
) -> Response:
    """Tractions, consistent tangent and new history at every point.

    Parameters
    ----------
    law : PointLaw
    delta : (Q, 3) float, m
        Total relative displacement ``(δ_n, δ_s, δ_t)`` in the face frame.
    history : History
        Committed history (of the last converged state).
    use_numba : bool or None
        One loop over the points in numba (:mod:`._numba_law`; None: when
        available) or, with False, these numpy expressions, its reference.
    pool : ArrayPool, optional
        Where the numba loop takes its (Q,)- and (Q, 3)-sized outputs from
        (:mod:`.pool`: arrays no one holds any more, instead of fresh pages).

    Returns
    -------
    Response
    """
    nl = _law_kernel() if use_numba is not False else None
    if nl is not None:
        return _evaluate_numba(nl, law, delta, history, pool)
    q = len(delta)
    kn, ks = law.kn, law.ks
    g = history.plastic
    failed = history.failed
    c = np.where(failed, law.res_cohesion, law.cohesion)
    T = np.where(failed, law.res_tensile, law.tensile)
    sn_tr = kn * (delta[:, 0] - g[:, 0])
    ts_tr = ks[:, None] * (delta[:, 1:] - g[:, 1:])
    qn = np.linalg.norm(ts_tr, axis=1)

    f_peak = qn + sn_tr * law.tan_phi - c
    # A point returned onto the surface must read as elastic when re-evaluated.
    f_tol = 1e-12 * (qn + np.abs(sn_tr) * law.tan_phi + c)
    slide = law.shear_limited & (f_peak > f_tol)
    # Sliding points return onto the residual surface; dilation lowers σ_n there,
    # so the tension check of a sliding point uses the returned σ_n (a point
    # that rises by dilation under a constant load must not read as open).
    H = ks + kn * law.tan_phi * law.tan_psi
    dgamma = np.where(slide, (qn + sn_tr * law.tan_phi - law.res_cohesion) / H, 0.0)
    sn_ret = sn_tr - kn * law.tan_psi * dgamma
    tlim_ret = law.res_cohesion - sn_ret * law.tan_phi
    # Roundoff-level tension must not open (and so weaken for good) a point whose
    # stress is ~0: the margin is relative to the point's strengths and traction.
    t_tol = 1e-9 * (law.tensile + law.cohesion) + 1e-12 * (np.abs(sn_tr) + qn)
    open_ = law.tension_limited & np.where(
        slide, sn_ret > law.res_tensile + t_tol, sn_tr > T + t_tol
    )
    # A sliding point beyond the cone's apex, or pulled straight off (no shear
    # direction to return along), opens too.
    open_ |= slide & ((tlim_ret < 0) | (qn <= 1e-300))
    slide &= ~open_

    traction = np.empty((q, 3))
    traction[:, 0] = sn_tr
    traction[:, 1:] = ts_tr
    tangent = np.zeros((q, 3, 3))
    tangent[:, 0, 0] = kn
    tangent[:, 1, 1] = ks
    tangent[:, 2, 2] = ks
    new_plastic = g.copy()
    new_failed = failed | open_ | slide
    state = np.zeros(q, dtype=np.int64)

    if open_.any():
        i = np.flatnonzero(open_)
        traction[i], tangent[i], new_plastic[i, 1:] = _cutoff(
            law, i, ts_tr[i], qn[i], g[i, 1:], delta[i, 1:]
        )
        state[i] = OPEN

    if slide.any():
        i = np.flatnonzero(slide)
        tphi, tpsi = law.tan_phi[i], law.tan_psi[i]
        kni, ksi = kn[i], ks[i]
        qi = qn[i]
        m = ts_tr[i] / qi[:, None]
        Hi = H[i]
        dg = dgamma[i]
        sn = sn_ret[i]
        tlim = tlim_ret[i]
        traction[i, 0] = sn
        traction[i, 1:] = tlim[:, None] * m
        new_plastic[i, 0] += dg * tpsi
        new_plastic[i, 1:] += dg[:, None] * m
        # Derivatives (see the module docstring): σ_n depends on δ_n and, through
        # Δγ, on δ_s; the limit follows σ_n; the direction m turns with δ_s.
        dsn_dn = kni - kni * tpsi * kni * tphi / Hi
        dsn_ds = -(kni * tpsi * ksi / Hi)[:, None] * m
        C = np.zeros((len(i), 3, 3))
        C[:, 0, 0] = dsn_dn
        C[:, 0, 1:] = dsn_ds
        C[:, 1:, 0] = m * (-tphi * dsn_dn)[:, None]
        proj = np.eye(2) - m[:, :, None] * m[:, None, :]
        C[:, 1:, 1:] = m[:, :, None] * (-tphi[:, None] * dsn_ds)[:, None, :] + (
            (tlim * ksi / qi)[:, None, None] * proj
        )
        tangent[i] = C
        state[i] = SLIP

    opening = np.where(open_, delta[:, 0] - g[:, 0], 0.0)
    return Response(
        traction=traction,
        tangent=tangent,
        history=replace(history, failed=new_failed, plastic=new_plastic),
        state=state,
        opening=opening,
    )


def _evaluate_numba(
    nl: Any, law: PointLaw, delta: FloatArray, history: History, pool: ArrayPool | None = None
) -> Response:
    """:func:`evaluate` by the numba twin of its return mapping.

    The kernel writes the tangents of the sliding and open points only; the
    response forms the others (elastic) when asked (:class:`_InelasticTangents`).
    """
    f = np.ascontiguousarray
    kn, ks = f(law.kn, float), f(law.ks, float)
    q = len(kn)
    traction, plastic = empty(pool, (q, 3)), empty(pool, (q, 3))
    failed, state, opening = empty(pool, (q,), bool), empty(pool, (q,), np.int64), empty(pool, (q,))
    points, tangents = nl.return_mapping(
        kn, ks, f(law.tan_phi, float), f(law.tan_psi, float),
        f(law.cohesion, float), f(law.tensile, float), f(law.res_cohesion, float),
        f(law.res_tensile, float), f(law.shear_limited, bool), f(law.tension_limited, bool),
        f(delta, float), f(history.plastic, float), f(history.failed, bool),
        traction, plastic, failed, state, opening,
    )  # fmt: skip
    return _InelasticTangents(
        traction,
        None,
        replace(history, failed=failed, plastic=plastic),
        state,
        opening,
        parts=(kn, ks, points, tangents),
    )


def _law_kernel() -> Any:
    """The numba return mapping, or None (numba missing or ``FFDEM_NO_NUMBA`` set)."""
    import os

    if os.environ.get("FFDEM_NO_NUMBA", "").strip() not in ("", "0"):
        return None
    try:
        from . import _numba_law
    except ImportError:
        return None
    return _numba_law


def _cutoff(
    law: PointLaw,
    i: np.ndarray,
    ts_tr: FloatArray,
    qn: FloatArray,
    slip: FloatArray,
    delta_s: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Return of the open points ``i`` onto the tension cut-off of the residual surface.

    The residual yield set of a Mohr–Coulomb point is ``σ_n ≤ T_r``,
    ``‖τ‖ ≤ c_r − σ_n tan φ``; its cut-off face is ``σ_n = T*`` with
    ``T* = min(T_r, c_r / tan φ)`` (the apex where the cone closes first), on
    which the shear may reach ``cap = c_r − T* tan φ``. The closest point of
    that convex set to a trial beyond the cut-off is ``(T*, τ_tr)`` when
    ``‖τ_tr‖ ≤ cap`` and the corner ``(T*, cap m)`` otherwise
    (docs/nonlinear.md, "Cohesion at the tension cut-off"). With no residual
    strength (the defaults, and every NoTension point) this is zero traction.
    The shear slip is plastic (radial return onto ``cap``); ``g_n`` is left to
    the caller, so that an opening is a gap that re-closes where it opened.

    Returns the tractions (k, 3), tangents (k, 3, 3) and new plastic slips (k, 2).
    """
    mc = law.shear_limited[i]
    tphi, cr, tr = law.tan_phi[i], law.res_cohesion[i], law.res_tensile[i]
    with np.errstate(divide="ignore", invalid="ignore"):
        apex = np.where(tphi > 0, cr / tphi, np.inf)
    t_star = np.where(mc, np.minimum(tr, apex), 0.0)
    cap = np.where(mc, np.maximum(cr - t_star * tphi, 0.0), 0.0)
    ks = law.ks[i]
    k = len(i)
    traction = np.zeros((k, 3))
    tangent = np.zeros((k, 3, 3))
    traction[:, 0] = t_star
    # Inside the cut-off face the shear spring carries the trial; with no cap (the
    # apex at the origin) nothing is carried and the shear spring restarts (g_s := δ_s).
    stick = (qn <= cap) & (cap > 0)
    traction[stick, 1:] = ts_tr[stick]
    tangent[stick, 1, 1] = tangent[stick, 2, 2] = ks[stick]
    new_slip = slip.copy()
    free = ~stick & (cap <= 0)
    new_slip[free] = delta_s[free]
    corner = ~stick & (cap > 0)
    if corner.any():
        m = ts_tr[corner] / qn[corner, None]
        cc, kc, qc = cap[corner], ks[corner], qn[corner]
        traction[corner, 1:] = cc[:, None] * m
        proj = np.eye(2) - m[:, :, None] * m[:, None, :]
        tangent[corner, 1:, 1:] = (cc * kc / qc)[:, None, None] * proj
        new_slip[corner] += ((qc - cc) / kc)[:, None] * m
    return traction, tangent, new_slip


def face_rotations(system: BlockSystem) -> FloatArray:
    """(M, 3, 3) rotation of every contact, rows ``(n, s, t)``: local = R @ global."""
    c = system.contacts
    return np.stack([c.normals, c.tangents, c.bitangents], axis=1)


def _frame_kernels() -> Any:
    """The numba rotation loops, or None (numba missing or ``FFDEM_NO_NUMBA`` set)."""
    import os

    if os.environ.get("FFDEM_NO_NUMBA", "").strip() not in ("", "0"):
        return None
    try:
        from . import _frame_kernels as fk
    except ImportError:
        return None
    return fk


def to_local(
    system: BlockSystem,
    vectors: FloatArray,
    R: FloatArray | None = None,
    use_numba: bool | None = None,
) -> FloatArray:
    """Point vectors (Q, 3) from the global frame to each point's face frame.

    ``use_numba`` (None: when available): one loop reading each face's
    rotation in place; False: the numpy expression, its reference.
    """
    R = face_rotations(system) if R is None else R
    fk = _frame_kernels() if use_numba is not False else None
    if fk is not None:
        return fk.rotate(R, system.contacts.qp_face, np.ascontiguousarray(vectors, float), False)
    return np.einsum("qij,qj->qi", R[system.contacts.qp_face], vectors)


def to_global(
    system: BlockSystem,
    vectors: FloatArray,
    R: FloatArray | None = None,
    use_numba: bool | None = None,
    pool: ArrayPool | None = None,
) -> FloatArray:
    """Point vectors (Q, 3) from each point's face frame to the global frame (:func:`to_local`).

    ``pool``: where the numba loop takes its output from (:mod:`.pool`).
    """
    R = face_rotations(system) if R is None else R
    fk = _frame_kernels() if use_numba is not False else None
    if fk is not None:
        v = np.ascontiguousarray(vectors, float)
        out = empty(pool, v.shape)
        fk.rotate_into(R, system.contacts.qp_face, v, True, out)
        return out
    return np.einsum("qji,qj->qi", R[system.contacts.qp_face], vectors)


def tangent_to_global(
    system: BlockSystem,
    C: FloatArray,
    R: FloatArray | None = None,
    use_numba: bool | None = None,
) -> FloatArray:
    """Point tangents (Q, 3, 3) from the face frame to the global frame: Rᵀ C R."""
    R = face_rotations(system) if R is None else R
    fk = _frame_kernels() if use_numba is not False else None
    if fk is not None:
        return fk.congruence(R, system.contacts.qp_face, np.ascontiguousarray(C, float))
    Rq = R[system.contacts.qp_face]
    return np.swapaxes(Rq, 1, 2) @ C @ Rq
