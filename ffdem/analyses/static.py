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
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..assembly import elastic_tractions, stiffness_pattern
from ..assembly.constraints import condensed_rhs, expand
from ..assembly.nullspace import near_nullspace
from ..assembly.pattern import BlockReducedPattern
from ..errors import InputError
from ..geometry.faces import FloatArray, IntArray
from ..model import Model
from ..parallel import DistributedBlockSystem
from ..solvers.amg import AMGSolver
from ..solvers.amg_setup import DisposableModes
from ..solvers.registry import SolverSpec, methods, parse_method
from .common import Setup, check_common_args, elastic_springs, finish, prepare
from .linear_checks import checked_solve
from .newton import solve_nonlinear
from .options import parse_analysis_options
from .petsc_distributed import check_distributed, solve_distributed
from .result import Result

log = logging.getLogger(__name__)

#: Valid ``method`` names (the registry's, :mod:`ffdem.solvers.registry`).
METHODS = methods()


def solve(
    model: Model,
    method: Any = "auto",
    steps: int = 1,
    tol: float = 1e-8,
    **options: Any,
) -> Result:
    """Solve a model for its static equilibrium.

    Parameters
    ----------
    model : Model
    method : {"auto", "direct", "amg", "explicit", "petsc"}, (name, options) or LinearSolver
        ``"auto"`` estimates the cost of a direct factor and uses it where it
        is cheap and fits in memory, AMG otherwise (for elastic and nonlinear
        models alike); the choice and its reason are in ``result.info["auto"]``.
        ``"petsc"`` distributes the solve over MPI ranks (docs/petsc.md); its
        options are ``petsc_solver``, ``petsc_options``, ``partitioner`` and
        ``maxiter`` (alias ``max_it``). A ``(name, options)`` pair gives the
        solver's options as a dict or its options dataclass
        (:mod:`ffdem.solvers.registry`); a
        :class:`~ffdem.solvers.base.LinearSolver` instance is used as it is.
    steps : int
        Load increments of a nonlinear solve (an elastic model needs one).
    tol : float
        Relative residual ``‖F − K u‖ / ‖F‖`` accepted from the linear solve
        (AMG iterates to it; a direct solve is checked against it).
    **options
        Every option, by method (docs/solving.md, "Every option, by method"):

        - any method but explicit: ``solver`` (a
          :class:`~ffdem.solvers.base.LinearSolver` to use; its symbolic
          analysis or AMG aggregates are reused), ``equilibrium_tol`` (relative
          imbalance accepted on a floating model, default 1e-6).
        - ``"direct"``: ``backend`` (``"auto"``, ``"cholmod"``, ``"superlu"``),
          ``ordering`` (CHOLMOD ordering).
        - ``"amg"``: ``amg`` (dict of :class:`~ffdem.solvers.amg.AMGSolver`
          options), ``maxiter`` (AMG-CG iteration cap).
        - ``"petsc"``: ``petsc_solver`` (default ``"gamg"``), ``petsc_options``,
          ``partitioner`` (``"auto"``), ``maxiter`` (alias ``max_it``, 1000).
        - nonlinear models (Newton, any implicit method;
          :class:`~ffdem.analyses.options.NewtonOptions`): ``tangent``
          (``"auto"``, ``"full"``, ``"modified"``), ``maxiter`` per step (alias
          ``max_iterations``, 30), ``energy_tol`` (default ``tol``),
          ``line_search`` (True), ``min_step`` (1e-4), ``max_step``
          (4 / ``steps``), ``krylov_tol`` (1e-10), ``krylov_maxiter`` (200),
          ``krylov_restart`` (50), ``checkpoint`` and ``resume`` (``.npz``
          paths), ``callback(step, dofs, tau)``, ``initial`` (a Result: staged
          loading), ``progress`` (False: a tqdm bar; every converged step is
          logged at INFO anyway), ``keep_steps`` (False: keep every converged
          step's Result in ``result.steps``), ``non_associative``
          (``"frozen"``: joints with ψ ≠ φ solved as a sequence of associative
          problems with frozen normal bounds; ``"residual"``: Newton on the
          true law, never certified; docs/nonlinear.md), ``predictor``
          (``"auto"``: each load step starts from the secant extrapolation of
          the last two converged states, except with ``tangent="full"``;
          ``"secant"``; ``"none"``).
        - ``"explicit"`` (:func:`~ffdem.analyses.explicit.solve_explicit`):
          ``density`` (2500 kg/m³), ``density_scaling`` (False), ``damping``
          (0.8), ``safety`` (0.9), ``maxiter`` (alias ``max_steps``, 100000),
          ``check_every`` (10), ``ratio`` (``"local"``, ``"mean"``),
          ``ramp_steps``, ``internal`` (``"matrix"``, ``"points"``),
          ``progress`` (default: when stderr is a terminal),
          ``callback(dict)``, ``equilibrium_tol``.

        Unknown keywords raise :class:`~ffdem.errors.InputError` naming the
        closest valid one.

    Returns
    -------
    Result
        ``result.info["backend"]`` names the linear solver that ran.

    Raises
    ------
    InputError
        Bad arguments or option values, or unbalanced loads on a floating model.
    MechanismError
        Unsupported blocks, or a mechanism (blocks without stiffness).
    ConvergenceError
        A nonlinear or explicit solve stopped before λ = 1: ``.result`` holds
        the last converged state, ``.bracket`` the λ interval of the failure,
        and ``.collapse`` says whether it is a certified collapse (True) or a
        solver failure (False); docs/nonlinear.md.
    SolverError
        A solve whose residual exceeds ``tol``, or a diverged explicit solve
        (the base class of the two above).
    """
    spec, rest = parse_method(method, options)
    check_common_args(steps, tol)
    piece = isinstance(model.system, DistributedBlockSystem) and (
        model.system.size > 1 or spec.distributed
    )
    if (model.has_deformable or model.has_initial_stress) and not piece:  # 12-DOF path
        return _solve_deformable(model, spec, rest, steps, tol)  # (docs/models.md)
    # A rank's piece of a distributed model goes to the distributed path as the rigid
    # one does, deformable blocks included (method="petsc" only; petsc_distributed.py).
    if spec.relaxation:
        check_distributed(model, spec)  # refuses one rank's piece of a distributed model
        from .explicit import solve_explicit  # dynamic relaxation; options of its own

        return solve_explicit(model, steps=steps, tol=tol, **rest)
    opts = parse_analysis_options(rest, spec.keywords)  # validated before any work
    t0 = time.perf_counter()
    if check_distributed(model, spec):  # a rank's piece of a distributed model
        return solve_distributed(model, spec, tol, opts.equilibrium_tol, t0)
    setup = prepare(model, opts.equilibrium_tol)
    if not model.is_elastic:
        return solve_nonlinear(setup, spec, steps, tol, opts.newton, t0)
    extra = set(opts.newton_given) - {"tangent"}
    if extra:
        log.debug("Newton options %s ignored: the model is elastic", sorted(extra))
    if spec.distributed:  # MPI back end; imports PETSc only when asked for
        from .petsc_solve import solve_petsc

        return solve_petsc(setup, spec, tol, t0)
    return _solve_linear(setup, spec, tol, t0)


