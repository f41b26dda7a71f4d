"""Quasi-static solve of a block model: ``K u = F`` with constraints condensed.

An elastic model needs one linear solve (no Newton): assemble K in the
system's fixed pattern, condense the constrained DOFs (fixed, prescribed, or
the pinned block of a floating model), factorise, solve, and recover block
stresses and contact tractions from the same kinematics.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from ..assembly import contact_stiffness, elastic_tractions, face_frame_D, stiffness_pattern
from ..errors import InputError, SolverError
from ..model import Model
from ..solvers.base import LinearSolver
from ..solvers.direct import BACKENDS, ORDERINGS, direct_solver
from .common import Setup, check_common_args, finish, prepare
from .result import Result

log = logging.getLogger(__name__)

METHODS = ("auto", "direct", "amg", "explicit", "petsc")


def solve(
    model: Model,
    method: str = "auto",
    steps: int = 1,
    tol: float = 1e-8,
    **options: Any,
) -> Result:
    """Solve a model for its static equilibrium.

    Parameters
    ----------
    model : Model
    method : {"auto", "direct", "amg", "explicit", "petsc"}
        ``"auto"`` picks the direct solver (CHOLMOD when installed).
        ``"petsc"`` distributes the solve over MPI ranks (docs/petsc.md); its
        options are ``petsc_solver``, ``petsc_options``, ``partitioner``,
        ``max_it`` and ``equilibrium_tol``.
    steps : int
        Load increments of a nonlinear solve (an elastic model needs one).
    tol : float
        Relative residual accepted from the linear solve.
    **options
        ``solver``: a :class:`~ffdem.solvers.base.LinearSolver` to use (its
        symbolic analysis is reused across solves); ``backend``: ``"auto"``,
        ``"cholmod"`` or ``"superlu"``; ``ordering``: CHOLMOD ordering;
        ``equilibrium_tol``: relative imbalance accepted on a floating model
        (default 1e-6).

    Returns
    -------
    Result

    Raises
    ------
    InputError
        Bad arguments, or unbalanced loads on a floating model.
    MechanismError
        Unsupported blocks or a mechanism.
    SolverError
        A solve whose residual exceeds ``tol``.
    """
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; use one of {METHODS}")
    check_common_args(steps, tol)
    if method == "petsc":  # MPI back end; imports PETSc only when asked for
        from .petsc_solve import solve_petsc

        return solve_petsc(model, tol, options, time.perf_counter())
    unknown = set(options) - {"solver", "backend", "ordering", "equilibrium_tol"}
    if unknown:
        raise InputError(f"unknown solve options {sorted(unknown)}")
    if options.get("backend", "auto") not in BACKENDS:
        raise InputError(f"unknown backend {options['backend']!r}; use one of {BACKENDS}")
    if options.get("ordering", "nesdis") not in ORDERINGS:
        raise InputError(f"unknown ordering {options['ordering']!r}; use one of {ORDERINGS}")
    if not model.is_elastic:
        raise NotImplementedError(
            "nonlinear joint laws (MohrCoulomb, NoTension) need the incremental Newton "
            "solve, which is not implemented yet; use Elastic laws"
        )
    if method in ("amg", "explicit"):
        raise NotImplementedError(f"method={method!r} is not implemented yet; use 'direct'")

    t0 = time.perf_counter()
    setup = prepare(model, options.get("equilibrium_tol", 1e-6))
    return _solve_linear_direct(setup, tol, options, t0)


def _solve_linear_direct(setup: Setup, tol: float, options: dict[str, Any], t0: float) -> Result:
    """One direct solve of the condensed elastic system."""
    model = setup.model
    system = model.system
    timings: dict[str, float] = {}
    pattern = stiffness_pattern(system)
    reduced = pattern.reduced(setup.free_mask)
    timings["build"] = time.perf_counter() - t0

    t = time.perf_counter()
    kn, ks = model.spring_stiffness()
    D = face_frame_D(system.contacts.normals, kn, ks)
    K = pattern.to_csr(pattern.fill(contact_stiffness(system, D)))
    K_ff = reduced.matrix(K)
    timings["assemble"] = time.perf_counter() - t

    q = setup.prescribed.ravel().copy()
    rhs = setup.loads.ravel()[reduced.free] - (K @ q)[reduced.free]

    solver = options.get("solver")
    if solver is None:
        key = f"direct:{options.get('backend', 'auto')}:{options.get('ordering', 'nesdis')}"
        solver = model._cache.get(key)
        if solver is None:
            backend_opts = {"ordering": options["ordering"]} if "ordering" in options else {}
            solver = direct_solver(options.get("backend", "auto"), **backend_opts)
            model._cache[key] = solver
    if not isinstance(solver, LinearSolver):
        raise InputError(f"solver must be a LinearSolver, got {type(solver).__name__}")
    t = time.perf_counter()
    solver.factorize(K_ff)
    timings["factor"] = time.perf_counter() - t
    t = time.perf_counter()
    x = solver.solve(rhs)
    timings["solve"] = time.perf_counter() - t

    res = K_ff @ x - rhs
    scale = max(float(np.linalg.norm(rhs)), 1e-300)
    rel_res = float(np.linalg.norm(res)) / scale
    if not np.all(np.isfinite(x)):
        raise SolverError(f"the linear solve ({solver.name}) returned non-finite values")
    if rel_res > tol and np.linalg.norm(rhs) > 0:
        raise SolverError(
            f"linear solve residual {rel_res:.2e} exceeds tol {tol:g} ({solver.name}); "
            "the stiffness is ill-conditioned"
        )
    q[reduced.free] = x
    dofs = q.reshape(-1, 6)
    tau = elastic_tractions(system, dofs, D)

    info = dict(solver.info)
    info.update(method="direct", backend=solver.name, residual=rel_res)
    log.info(
        "solved %d free DOFs with %s: assemble %.3fs, factor %.3fs, solve %.3fs",
        len(reduced.free),
        solver.name,
        timings["assemble"],
        timings["factor"],
        timings["solve"],
    )
    return finish(
        setup,
        dofs,
        tau,
        history=[{"step": 1, "load_factor": 1.0, "iterations": 1, "residual": rel_res}],
        timings=timings,
        info=info,
        t_start=t0,
    )
