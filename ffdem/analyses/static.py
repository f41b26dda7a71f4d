"""``ffdem.solve``: the front door that sends a model to its analysis.

It reads ``method`` once (:mod:`ffdem.solvers.registry`), checks the common
arguments, and picks the analysis, never the block kind: the linear solve
(:mod:`.linear`), the incremental Newton solve (:mod:`.newton`) or dynamic
relaxation (:mod:`.explicit`), each on the model's DOF layout
(:mod:`ffdem.kinds`), with the serial or the PETSc back end
(:mod:`.petsc`) plugged in by the method.
"""

from __future__ import annotations

import logging
import time
from typing import Any

from ..errors import InputError
from ..model import Model
from ..parallel.distributed import is_distributed
from ..solvers.registry import methods, parse_method
from . import stages
from .common import check_common_args, prepare
from .explicit import solve_explicit
from .linear import solve_linear
from .newton import solve_nonlinear
from .options import parse_analysis_options
from .petsc.distributed import check_distributed, solve_distributed
from .petsc.explicit_distributed import solve_explicit_distributed
from .petsc.newton_distributed import solve_newton_distributed
from .petsc.replicated import solve_petsc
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
          (1 / ``steps``), ``krylov_tol`` (1e-10), ``krylov_maxiter`` (200),
          ``krylov_restart`` (50), ``checkpoint`` and ``resume`` (``.npz``
          paths), ``callback(record, dofs, tau)`` (record: the step's history
          dict), ``initial`` (a Result: staged loading), ``progress`` (None:
          a tqdm bar when stderr is a terminal; every converged step is logged
          at INFO anyway),
          ``keep_steps`` (False: keep every converged step's Result in
          ``result.steps``), ``non_associative``
          (``"frozen"``: joints with ψ ≠ φ solved as a sequence of associative
          problems with frozen normal bounds; ``"residual"``: Newton on the
          true law, its iteration never certifies; docs/nonlinear.md), ``predictor``
          (``"auto"``: each load step starts from the secant extrapolation of
          the last two converged states, except with ``tangent="full"``;
          ``"secant"``; ``"none"``), ``collapse_bound`` (``"auto"``: the
          limit analysis's λ bounds and ends a collapse search, as a certified
          collapse, for models of up to 5,000 blocks; ``"limit"``; ``"none"``;
          docs/nonlinear.md, "How a collapse search ends"), ``dynamic_check``
          (``"auto"``: a search that ends undecided is relaxed dynamically from
          its last converged state with the load 1 % above it, a runaway being
          a collapse indicated by dynamic relaxation and a state at rest where
          the solve goes on, for models of up to 333 blocks; ``"explicit"``;
          ``"none"``; docs/nonlinear.md, "Dynamic check of an undecided stop").
        - ``"explicit"`` (:func:`~ffdem.analyses.explicit.solve_explicit`):
          ``density`` (2500 kg/m³), ``density_scaling`` (False), ``damping``
          (0.8), ``safety`` (0.9), ``maxiter`` (alias ``max_steps``, 100000),
          ``check_every`` (10), ``ratio`` (``"local"``, ``"mean"``),
          ``ramp_steps``, ``internal`` (``"matrix"``, ``"points"``),
          ``progress`` (default: when stderr is a terminal),
          ``callback(dict)``, ``equilibrium_tol``. On a distributed model
          (:func:`ffdem.parallel.distributed_box_grid`) every rank steps its own
          blocks (:mod:`~ffdem.analyses.petsc.explicit_distributed`).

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
        and ``.collapse`` says whether it is a confirmed collapse (True:
        certified, or indicated by dynamic relaxation where the search ended
        undecided; ``.result.info["certificate"]`` says which) or a solver
        failure (False); docs/nonlinear.md.
    SolverError
        A solve whose residual exceeds ``tol``, or a diverged explicit solve
        (the base class of the two above).
    """
    spec, rest = parse_method(method, options)
    check_common_args(steps, tol)
    if spec.relaxation:  # dynamic relaxation; options of its own
        if is_distributed(model.system):  # each rank steps its own blocks
            return solve_explicit_distributed(model, steps=steps, tol=tol, **rest)
        return solve_explicit(model, steps=steps, tol=tol, **rest)
    opts = parse_analysis_options(rest, spec.keywords)  # validated before any work
    t0 = time.perf_counter()
    if check_distributed(model, spec):  # a rank's piece of a distributed model
        if not model.is_elastic:  # the one Newton driver on this rank's rows
            return solve_newton_distributed(model, spec, steps, tol, opts.newton, t0)
        return solve_distributed(model, spec, tol, opts.equilibrium_tol, t0)
    setup = prepare(model, opts.equilibrium_tol)
    rigid = model.layout().rigid
    if not model.is_elastic:  # the one Newton driver, on the model's layout
        if spec.distributed and not rigid:
            raise InputError(
                "Newton with method='petsc' on a model with deformable blocks is not supported "
                "yet; use method='direct', 'amg' or 'auto'"
            )
        return solve_nonlinear(setup, spec, steps, tol, opts.newton, t0)
    start = None
    if stages.starts_stage(model, opts.newton.initial):  # an elastic stage: analyses/stages.py
        if spec.distributed:
            raise InputError("an excavation stage with method='petsc' is not supported yet")
        start = stages.stage_start(model, opts.newton.initial)
    elif opts.newton.initial is not None:
        raise InputError(
            "initial= (staged loading) applies to nonlinear solves; an elastic model's answer "
            "does not depend on the path: solve the final loads, or use set_initial_stress"
        )
    extra = set(opts.newton_given) - {"tangent"}
    if extra:
        log.debug("Newton options %s ignored: the model is elastic", sorted(extra))
    if spec.distributed:  # MPI back end
        return solve_petsc(setup, spec, tol, t0)
    return solve_linear(setup, spec, tol, t0, start)
