"""Incremental Newton solve of deformable-block models with nonlinear joints.

The joints are evaluated at the contact points by the same constitutive
function as the rigid path (:func:`ffdem.laws.constitutive.evaluate`, from
the committed history of the last converged step); the relative displacement
comes from the 12-DOF kinematics (:mod:`ffdem.assembly.deformable`), and the
tangent ``Σ_p w Bᵀ C_t B`` (24 × 24 per contact, from the point tangents
``C_t``) plus ``V C`` on the strains is solved directly (SuperLU: the tangent
may be nonsymmetric with dilation). Loads rise as ``λ_k = k / steps``; a step
whose Newton iteration does not converge in ``maxiter`` is halved down to
``min_step``, after which :class:`~ffdem.ConvergenceError` carries the last
converged state (``load_factor < 1``). An in-situ stress with nonlinear joints
is refused (its tractions would have to enter the yield check).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import scipy.sparse.linalg as spla

from ..assembly import deformable as dfm
from ..errors import ConvergenceError, SolverError
from ..laws.constitutive import (
    History,
    evaluate,
    face_rotations,
    tangent_to_global,
    to_global,
    to_local,
)
from .common import Setup, finish, point_law
from .deformable import NDOF, _constrained, _load_vector, block_elasticity, with_strain
from .options import NewtonOptions
from .result import Result


def _state(setup: Setup, q: np.ndarray, hist: History, R: np.ndarray) -> tuple[Any, np.ndarray]:
    """Joint response and point tractions (Q, 3) of block DOFs q (12N,)."""
    system = setup.model.system
    d = to_local(system, dfm.relative_displacement(system, q.reshape(-1, NDOF)), R)
    resp = evaluate(point_law(setup.model), d, hist)
    return resp, to_global(system, resp.traction, R)


def solve_deformable_newton(
    setup: Setup, steps: int, tol: float, opts: NewtonOptions, t0: float
) -> Result:
    """Nonlinear static solve of a deformable model (see the module notes)."""
    model = setup.model
    system = model.system
    n = system.n_blocks
    R = face_rotations(system)
    C = block_elasticity(model)
    Cv = system.volumes[:, None, None] * C
    cons = _constrained(setup)
    free = np.flatnonzero(~cons.ravel())
    q0, F = _load_vector(setup, cons)
    fixed = np.ones(len(q0), dtype=bool)
    fixed[free] = False
    hist = History.initial(len(system.contacts.qp_face))
    q = np.zeros(NDOF * n)
    lam, dlam = 0.0, 1.0 / steps
    history: list[dict[str, Any]] = []
    total_it = 0
    last: Result | None = None

    def internal(qv: np.ndarray, h: History) -> tuple[Any, np.ndarray, np.ndarray]:
        resp, tau = _state(setup, qv, h, R)
        f = dfm.gather_point_forces(system, tau).ravel()
        e = qv.reshape(n, NDOF)[:, 6:]
        f.reshape(n, NDOF)[:, 6:] += np.einsum("nij,nj->ni", Cv, e)
        return resp, tau, f

    def result(qv: np.ndarray, tau: np.ndarray, state: np.ndarray, lf: float, ok: bool) -> Result:
        dofs = qv.reshape(n, NDOF)
        res = finish(
            setup, dofs[:, :6], tau, load_factor=lf, point_state=state, point_history=hist,
            converged=ok, iterations=total_it, history=list(history),
            info={"method": "newton-direct"}, t_start=t0,
        )  # fmt: skip
        return with_strain(model, res, dofs[:, 6:])

    while lam < 1.0 - 1e-12:
        target = min(1.0, lam + dlam)
        qk = q.copy()
        qk[fixed] = target * q0[fixed]  # prescribed values follow λ
        F_t = target * F
        scale = max(float(np.linalg.norm(F_t[free])), 1e-300)
        ok = False
        iters = 0
        for _ in range(opts.maxiter):
            resp, tau, f = internal(qk, hist)
            r = (F_t - f)[free]
            rel = float(np.linalg.norm(r)) / scale
            if rel <= tol:
                ok = True
                break
            if not np.isfinite(rel) or rel > 1e12:  # diverging: cut the step
                break
            Ct = tangent_to_global(system, resp.tangent, R)
            K = dfm.assemble(system, Ct, C, per_point=True).tocsr()
            with warnings.catch_warnings():
                # A singular tangent (a mechanism at collapse) gives NaNs: a failed step.
                warnings.simplefilter("ignore", spla.MatrixRankWarning)
                try:
                    dq = spla.spsolve(K[free][:, free].tocsc(), r)
                except RuntimeError as exc:
                    raise SolverError(f"tangent solve failed at λ = {target:.4g}", last) from exc
            if not np.all(np.isfinite(dq)):
                break
            qk[free] += dq
            total_it += 1
            iters += 1
        if ok:
            q, lam = qk, target
            hist = resp.history
            history.append({"step": len(history) + 1, "load_factor": lam, "iterations": iters,
                            "residual": rel})  # fmt: skip
            last = result(q, tau, resp.state, lam, lam >= 1.0 - 1e-12)
            continue
        dlam /= 2.0
        if dlam < opts.min_step:
            raise ConvergenceError(
                f"Newton did not converge beyond λ = {lam:.4g} (step below min_step "
                f"{opts.min_step:g}); .result holds the last converged state",
                result=last,
            )
    assert last is not None
    return last