def _solve_deformable(
    model: Model, spec: SolverSpec, rest: dict[str, Any], steps: int, tol: float
) -> Result:
    from .deformable import check_supported, solve_deformable

    check_supported(model, spec)
    if spec.relaxation:  # dynamic relaxation with density-scaled strain masses
        from .deformable_explicit import solve_deformable_explicit

        return solve_deformable_explicit(model, tol, rest)
    opts = parse_analysis_options(rest, spec.keywords)
    t0 = time.perf_counter()
    setup = prepare(model, opts.equilibrium_tol)
    if not model.is_elastic:  # nonlinear joints: the one Newton driver, on the model's layout
        if spec.distributed:
            raise InputError(
                "Newton with method='petsc' on a model with deformable blocks is not supported "
                "yet; use method='direct', 'amg' or 'auto'"
            )
        return solve_nonlinear(setup, spec, steps, tol, opts.newton, t0)
    if opts.newton.initial is not None:
        raise InputError(
            "initial= (staged loading) applies to nonlinear solves; an elastic model's answer "
            "does not depend on the path: solve the final loads, or use set_initial_stress"
        )
    return solve_deformable(setup, spec, tol, t0)


def block_near_nullspace(setup: Setup, reduced: BlockReducedPattern) -> np.ndarray:
    """Rigid-body modes (6k, 6) of the active blocks, zero on their constrained DOFs."""
    return near_nullspace(setup.model.system, reduced.blocks, reduced.keep)


@dataclass(frozen=True)
class _LinearSystem:
    """The condensed elastic system of one solve (see :func:`_assemble`)."""

    K_ff: Any  # the matrix the solver gets: scalar CSR, or block-reduced BSR
    rhs: FloatArray  # F_f − K_fc u_c on the rows (0 on identity rows)
    rows: IntArray  # global DOF numbers of the rows of K_ff
    keep: np.ndarray | None  # (len(rows),) False on identity rows (block-reduced only)


