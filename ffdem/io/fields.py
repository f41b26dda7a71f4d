"""Fields at points for output: block motion and contact-point results.

Output is the only place that needs results at vertices and face points, so
the pieces that give them live here:

- :func:`block_motion`: the displacement of points that move with a block,
  the field the solve used: ``u + θ × (x − x_c)`` for a rigid block and the
  affine ``u + θ × (x − x_c) + ε (x − x_c)`` for a deformable one
  (:func:`ffdem.assembly.deformable.point_displacement`; docs/theory.md,
  "Deformable blocks");
- :func:`rigid_motion`: its rigid part alone (small rotations, as in the solve);
- :func:`point_results`: the per-point contact state and traction of a
  :class:`~ffdem.Result`. It is the one place that knows where a result keeps
  them, so a change of that storage is a change here only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..analyses.result import Result
from ..assembly import deformable as dfm
from ..assembly.joints import joint_response
from ..assembly.stress import contact_mean_tractions
from ..geometry.faces import FloatArray, IntArray
from ..laws.constitutive import History, evaluate, face_rotations, point_laws, to_global, to_local
from ..laws.continuum import tensor_to_voigt
from ..model import Model

#: Relative agreement (of the largest contact stress) within which re-evaluated
#: tractions reproduce a result's contact stresses (:func:`point_results`).
MATCH_TOL = 1e-6


def rigid_motion(
    result: Result, centroids: FloatArray, blocks: IntArray, points: FloatArray
) -> FloatArray:
    """Displacement of ``points`` (k, 3) that move with ``blocks`` (k,), m.

    ``u_b + θ_b × (x − c_b)``: the small-rotation kinematics of the solve.
    """
    r = points - centroids[blocks]
    return result.displacement[blocks] + np.cross(result.rotation[blocks], r)


def block_dofs(result: Result) -> FloatArray:
    """The block DOFs of ``result``: (N, 6) for a rigid-block model, (N, 12) with strains.

    The strain columns are Voigt with engineering shears, the layout of
    :mod:`ffdem.assembly.deformable` (zero for the rigid blocks of a mixed model).
    """
    if result.strain is None:
        return result.dofs
    e = tensor_to_voigt(result.strain)
    e[:, 3:] *= 2.0  # engineering shears γ = 2ε
    return np.hstack([result.displacement, result.rotation, e])


def block_motion(
    result: Result, centroids: FloatArray, blocks: IntArray, points: FloatArray
) -> FloatArray:
    """Displacement of ``points`` (k, 3) that move with ``blocks`` (k,), m.

    A result without strains (a rigid-block model) gives :func:`rigid_motion`,
    bit for bit; one with strains the affine field of the solve,
    ``u_b + θ_b × r + ε_b r`` with ``r = x − c_b``, for every block (the strain
    of a rigid block is zero).
    """
    if result.strain is None:
        return rigid_motion(result, centroids, blocks, points)
    q = block_dofs(result)[blocks]
    return dfm.point_displacement(centroids[blocks], points, q)


def _point_tractions(model: Model, result: Result, history: History) -> FloatArray:
    """Joint tractions (Q, 3), Pa, at the contact points for the DOFs of ``result``."""
    system = model.system
    law = point_laws(model.laws, model.law_index, system)
    if result.strain is None:
        return joint_response(system, law, result.dofs, history).tau
    R = face_rotations(system)
    delta = dfm.relative_displacement(system, block_dofs(result))
    tau = to_global(system, evaluate(law, to_local(system, delta, R), history).traction, R)
    st = model.initial_stress
    # A stored history carries the in-situ tractions itself (its eigen-displacement
    # g₀ = −τ₀/k, ffdem/laws/insitu.py); an elastic solve's result has none.
    return tau if st is None or result.point_history is not None else tau + st.tractions


@dataclass(frozen=True)
class PointResults:
    """Contact-point results of a solve (``None`` where the solve did not give them).

    Attributes
    ----------
    state : (Q,) int or None
        0 stick, 1 slip, 2 open at every contact quadrature point.
    traction : (Q, 3) float or None, Pa
        Global-frame traction on ``pairs[:, 0]`` at every point (tension positive
        along the contact normal).
    """

    state: np.ndarray | None
    traction: FloatArray | None
    #: Largest difference between the face means of the re-evaluated tractions
    #: and the result's own contact stresses, relative to the largest of those;
    #: None where the tractions could not be evaluated (no point history).
    mismatch: float | None = None


def _stored_state(result: Result) -> np.ndarray | None:
    """Per-point states as the solve stored them (the typed ``Result.point_state``)."""
    state = result.point_state
    return None if state is None else np.asarray(state, dtype=np.int64)


def point_results(model: Model, result: Result) -> PointResults:
    """The per-point contact state and traction of ``result``.

    States are read as the solve stored them; an elastic solve has every point
    stuck. Tractions are re-evaluated from the block DOFs and the committed
    point history (elastic when there is none) and kept only when their
    face means reproduce ``result.contact_normal_stress`` and
    ``contact_shear_stress`` to 1e-6 (:data:`MATCH_TOL`) of the largest
    traction (``mismatch`` says by how much they differ): a result whose
    point history is not stored (explicit dynamic relaxation of nonlinear
    joints) gets ``traction=None`` rather than a wrong field. A result with
    strains is evaluated with the deformable-block kinematics, and with the
    model's in-situ tractions added when it has them (as its solve did).
    """
    system = model.system
    n_points = len(system.contacts.qp_weights)
    state = _stored_state(result)
    if state is None and model.is_elastic:
        state = np.zeros(n_points, dtype=np.int64)
    if state is not None and state.shape != (n_points,):
        state = None
    history = result.point_history
    if not isinstance(history, History) or len(history.failed) != n_points:
        history = History.initial(n_points)
        if not model.is_elastic:
            return PointResults(state=state, traction=None)
    tau = _point_tractions(model, result, history)
    sn, ss = contact_mean_tractions(system, tau)
    scale = max(
        float(np.abs(result.contact_normal_stress).max(initial=0.0)),
        float(np.abs(result.contact_shear_stress).max(initial=0.0)),
        1e-300,
    )
    mismatch = max(
        float(np.abs(sn - result.contact_normal_stress).max(initial=0.0)),
        float(np.abs(ss - result.contact_shear_stress).max(initial=0.0)),
    )
    mismatch = mismatch / scale if np.isfinite(mismatch) else np.inf
    ok = mismatch <= MATCH_TOL
    return PointResults(state=state, traction=tau if ok else None, mismatch=mismatch)
