"""Incremental Newton solve for models with Mohr–Coulomb or no-tension joints.

The load factor λ scales the external loads and the prescribed displacements.
Each load step from λ_n to λ_n + Δλ is solved by Newton iterations on the
free DOFs:

    r(u) = λ F_ext − F_int(u),        K_t Δu = r,        u ← u + η Δu,

with F_int and the consistent tangent K_t from the joint constitutive
function (:mod:`ffdem.laws.constitutive`) evaluated from the history of the
last converged step, so a step can be retried from a clean state.

Convergence needs both (defaults in :class:`~ffdem.analyses.options.NewtonOptions`):

- the force-residual ratio ``‖r‖ / max(‖λ F_ext‖, ‖F_int‖) ≤ tol`` (F_int over
  all DOFs, so reactions count when the load is a prescribed displacement);
- the energy ratio ``|η Δu_k · r(u_k)| ≤ energy_tol · |Δu₁ · r₀|``: the
  out-of-balance work left along the last correction, against the work of
  the step's first one.

Tangents (option ``tangent``):

- ``"full"``: the nonsymmetric consistent tangent, factored by SuperLU every
  iteration (quadratic convergence once the set of slipping/open points is
  fixed);
- ``"modified"``: the same tangent solved by GMRES, preconditioned by the
  elastic stiffness factored once (CHOLMOD) or by its AMG hierarchy: the
  elastic factor is reused for every iteration and step, and the Krylov
  solver supplies the acceleration;
- ``"auto"`` (default): ``"modified"``, falling back to ``"full"`` for the
  rest of a step when GMRES does not converge.

Start of a step (option ``predictor``): the secant extrapolation of the last
two converged states to the step's λ (:func:`_secant`), kept where its merit
is lower than that of the plain start (the last converged state with the
prescribed DOFs moved); a step on which no joint changes state then needs no
linear solve. ``"auto"`` (default) uses it except with ``tangent="full"``.

Other options (:class:`~ffdem.analyses.options.NewtonOptions`): ``maxiter``
(keyword alias ``max_iterations``) per step, ``energy_tol`` (default: ``tol``),
``line_search``, ``min_step`` and ``max_step`` (bounds on Δλ), ``krylov_tol``,
``krylov_maxiter`` and ``krylov_restart`` (GMRES), ``checkpoint`` (a ``.npz`` path written
atomically after every converged step), ``resume`` (a checkpoint to continue
from), ``callback(record, dofs (N, nd), tau (Q, 3))`` called after every
converged step with that step's history dict, and ``initial`` (the Result of
an earlier nonlinear solve of the same system: its state and loads are kept
and the model's loads are reached from them, for staged loading such as
gravity first, then a surcharge).

The line search is Armijo backtracking on the step's merit: the convex
incremental potential Π when every joint is associative, else ½‖r‖²
(:mod:`.potential`, docs/theory.md §9); a trial whose merit rose is never
accepted. A consistent correction that the search rejects, or a singular
consistent tangent, is replaced for that iteration by corrections with the
open points at μ = 10⁻⁶, 10⁻⁴, 10⁻², 1 × their elastic stiffness, until one
is accepted (:class:`~.corrector._Corrector`); a no-tension point open at an accepted
iterate restarts its shear spring there. A step that fails is cut in half and
retried; an easy step (≤ 4 iterations) lets the next one grow by 1.5×, never
past ``max_step`` (default 1/steps, so ``steps=N`` gives at least N steps)
(:class:`_StepControl`). When Δλ falls below ``min_step`` the solve raises
:class:`~ffdem.errors.ConvergenceError` holding the last converged state and
the bracket ``(λ_lo, λ_hi)``; ``collapse`` is True only when a failed step's
potential was found unbounded below (a mechanism), see docs/nonlinear.md.
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from typing import Any

import numpy as np

from ..assembly.joints import (
    JointResponse,
)
from ..errors import InputError
from ..laws.constitutive import History
from ..solvers.registry import Chosen, SolverSpec
from . import checkpoint, collapse_bound, dynamic_check, nonassociative, potential, stages
from . import step_control as search
from .bolts import report, resumed, start_history, with_bolt_forces
from .common import Setup, finish
from .corrector import LADDER
from .dofs import initial_dofs, with_kind_fields
from .options import TANGENTS, NewtonOptions
from .progress import StepProgress
from .result import Result
from .step import (
    _linear_solvers,  # noqa: F401  (tests build the solvers of a _Problem)
    _newton_step,
    _Problem,
    _State,
    _StepFailed,
)
from .step_control import _StepControl

log = logging.getLogger(__name__)


def solve_nonlinear(
    setup: Setup, spec: SolverSpec, steps: int, tol: float, opts: NewtonOptions, t0: float,
    problem: _Problem | None = None,
) -> Result:  # fmt: skip
    """Incremental Newton solve of a model with nonlinear joints (see module docstring).

    ``spec`` names the linear solver (``"auto"`` estimates the factor cost as
    for an elastic model); its elastic factor preconditions the tangent.
    ``problem``: the residual, tangent and reductions to iterate on (default:
    the serial :class:`~.step._Problem` of ``setup``; one rank's rows of a
    distributed model: :mod:`ffdem.analyses.petsc.newton_distributed`).
    """
    max_step = _max_step(steps, opts)  # impossible step settings fail before any work
    energy_tol = tol if opts.energy_tol is None else float(opts.energy_tol)
    problem = _Problem(setup) if problem is None else problem
    # A bad checkpoint path fails now, not after the first converged step.
    ck_path = None if opts.checkpoint is None else problem.checkpoint_path(opts.checkpoint)
    n_pts = problem.law.n_points
    timings: dict[str, float] = {"build": time.perf_counter() - t0}
    t = time.perf_counter()
    chosen, elastic, M, tangent_solver = problem.linear_solvers(spec, opts.krylov_tol)
    timings["factor"] = time.perf_counter() - t

    state = _State(0.0, np.zeros(problem.nd * problem.system.n_blocks), History.initial(n_pts))
    if stages.starts_stage(setup.model, opts.initial):  # an excavation stage (stages.py)
        state = stages.begin_stage(problem, opts.initial)
    elif opts.initial is not None:
        state = _initial_state(problem, opts.initial)
    state = stages.with_insitu(problem, state, fresh=opts.initial is None)
    if problem.bolts is not None:  # installed at this state, or carried from initial's
        q = state.dofs.reshape(-1, problem.nd)
        state = replace(state, history=start_history(problem.bolts, state.history, q, opts.initial))
    # The converged state before `state` (λ, DOFs), for the secant predictor; None
    # at the start, after a resume from a checkpoint without it, and after a failure.
    prev: tuple[float, np.ndarray] | None = None
    dlam = 1.0 / steps
    step_no = 0
    lowest_certified = np.inf
    # What a checkpoint belongs to, only where one is written or read.
    fp = problem.fingerprint() if ck_path is not None or opts.resume is not None else {}
    if opts.resume is not None:  # validated against this model (analyses/checkpoint.py)
        n_sp = 0 if problem.bolts is None else problem.bolts.springs.n_springs
        cp = problem.load_checkpoint(opts.resume, fp, n_sp)
        hist = resumed(problem.bolts, History(failed=cp.failed, plastic=cp.plastic), cp.bolts)
        state = _State(cp.lam, cp.dofs, hist)
        dlam, step_no, lowest_certified = cp.dlam, cp.step, cp.lowest_certified
        prev = None if cp.prev_dofs is None else (cp.prev_lam, cp.prev_dofs)
        log.info("resumed at λ = %.6g from %s", state.lam, opts.resume)
    history: list[dict[str, Any]] = []
    total_iters = 0
    last_resp: JointResponse | None = None  # that of `state` (evaluated at the end if none)
    timings.setdefault("solve", 0.0)

    control = _StepControl(dlam, max_step, opts.min_step)
    control.lowest_certified = lowest_certified
    progress = StepProgress(log, opts.progress, state.lam)
    kept: list[Result] = []  # keep_steps=True: the Result of every converged step
    backend: dict[str, Any] = {"backend": elastic.name}
    if tangent_solver is not None:
        backend["tangent_backend"] = tangent_solver.name
    step_fn = _newton_step
    if not problem.associative and opts.non_associative != "residual":
        step_fn = (
            nonassociative.frozen_step
            if opts.non_associative == "frozen"
            else nonassociative.true_first_step
        )
    failed: list[dict[str, Any]] = []  # every failed step: λ, time, certified, why
    # The LP's, once a search begins; a problem that cannot use it says why at once.
    bound: collapse_bound.Bound | str | None = problem.bound_why
    if bound is not None:
        log.debug("no limit-analysis bound on the collapse: %s", bound)
    elif opts.collapse_bound == "limit" or (
        opts.collapse_bound == "auto"
        and setup.model.system.n_blocks <= collapse_bound.START_MAX_BLOCKS
    ):
        bound = _collapse_bound(problem, opts, control, state.lam, timings)

    def accept(
        lam: float, new_dofs: np.ndarray, resp: Any, record: dict[str, Any], ts: float,
        secant: bool = True,
    ) -> None:  # fmt: skip
        """Commit a converged step to ``lam`` (started at ``ts``): the state, its record,
        progress, kept steps, callback, step growth and checkpoint; ``secant=False``:
        the next step starts plainly (no secant through the state before)."""
        nonlocal step_no, total_iters, prev, state, last_resp
        timings["solve"] += time.perf_counter() - ts
        step_no += 1
        total_iters += record["iterations"]
        prev = (state.lam, state.dofs) if secant else None
        state = _State(lam, new_dofs, resp.local.history, response=(problem, resp))
        last_resp = resp
        record.update(step=step_no, load_factor=lam, time=time.perf_counter() - ts)
        history.append(record)
        progress.step(step_no, lam, record)
        if opts.keep_steps:
            kept.append(_result(problem, state, resp, list(history), total_iters, dict(timings),
                                t0, chosen, True, backend))  # fmt: skip
        if opts.callback is not None:
            opts.callback(record, new_dofs.reshape(-1, problem.nd).copy(), resp.tau.copy())
        control.converged(record["iterations"])
        if ck_path is not None:  # after the growth: the Δλ the next step will use
            p_lam, p_dofs = prev if prev is not None else (np.nan, None)
            cp = checkpoint.Checkpoint(state.lam, state.dofs, state.history.failed,
                                       state.history.plastic, control.dlam, step_no,
                                       control.lowest_certified, p_lam, p_dofs,
                                       bolts=getattr(state.history, "bolts", None))  # fmt: skip
            problem.save_checkpoint(ck_path, cp, fp)

    # Where a search ends undecided, dynamic relaxation may find the assembly at rest
    # beyond it: the next step starts from that state (dynamic_check.resume).
    resumes: list[Any] = []
    verdict: Any = None
    rest: tuple[float, np.ndarray, History] | None = None
    while True:
        while state.lam < 1.0 - 1e-12:
            if control.bracketed(state.lam):
                break  # a certified collapse within min_step above: bisecting on cannot end
            if control.stalled(state.lam):
                # A failed step within min_step above: the stop is bracketed to min_step,
                # unless a bound says the collapse lies well above it (step_control).
                if not search.probe(control, state.lam):
                    break
            lam = state.lam + control.next(state.lam)
            # Below a collapse that a failed step certified, the frozen-bound sequence of a
            # step gives up sooner where it stagnates (nonassociative._fixed_point).
            problem.in_certified_bracket = control.last_certified is not None  # type: ignore[attr-defined]
            ts = time.perf_counter()
            try:
                guess = _secant(problem, prev, state, lam) if opts.secant else None
                new_dofs, resp, record = step_fn(
                    problem, replace(state, guess=guess), lam, tol, energy_tol, opts, M,
                    elastic, tangent_solver,
                )  # fmt: skip
            except _StepFailed as exc:
                # A frozen-bound step fails on its own (associative) problem: certify that one.
                certified = _certify(getattr(exc, "problem", problem), state, lam, exc)
                spent = time.perf_counter() - ts
                timings["solve"] += spent  # failed attempts cost time too
                failed.append({"load_factor": lam, "time": spent, "certified": certified,
                               "why": str(exc)})  # fmt: skip
                log.info("step to λ = %.6g failed (%s%s)", lam, exc, "; Π unbounded" * certified)
                going_on = control.failed(state.lam, lam, exc, certified)
                if bound is None:  # the first failure: a collapse search begins
                    bound = _collapse_bound(problem, opts, control, state.lam, timings)
                if going_on and _homogeneous(problem, state):
                    # No cohesion, no tension, loads from an unstressed state: the step to
                    # λ/2 is the step to λ scaled, and fails the same way; cutting it only
                    # repeats the failure (measured: 10 cuts, 600 s, on a jointed slope).
                    control.note = (
                        "; the problem is homogeneous in λ (no cohesion or tensile strength, "
                        "loads applied from an unstressed state), so a shorter step is the "
                        "same problem scaled and was not tried"
                    )
                    break
                if not search.goes_on(control, problem.associative, state.lam, lam, certified,
                                        going_on):  # fmt: skip
                    break
                log.info("searching the collapse bracket [%.6g, %.6g]", state.lam, control.upper)
                prev = None  # the retry starts plainly: the secant led to a failure
                continue
            accept(lam, new_dofs, resp, record, ts)
        if state.lam >= 1.0 - 1e-12:
            break
        verdict, rest = dynamic_check.resume(problem, state, control, opts, len(resumes))
        if verdict is not None:
            timings["solve"] += verdict.time
        if rest is None:
            break
        # The relaxation's state at rest, brought to tol by a Newton step at λ_t, is a
        # converged step (dynamic_check.polish); the next step starts plainly from it.
        ts = time.perf_counter()
        args = (tol, energy_tol, opts, M, elastic, tangent_solver)
        polished = dynamic_check.polish(problem, control, state, rest, verdict, failed,
                                        step_fn, args)  # fmt: skip
        if polished is None:
            timings["solve"] += time.perf_counter() - ts
            break
        resumes.append(verdict.as_dict())
        accept(rest[0], *polished, ts, secant=False)

    progress.close()
    done = state.lam >= 1.0 - 1e-12
    if last_resp is None:  # no step converged: the response of the starting state
        last_resp = problem.respond(state.dofs, state.history)
    backend["failed_steps"] = failed
    if resumes:
        backend["dynamic_resumes"] = resumes
    backend["failed_step_time"] = float(sum(f["time"] for f in failed))
    backend["collapse_bound"] = (
        bound.load_factor if isinstance(bound, collapse_bound.Bound) else None
    )
    result = _result(problem, state, last_resp, history, total_iters, timings, t0, chosen, done,
                     backend, tuple(kept))  # fmt: skip
    if not done:
        if control.last_certified is not None:  # Newton's own certificate: does Π soften?
            n_soft = problem.count_points(potential.softening_points(problem.law, state.history))
            if control.soften(n_soft):
                result.info["softening_points"] = n_soft
        err = control.error(state.lam, result)
        if err.collapse and control.last_certified is None:
            result.info["certificate"] = "limit analysis"
        elif err.collapse:  # the blocks moving along the certified mechanism
            result.info["mechanism_blocks"] = getattr(control.last_certified,
                                                      "mechanism_blocks", None)  # fmt: skip
        else:
            err = dynamic_check.after_undecided_stop(state, err, control, verdict)
        if step_fn is not _newton_step:
            err = nonassociative.label(err)
        raise err
    return result


def _max_step(steps: int, opts: NewtonOptions) -> float:
    """The largest load increment: ``1 / steps`` unless ``max_step`` is given.

    ``steps=N`` means at least N steps to λ = 1: the step control cuts a step
    that fails and grows an easy one, but never past 1/N, so a push-over curve
    has the points it was asked for.

    Raises
    ------
    InputError
        Before any work, when the increments would lie below ``min_step``
        (``steps=10**9`` used to hang: every step was cut below it at once).
    """
    max_step = 1.0 / steps if opts.max_step is None else float(opts.max_step)
    if max_step < opts.min_step:
        raise InputError(
            f"steps={steps} asks for load increments of {max_step:.3g}, below "
            f"min_step = {opts.min_step:g}; give fewer steps or a smaller min_step"
        )
    return max_step


def _homogeneous(problem: _Problem, state: _State) -> bool:
    """True when the step from ``state`` is the same problem at every load factor.

    With no cohesion or tensile strength anywhere, no in-situ stress, no
    prescribed motion, and loads applied from an unstressed, unloaded state
    (λ = 0, zero DOFs and history, F0 = 0), every traction scales with λ and
    the solution of a step to λ is λ times that of a step to 1.
    """
    law = problem.law
    strengths = (law.cohesion, law.tensile, law.res_cohesion, law.res_tensile)
    arrays = (state.dofs, state.history.plastic, state.history.failed, problem.F0, problem.q,
              problem.q0, *strengths)  # fmt: skip
    return bool(
        state.lam == 0.0
        and problem.setup.model.initial_stress is None
        and not problem.any(np.array([np.any(a) for a in arrays]))
    )


def _collapse_bound(
    problem: _Problem, opts: NewtonOptions, control: _StepControl, lam: float,
    timings: dict[str, float],
) -> collapse_bound.Bound | str:  # fmt: skip
    """The limit analysis's upper bound λ_A, given to the step control (:mod:`.collapse_bound`).

    Returns the bound, or why there is none (a string, so that it is asked once).
    """
    model = problem.setup.model
    nd = problem.nd
    F, F0 = problem.F.reshape(-1, nd)[:, :6], problem.F0.reshape(-1, nd)[:, :6]
    pres = ~problem.free_mask
    moved = bool(np.any(problem.q[pres] != problem.q0[pres]))
    why = collapse_bound.applicable(model, F, F0, moved, opts.collapse_bound)
    if why is not None:
        log.debug("no limit-analysis bound on the collapse: %s", why)
        return why
    b = collapse_bound.upper_bound(model, problem.setup.plan.constrained, F - F0, F0)
    if b is None:
        return "the LP gave no answer"
    timings["collapse_bound"] = b.time
    if not b.load_factor < 1.0:  # equilibrium may exist up to λ = 1: no bound on the solve
        log.info("limit analysis: equilibrium is possible up to λ = %.6g ≥ 1 (%.2f s)",
                 b.load_factor, b.time)  # fmt: skip
        return b
    if lam == 0.0 and b.load_factor <= 1e-9:
        # Loaded from λ = 0 beyond what statics allow at any λ > 0 (a homogeneous
        # problem past its collapse): certified at once.
        log.info("limit analysis: no equilibrium for any λ > 0 (%.2f s)", b.time)
        control.bound_at(0.0, b.moving_blocks())
        return b
    if not b.load_factor > lam:
        log.warning("the limit analysis bounds the collapse at λ = %.6g, below the converged "
                    "λ = %.6g: its bound is not used", b.load_factor, lam)  # fmt: skip
        return "below the converged state"
    log.info("limit analysis: no equilibrium beyond λ = %.6g (%.2f s)", b.load_factor, b.time)
    control.bound_at(b.load_factor, b.moving_blocks())
    return b


def _secant(
    problem: _Problem, prev: tuple[float, np.ndarray] | None, state: _State, lam: float
) -> np.ndarray | None:
    """The secant prediction of the DOFs at ``lam`` from the last two converged states.

    ``u₀ = u_n + (Δλ / Δλ_prev)(u_n − u_{n−1})`` on the free rows (the
    prescribed DOFs are set from λ by the step). Where the joints do not
    change state between the steps the response is linear in λ and the
    prediction is the answer to within the last solves' accuracy, so the
    step takes no linear solve; where they do, it starts Newton near the
    answer. The step keeps the plain start when the prediction's merit is not
    lower (:func:`_newton_step`); None: no earlier converged step to use.
    """
    if prev is None or not state.lam > prev[0]:
        return None
    a = (lam - state.lam) / (state.lam - prev[0])
    rows = problem.rows[problem.keep]
    u = state.dofs.copy()
    u[rows] += a * (state.dofs[rows] - prev[1][rows])
    return u if problem.all(np.isfinite(u)) else None


def _certify(problem: _Problem, state: _State, lam: float, exc: _StepFailed) -> bool:
    """True when the failed step's potential is unbounded below along its direction.

    A certified step keeps the blocks that move along the certifying direction
    (``mechanism_blocks``: the collapse's), for ``result.info``.
    """
    if not problem.associative:
        return False
    u = state.dofs.copy()
    pres = ~problem.free_mask
    u[pres] = problem.q0[pres] + lam * (problem.q[pres] - problem.q0[pres])
    length = problem.system.length_scale
    for d in exc.directions:
        d = np.where(problem.keep, d, 0.0)
        if potential.unbounded_along(problem, state.history, lam, u, d, length, True):
            exc.mechanism_blocks = problem.moving_blocks(d)  # type: ignore[attr-defined]
            return True
    return False


def _result(
    problem: _Problem,
    state: _State,
    resp: JointResponse,
    history: list[dict[str, Any]],
    iterations: int,
    timings: dict[str, float],
    t0: float,
    chosen: Chosen,
    converged: bool,
    backend: dict[str, Any],
    steps: tuple[Result, ...] = (),
) -> Result:
    st = resp.local.state
    nd = problem.nd
    applied = problem.loads(state.lam).reshape(-1, nd)[:, :6]
    info = {
        "method": chosen.name,
        "solver": "newton",
        "n_points": problem.law.n_points,
        "point_state": st.copy(),  # compatibility: the same as Result.point_state
        "point_history": state.history,
        "opening": resp.local.opening.copy(),
        "applied_loads": applied,
        **report(problem.bolts, resp, state.history),  # bolt forces and states (bolts.py)
        **backend,  # the linear solver(s) that ran: "cholmod", "superlu", "amg", "petsc", ...
        **({"auto": chosen.describe()} if chosen.choice is not None else {}),
    }
    dofs = state.dofs.reshape(-1, nd)
    res = finish(
        problem.setup,
        dofs[:, :6],
        resp.tau,
        load_factor=state.lam,
        point_state=info["point_state"],
        point_history=state.history,
        converged=converged,
        iterations=iterations,
        history=history,
        timings=timings,
        info=info,
        t_start=t0,
        applied_loads=applied,
        steps=steps,
        applied_dyads=problem.D0 + state.lam * (problem.D - problem.D0),
        applied_couples=problem.C0 + state.lam * (problem.C - problem.C0),
    )
    res = with_bolt_forces(res, problem.bolts, getattr(resp, "bolts", None),
                           problem.setup.plan.constrained)  # fmt: skip
    return res if problem.layout.rigid else with_kind_fields(problem.setup.model, res, dofs)


def _initial_state(problem: _Problem, initial: Any) -> _State:
    """The state of an earlier :class:`Result` of the same system, as λ = 0 of this solve."""
    if not isinstance(initial, Result) or initial.point_history is None:
        raise InputError("initial must be the Result of an earlier nonlinear solve")
    hist = initial.point_history
    digest = initial.system_digest  # None: a Result built by hand, checked by its shapes
    if initial.displacement.shape != (problem.system.n_blocks, 3) or len(hist.failed) != (
        problem.law.n_points
    ) or digest not in (None, problem.system.digest):  # fmt: skip
        raise InputError("initial belongs to a different block system")
    try:
        dofs = initial_dofs(problem.layout, initial).ravel()
    except ValueError as exc:
        raise InputError(f"initial belongs to a model of other block kinds ({exc})") from None
    assert initial.applied_loads is not None  # set by finish() for every solve
    applied = np.asarray(initial.applied_loads, dtype=float)
    if not problem.layout.rigid:  # the kinds' part of the loads from the applied dyads
        dyads = np.zeros((len(applied), 3, 3)) if initial.applied_dyads is None else (
            np.asarray(initial.applied_dyads, dtype=float))  # fmt: skip
        applied = problem.layout.load_vector(applied, dyads)
    problem.F0 = applied.ravel().copy()
    problem.q0 = dofs.copy()
    if initial.applied_dyads is not None:
        problem.D0 = np.asarray(initial.applied_dyads, dtype=float).copy()
    if initial.applied_couples is not None:
        problem.C0 = np.asarray(initial.applied_couples, dtype=float).copy()
    return _State(0.0, dofs, hist)


__all__ = ["LADDER", "TANGENTS", "NewtonOptions", "solve_nonlinear"]
