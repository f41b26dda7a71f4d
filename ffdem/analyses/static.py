"""Quasi-static solve of a block model: ``K u = F`` with constraints condensed.

An elastic model needs one linear solve (no Newton): assemble K in the
system's fixed pattern, condense the constrained DOFs (fixed, prescribed, or
the pinned block of a floating model), factorise or build the AMG hierarchy,
solve, and recover block stresses and contact tractions from the same
kinematics. ``method="auto"`` estimates the direct factor's cost and picks
direct or AMG (:mod:`ffdem.solvers.choice`).
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from ..assembly import elastic_tractions, face_frame_D, stiffness_pattern
from ..assembly.pattern import BlockReducedPattern
from ..errors import InputError, SolverError
from ..model import Model
from ..solvers import choice as choice_module
from ..solvers.amg import AMGSolver
from ..solvers.base import LinearSolver
from ..solvers.choice import Choice, choose_method
from ..solvers.direct import BACKENDS, ORDERINGS, direct_solver
from .common import Setup, check_common_args, finish, prepare
from .newton import DEFAULTS as NEWTON_DEFAULTS
from .newton import newton_options, solve_nonlinear
from .result import Result
from .supports import rigid_modes

log = logging.getLogger(__name__)

METHODS = ("auto", "direct", "amg", "explicit", "petsc")


LINEAR_OPTIONS = {"solver", "backend", "ordering", "equilibrium_tol", "amg", "maxiter"}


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
        ``"auto"`` estimates the cost of a direct factor and uses it where it
        is cheap and fits in memory, AMG otherwise; the choice and its reason
        are in ``result.info["auto"]``. ``"petsc"`` distributes the solve over
        MPI ranks (docs/petsc.md); its options are ``petsc_solver``,
        ``petsc_options``, ``partitioner``, ``max_it`` and ``equilibrium_tol``.
    steps : int
        Load increments of a nonlinear solve (an elastic model needs one).
    tol : float
        Relative residual ``‖F − K u‖ / ‖F‖`` accepted from the linear solve
        (AMG iterates to it; a direct solve is checked against it).
    **options
        ``solver``: a :class:`~ffdem.solvers.base.LinearSolver` to use (its
        symbolic analysis or AMG aggregates are reused across solves);
        ``backend``: ``"auto"``, ``"cholmod"`` or ``"superlu"``; ``ordering``:
        CHOLMOD ordering; ``amg``: dict of :class:`~ffdem.solvers.amg.AMGSolver`
        options; ``maxiter``: AMG-CG iteration cap; ``equilibrium_tol``:
        relative imbalance accepted on a floating model (default 1e-6).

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
    if model.has_deformable or model.has_initial_stress:  # 12-DOF path (docs/models.md)
        return _solve_deformable(model, method, steps, tol, options)
    if method == "explicit":
        from .explicit import solve_explicit  # dynamic relaxation; options of its own

        return solve_explicit(model, steps=steps, tol=tol, **options)
    if method == "petsc":  # MPI back end; imports PETSc only when asked for
        from .petsc_solve import solve_petsc

        return solve_petsc(model, tol, options, time.perf_counter(), steps)
    unknown = set(options) - LINEAR_OPTIONS - set(NEWTON_DEFAULTS)
    if unknown:
        raise InputError(f"unknown solve options {sorted(unknown)}")
    if options.get("backend", "auto") not in BACKENDS:
        raise InputError(f"unknown backend {options['backend']!r}; use one of {BACKENDS}")
    if options.get("ordering", "nesdis") not in ORDERINGS:
        raise InputError(f"unknown ordering {options['ordering']!r}; use one of {ORDERINGS}")

    t0 = time.perf_counter()
    if not model.is_elastic:
        newton_options(options)  # validate before any work
    setup = prepare(model, options.get("equilibrium_tol", 1e-6))
    if not model.is_elastic:
        return solve_nonlinear(setup, method, steps, tol, options, t0)
    extra = set(options) & set(NEWTON_DEFAULTS) - {"tangent"}
    if extra:
        log.debug("Newton options %s ignored: the model is elastic", sorted(extra))
    return _solve_linear(setup, method, tol, options, t0)


def _solve_deformable(
    model: Model, method: str, steps: int, tol: float, options: dict[str, Any]
) -> Result:
    from .deformable import check_supported, solve_deformable

    check_supported(model, method)
    unknown = set(options) - LINEAR_OPTIONS
    if unknown:
        raise InputError(f"unknown solve options {sorted(unknown)} for a deformable model")
    t0 = time.perf_counter()
    setup = prepare(model, options.get("equilibrium_tol", 1e-6))
    return solve_deformable(setup, method, tol, options, t0)


def _auto_choice(reduced: BlockReducedPattern) -> Choice:
    k = len(reduced.blocks)
    graph = reduced.graph() if k <= choice_module.MAX_ESTIMATE_BLOCKS else None
    choice = choose_method(graph, k)
    log.info("method='auto' chose %s: %s", choice.method, choice.reason)
    return choice


def _linear_solver(model: Model, method: str, tol: float, options: dict[str, Any]) -> LinearSolver:
    solver = options.get("solver")
    if solver is not None:
        if not isinstance(solver, LinearSolver):
            raise InputError(f"solver must be a LinearSolver, got {type(solver).__name__}")
        return solver
    if method == "amg":
        amg_opts = dict(options.get("amg", {}))
        key = f"amg:{tol}:{sorted(amg_opts.items())!r}:{options.get('maxiter')}"
        if key not in model._cache:
            maxiter = int(options.get("maxiter", 500))
            model._cache[key] = AMGSolver(tol=tol, maxiter=maxiter, **amg_opts)
        return model._cache[key]
    key = f"direct:{options.get('backend', 'auto')}:{options.get('ordering', 'nesdis')}"
    if key not in model._cache:
        backend_opts = {"ordering": options["ordering"]} if "ordering" in options else {}
        model._cache[key] = direct_solver(options.get("backend", "auto"), **backend_opts)
    return model._cache[key]


def block_near_nullspace(setup: Setup, reduced: BlockReducedPattern) -> np.ndarray:
    """Rigid-body modes (6k, 6) of the active blocks, zero on their constrained DOFs."""
    B = rigid_modes(setup.model.system, reduced.blocks)
    B[~reduced.keep.ravel()] = 0.0
    return B


def _solve_linear(
    setup: Setup, method: str, tol: float, options: dict[str, Any], t0: float
) -> Result:
    """One linear solve of the condensed elastic system, direct or AMG."""
    model = setup.model
    system = model.system
    timings: dict[str, float] = {}
    pattern = stiffness_pattern(system)
    blocks_red = pattern.reduced_blocks(setup.free_mask)
    info: dict[str, Any] = {}
    if method == "auto":
        t = time.perf_counter()
        if isinstance(options.get("solver"), AMGSolver):
            choice = Choice("amg", "an AMGSolver was passed")
        elif isinstance(options.get("solver"), LinearSolver):
            choice = Choice("direct", "a direct LinearSolver was passed")
        else:
            choice = _auto_choice(blocks_red)
        method = choice.method
        info["auto"] = {"method": choice.method, "reason": choice.reason}
        if choice.estimate is not None:
            info["auto"].update(
                nnz_L=choice.estimate.nnz_L,
                flops=choice.estimate.flops,
                memory=choice.estimate.memory,
            )
        timings["choose"] = time.perf_counter() - t
    iterative = method == "amg"
    reduced = None if iterative else pattern.reduced(setup.free_mask)
    timings["build"] = time.perf_counter() - t0

    t = time.perf_counter()
    kn, ks = model.spring_stiffness()
    D = face_frame_D(system.contacts.normals, kn, ks)
    K_bsr = pattern.assemble_elastic(system, D)
    if iterative:
        rows = blocks_red.dofs
        K_ff = blocks_red.matrix(K_bsr)
        keep = blocks_red.keep.ravel()
        K_full = K_bsr
    else:
        assert reduced is not None
        rows = reduced.free
        K_full = pattern.to_csr(K_bsr)
        K_ff = reduced.matrix(K_full)
    timings["assemble"] = time.perf_counter() - t

    q = setup.prescribed.ravel().copy()
    rhs = setup.loads.ravel()[rows] - (K_full @ q)[rows]
    if iterative:
        rhs[~keep] = 0.0

    solver = _linear_solver(model, method, tol, options)
    t = time.perf_counter()
    B = block_near_nullspace(setup, blocks_red) if iterative else None
    solver.factorize(K_ff, near_nullspace=B)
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
    if iterative:
        x = np.where(keep, x, q[rows])
    q[rows] = x
    dofs = q.reshape(-1, 6)
    tau = elastic_tractions(system, dofs, D)

    info.update(solver.info)
    info.update(method=method, backend=solver.name, residual=rel_res)
    iterations = int(solver.info.get("iterations", 1))
    log.info(
        "solved %d free DOFs with %s: assemble %.3fs, factor/setup %.3fs, solve %.3fs%s",
        int(setup.free_mask.sum()),
        solver.name,
        timings["assemble"],
        timings["factor"],
        timings["solve"],
        f", {iterations} iterations" if iterative else "",
    )
    step: dict[str, Any] = {
        "step": 1,
        "load_factor": 1.0,
        "iterations": iterations,
        "residual": rel_res,
    }
    if iterative:
        step["residuals"] = list(solver.info.get("residuals", []))
    return finish(
        setup,
        dofs,
        tau,
        iterations=iterations,
        history=[step],
        timings=timings,
        info=info,
        t_start=t0,
    )