def _assemble(setup: Setup, block_rows: bool) -> _LinearSystem:
    """K in the system's fixed pattern, condensed (direct) or block-reduced (AMG).

    Only one matrix of the size of K outlives this: the full K serves the
    right-hand side ``F − K_fc u_c`` and is then dropped (block rows: its
    storage becomes K_ff's, :meth:`BlockReducedPattern.matrix` with
    ``overwrite``), so the solver's set-up starts with K held once. The
    spring matrices D (M × 3 × 3) are dropped too: the tractions form them
    again after the solve (at 10⁶ blocks they are 0.2 GiB of the set-up's
    peak, and cost a fraction of a second to form).
    """
    system = setup.model.system
    pattern = stiffness_pattern(system)
    K_bsr = pattern.assemble_elastic(system, elastic_springs(setup.model))
    q = setup.prescribed.ravel()
    if block_rows:
        red = pattern.reduced_blocks(setup.free_mask)
        rows, keep = red.dofs, red.keep.ravel()
        rhs = condensed_rhs(K_bsr, setup.loads.ravel(), q, rows)
        rhs[~keep] = 0.0  # identity rows: their value is put back from q after the solve
        return _LinearSystem(red.matrix(K_bsr, overwrite=True), rhs, rows, keep)
    reduced = pattern.reduced(setup.free_mask)
    K_full = pattern.to_csr(K_bsr)
    del K_bsr
    rhs = condensed_rhs(K_full, setup.loads.ravel(), q, reduced.free)
    return _LinearSystem(reduced.matrix(K_full), rhs, reduced.free, None)


def _solve_linear(setup: Setup, spec: SolverSpec, tol: float, t0: float) -> Result:
    """One linear solve of the condensed elastic system, direct or AMG."""
    model = setup.model
    timings: dict[str, float] = {}
    blocks_red = stiffness_pattern(model.system).reduced_blocks(setup.free_mask)
    t = time.perf_counter()
    chosen = spec.choose(blocks_red)
    info: dict[str, Any] = {}
    if chosen.choice is not None:
        info["auto"] = chosen.describe()
        timings["choose"] = time.perf_counter() - t
    if not chosen.block_rows:
        stiffness_pattern(model.system).reduced(setup.free_mask)  # built here: "build" time
    timings["build"] = time.perf_counter() - t0

    t = time.perf_counter()
    ls = _assemble(setup, chosen.block_rows)
    timings["assemble"] = time.perf_counter() - t
    q = setup.prescribed.ravel()
    rhs = ls.rhs

    solver = chosen.make(tol, model.system, cache=model.solver_cache)
    B: Any = block_near_nullspace(setup, blocks_red) if chosen.block_rows else None
    if isinstance(solver, AMGSolver) and chosen.instance is None:
        B = DisposableModes(B)  # ffdem's own AMG may drop them after the fine level
    # Factor, solve and residual check against the attainable floor (linear_checks.py).
    solved = checked_solve(solver, ls.K_ff, rhs, tol, B, chosen.block_rows)
    del B
    timings["factor"], timings["solve"] = solved.factor_time, solved.solve_time
    info.update(solver.info)
    if chosen.instance is None:
        # ffdem made this solver (the model's cache keeps it for its aggregates or
        # symbolic factor): its hierarchy goes before the post-processing, and K with it.
        solver.release()
    x, rel_res = solved.x, solved.residual
    info.update(residual_floor=solved.floor, pivot_shift=solved.shifted, refined=solved.refined)
    rows, keep = ls.rows, ls.keep
    del ls, rhs, solved
    if keep is not None:
        x = np.where(keep, x, q[rows])
    dofs = expand(x, rows, q).reshape(-1, 6)
    tau = elastic_tractions(model.system, dofs, elastic_springs(model))

    info.update(method=chosen.name, backend=solver.name, residual=rel_res)
    iterations = int(solver.info.get("iterations", 1))
    log.info(
        "solved %d free DOFs with %s: assemble %.3fs, factor/setup %.3fs, solve %.3fs%s",
        int(setup.free_mask.sum()),
        solver.name,
        timings["assemble"],
        timings["factor"],
        timings["solve"],
        f", {iterations} iterations" if chosen.block_rows else "",
    )
    step: dict[str, Any] = {"step": 1, "load_factor": 1.0, "iterations": iterations}
    step["residual"] = rel_res
    if chosen.block_rows:
        step["residuals"] = list(solver.info.get("residuals", []))
    return finish(
        setup, dofs, tau, iterations=iterations, history=[step], timings=timings, info=info,
        t_start=t0,
    )  # fmt: skip
