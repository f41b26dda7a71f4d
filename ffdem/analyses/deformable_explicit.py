"""Dynamic relaxation of an elastic model with deformable blocks (``method="explicit"``).

The 12 DOFs of every block get density-scaled diagonal masses, as the rigid
path's ``density_scaling=True`` does (docs/theory.md §11): for each DOF
``m_i = (1 + α) Σ_j |K_ij| / (4 s²)``, Gershgorin's bound then makes the unit
time step stable for every DOF, strains included. The masses are fictitious;
the static answer does not depend on them. The leapfrog loop with Cundall's
local damping is :func:`ffdem.solvers.explicit.relax`, run on the state
viewed as (2N, 6) rows (translation and rotation, then strain, of each block)
with diagonal masses, which is exactly the per-DOF update it performs.

The run stops when the relative residual ``‖F − K q‖ / ‖F‖`` on the free DOFs
(the measure ``tol`` has for the linear solves) is at most ``tol``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..assembly import deformable as dfm
from ..assembly import face_frame_D
from ..errors import ConvergenceError, InputError, SolverError
from ..keywords import check_known
from ..model import Model
from ..solvers.explicit import Diverged, RelaxState, relax
from .common import finish, prepare
from .deformable import NDOF, _constrained, _load_vector, block_elasticity, with_strain
from .result import Result

#: Options of the deformable explicit solve and their defaults.
DEFAULTS: dict[str, Any] = {
    "damping": 0.8,
    "safety": 0.9,
    "maxiter": 100_000,
    "check_every": 10,
    "equilibrium_tol": 1e-6,
}


def _options(options: dict[str, Any]) -> dict[str, Any]:
    opts = dict(options)
    if "max_steps" in opts:
        opts["maxiter"] = opts.pop("max_steps")
    check_known(opts, set(DEFAULTS), "explicit options for a deformable model")
    out = {**DEFAULTS, **opts}
    if not (0.0 <= float(out["damping"]) < 1.0):
        raise InputError(f"damping must lie in [0, 1), got {out['damping']!r}")
    if not (0.0 < float(out["safety"]) <= 1.0):
        raise InputError(f"safety must lie in (0, 1], got {out['safety']!r}")
    for k in ("maxiter", "check_every"):
        if isinstance(out[k], bool) or not isinstance(out[k], (int, np.integer)) or out[k] < 1:
            raise InputError(f"{k} must be a positive integer, got {out[k]!r}")
    return out


def solve_deformable_explicit(model: Model, tol: float, options: dict[str, Any]) -> Result:
    """Static equilibrium of an elastic deformable model by dynamic relaxation.

    Raises
    ------
    InputError
        Unknown or invalid options, nonlinear joint laws.
    ConvergenceError
        ``maxiter`` steps without reaching ``tol``; ``.result`` holds the last state
        (``converged=False``).
    SolverError
        The run diverged.
    """
    if not model.is_elastic:
        raise InputError("nonlinear joint laws are not supported on deformable models yet")
    opts = _options(options)
    t0 = time.perf_counter()
    setup = prepare(model, float(opts["equilibrium_tol"]))
    system = model.system
    n = system.n_blocks
    kn, ks = model.spring_stiffness()
    D = face_frame_D(system.contacts.normals, kn, ks)
    K = dfm.assemble(system, D, block_elasticity(model)).tocsr()
    cons = _constrained(setup)
    q, F = _load_vector(setup, cons)
    alpha, s = float(opts["damping"]), float(opts["safety"])
    R = np.asarray(abs(K).sum(axis=1)).ravel()
    mass = (1.0 + alpha) * np.where(R > 0, R, 1.0) / (4.0 * s**2)
    inv = np.where(cons.ravel(), 0.0, 1.0 / mass).reshape(2 * n, 6)
    inv_r = np.zeros((2 * n, 3, 3))
    inv_r[:, [0, 1, 2], [0, 1, 2]] = inv[:, 3:]
    free = ~cons.ravel()
    scale = max(float(np.linalg.norm(F[free])), 1e-300)
    state = RelaxState(dofs=q.reshape(2 * n, 6).copy(), velocity=np.zeros((2 * n, 6)))

    def unbalanced(dofs: np.ndarray, step: int) -> np.ndarray:
        return (F - K @ dofs.ravel()).reshape(2 * n, 6)

    rel = np.inf
    while state.step < int(opts["maxiter"]):
        try:
            last = relax(
                state, unbalanced, inv[:, :3], inv_r, cons.reshape(2 * n, 6), 1.0, alpha,
                int(opts["check_every"]),
            )  # fmt: skip
        except Diverged as exc:
            raise SolverError(f"dynamic relaxation diverged after {state.step} steps") from exc
        rel = float(np.linalg.norm(last.ravel()[free])) / scale
        if rel <= tol:
            break
    dofs = state.dofs.reshape(n, NDOF)
    tau = dfm.elastic_tractions(system, dofs, D)
    if model.initial_stress is not None:
        tau = tau + model.initial_stress.tractions
    done = rel <= tol
    step = {"step": 1, "load_factor": 1.0, "iterations": state.step, "residual": rel}
    res = finish(
        setup, dofs[:, :6], tau, converged=done, iterations=state.step, history=[step],
        info={"method": "explicit", "residual": rel, "n_dofs": NDOF * n}, t_start=t0,
    )  # fmt: skip
    res = with_strain(model, res, dofs[:, 6:])
    if not done:
        raise ConvergenceError(
            f"dynamic relaxation reached maxiter = {opts['maxiter']} steps with relative "
            f"residual {rel:.2e} > tol {tol:g}",
            result=res,
        )
    return res
