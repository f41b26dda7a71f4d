"""Nonlinear joints in assembly terms: block DOFs → point tractions, forces, tangent.

These glue the face-frame constitutive function
(:func:`ffdem.laws.constitutive.evaluate`) to the block kinematics, for the
Newton solve and for dynamic relaxation alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..geometry import BlockSystem
from ..geometry.faces import FloatArray, IntArray
from ..laws.constitutive import (
    History,
    PointLaw,
    Response,
    evaluate,
    face_rotations,
    to_global,
)
from ..laws.pool import ArrayPool
from .kinematics import face_frame_D, local_relative_displacement
from .pattern import stiffness_pattern
from .stiffness import contact_stiffness, contact_stiffness_points


@dataclass(frozen=True)
class JointResponse:
    """Point tractions of a block state and the constitutive response behind them.

    Attributes
    ----------
    tau : (Q, 3) float, Pa
        Global-frame traction at every contact point (acting on ``pairs[:, 0]``),
        as :func:`~ffdem.assembly.kinematics.gather_point_forces` expects.
    local : Response
        Face-frame tractions, tangents, history and point states.
    block_force : (N, nd) float or None
        The blocks' own internal force ``K_b q`` (constant-strain blocks: ``V C e``
        on the strains); None where the blocks store no energy (rigid blocks).
    """

    tau: FloatArray
    local: Response
    block_force: FloatArray | None = None


def joint_response(
    system: BlockSystem,
    law: PointLaw,
    dofs: FloatArray,
    history: History,
    R: FloatArray | None = None,
    pool: ArrayPool | None = None,
) -> JointResponse:
    """Evaluate the joints for block DOFs ``dofs`` (N, 6) from a committed ``history``.

    ``pool``: where the point-sized arrays come from (:mod:`ffdem.laws.pool`).
    """
    R = face_rotations(system) if R is None else R
    delta = local_relative_displacement(system, dofs, R, pool=pool)
    resp = evaluate(law, delta, history, pool=pool)
    del delta  # back to the pool for the tractions
    return JointResponse(tau=to_global(system, resp.traction, R, pool=pool), local=resp)


def tangent_contact_stiffness(
    system: BlockSystem,
    law: PointLaw,
    response: Response,
    R: FloatArray | None = None,
) -> FloatArray:
    """12 × 12 tangent stiffness of every contact, (M, 12, 12).

    Contacts whose points all stick keep the face-constant elastic fast path;
    only contacts with a slipping or open point are integrated point by point.
    """
    c = system.contacts
    R = face_rotations(system) if R is None else R
    kn_face = np.asarray(law.kn[c.qp_offsets[:-1]]) if c.n_contacts else np.zeros(0)
    ks_face = np.asarray(law.ks[c.qp_offsets[:-1]]) if c.n_contacts else np.zeros(0)
    K = contact_stiffness(system, face_frame_D(c.normals, kn_face, ks_face))
    idx, K_idx = _inelastic_contacts(system, response, R)
    if len(idx):
        K[idx] = K_idx
    return K


def _inelastic_contacts(
    system: BlockSystem, response: Response, R: FloatArray
) -> tuple[IntArray, FloatArray]:
    """Contacts with a slipping or open point and their point-integrated 12 × 12 tangents."""
    c = system.contacts
    # The contacts of the points that do not stick (few): no pass over every contact.
    idx = np.unique(c.qp_face[np.flatnonzero(response.state)])
    if not len(idx):
        return idx, np.zeros((0, 12, 12))
    # Only the points of these contacts are read: rotate just those (a Newton
    # tangent has a few inelastic contacts among many).
    n_pts = np.diff(c.qp_offsets)[idx]
    start = np.zeros(len(idx), dtype=np.int64)
    np.cumsum(n_pts[:-1], out=start[1:])
    pts = np.repeat(c.qp_offsets[idx] - start, n_pts) + np.arange(int(n_pts.sum()))
    Rq = R[c.qp_face[pts]]
    # These points' tangents only (Response.tangent_at), in the order of the contacts.
    C = np.swapaxes(Rq, 1, 2) @ response.tangent_at(pts) @ Rq
    return idx, contact_stiffness_points(system, C, idx, compact=True)


def elastic_face_D(system: BlockSystem, law: PointLaw) -> FloatArray:
    """(M, 3, 3) elastic spring matrix of every contact from its first point's kn, ks."""
    c = system.contacts
    kn_face = np.asarray(law.kn[c.qp_offsets[:-1]]) if c.n_contacts else np.zeros(0)
    ks_face = np.asarray(law.ks[c.qp_offsets[:-1]]) if c.n_contacts else np.zeros(0)
    return face_frame_D(c.normals, kn_face, ks_face)


def tangent_update(
    system: BlockSystem,
    law: PointLaw,
    response: Response,
    R: FloatArray | None = None,
    D: FloatArray | None = None,
) -> tuple[IntArray, FloatArray]:
    """Contacts with a slipping or open point and their tangent minus elastic 12 × 12.

    Adding these into the elastic K gives :func:`tangent_stiffness` (to
    rounding) without assembling the sticking contacts again.

    Returns
    -------
    idx : (k,) int
    dK : (k, 12, 12) float
    """
    R = face_rotations(system) if R is None else R
    D = elastic_face_D(system, law) if D is None else D
    idx, K_idx = _inelastic_contacts(system, response, R)
    if len(idx):
        K_idx -= contact_stiffness(system, D[idx], idx)
    return idx, K_idx


def tangent_stiffness(
    system: BlockSystem,
    law: PointLaw,
    response: Response,
    R: FloatArray | None = None,
    *,
    use_numba: bool | None = None,
    D: FloatArray | None = None,
) -> sp.bsr_matrix:
    """Global tangent K (6N × 6N BSR) by the lean path, in the system's fixed pattern.

    Equals ``stiffness_pattern(system).fill(tangent_contact_stiffness(...))``
    without the (M, 12, 12) array: sticking contacts go through
    :meth:`~ffdem.assembly.pattern.StiffnessPattern.assemble_elastic`, and only
    contacts with a slipping or open point are integrated point by point and
    passed as its ``override``. It may be nonsymmetric (dilation ψ ≠ φ).
    ``D`` (M, 3, 3), Pa/m: the elastic face-frame spring matrices
    (:func:`elastic_face_D`), when the caller keeps them across tangents.
    """
    R = face_rotations(system) if R is None else R
    D = elastic_face_D(system, law) if D is None else D
    override = _inelastic_contacts(system, response, R)
    return stiffness_pattern(system).assemble_elastic(
        system, D, override if len(override[0]) else None, use_numba=use_numba
    )
