"""Non-associative Mohr–Coulomb joints as a sequence of associative problems.

A joint with dilation ψ < φ has no incremental potential: its return mapping
is not a projection, the Newton residual is the only merit, and a failed step
cannot be told apart from a collapse. The standard remedy (the "Tresca-like"
or fixed-normal-bound iteration, the same idea as the non-associative
iteration of :func:`ffdem.limit_analysis`) freezes the normal traction σ̄_n of
every non-associative point and replaces its yield surface by

    ‖τ‖ + σ_n tan ψ ≤ c + (tan φ − tan ψ)(−σ̄_n),

an associative Mohr–Coulomb surface with friction tan ψ (so normality gives
dilation ψ) whose cohesion absorbs the friction that ψ leaves out, evaluated
at the frozen normal traction. For ψ = 0 it is a Tresca surface with the
friction bound ``c − σ̄_n tan φ`` frozen. Where σ_n = σ̄_n the frozen surface
and the true one coincide and so do their flow directions, so a state in
equilibrium with σ_n = σ̄_n at every point is the solution of the
non-associative step.

Within a load step (:func:`frozen_step`):

1. σ̄_n from an elastic predictor: the committed state plus the elastic
   correction of the step's out-of-balance force, evaluated by the true law;
2. the frozen problem (convex) is solved by the associative Newton solve of
   :mod:`.newton` (line search on its potential, collapse certificate);
3. the true law is evaluated at that solution; if its force ratio is within
   ``tol`` the step has converged (the true law's history is committed),
   else σ̄_n takes the solution's normal tractions and 2. is repeated, warm
   started, up to :data:`MAX_FIXED_POINT` times.

A failed frozen solve fails the step. Its certificate (the frozen potential
unbounded below along the step's motion) is a certificate **of the
frozen-bound problem**: with the normal tractions held at σ̄_n the loads at
that λ exceed what the joints can dissipate. That proves the true joints
collapse only where the normal tractions on the mechanism are fixed by
equilibrium (one sliding plane, a wedge on two planes: the Hoek–Bray case);
elsewhere it is the standard fixed-point argument, not a bound theorem, and
the error message and ``result.info["certificate"]`` say so
(docs/nonlinear.md, "Non-associative joints").
"""

from __future__ import annotations

import copy
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ConvergenceError
from ..laws.constitutive import PointLaw
from .options import NON_ASSOCIATIVE
from .step import _newton_step, _Problem, _State, _StepFailed

if TYPE_CHECKING:  # pragma: no cover - types only
    import scipy.sparse.linalg as spla

    from ..solvers.base import LinearSolver
    from .options import NewtonOptions

#: Frozen-bound solves per load step before the step is cut.
MAX_FIXED_POINT = 40
#: Pairs kept by the Anderson acceleration of the fixed point.
ANDERSON_DEPTH = 5
#: Failed frozen solves per load step (each re-frozen at the failed iterate's normal
#: tractions) before the last one's certificate is taken. Each costs a full Newton
#: solve to ``maxiter``, and the failed iterates' normal tractions rarely settle to
#: CONSISTENT (on the ψ = 0 wedge they wandered between 1e-5 and 1e2 of the bounds
#: for 33 solves): with only MAX_FIXED_POINT as the cap, a failed step of the
#: 43-block running-bond wall (ψ = 0) took 40 solves, about 14 s, and its collapse
#: search 130 s (docs/nonlinear.md, "How a collapse search ends"). 8 became 3: on the
#: hard set's 92-block jointed slope (ψ = 0) a failed step took 8 frozen failures,
#: some 10 s; with 3 the search certified at a lower λ (a bracket of 0.8 % instead of
#: 1.6 %) in two thirds of the time, and the ψ = 0 sliding block, wedge, columns and
#: walls kept their answers (docs/nonlinear.md, "ψ = 0 push-overs by dynamic relaxation").
MAX_FROZEN_FAILURES = 3
#: Largest change of the normal bounds (relative to the largest) between a failed
#: frozen solve's bounds and its last iterate for the failure to count as consistent.
CONSISTENT = 1e-6
#: What a certified collapse of this scheme certifies (message and result.info).
CERTIFICATE = "frozen normal bounds (sequence of associative problems)"


def non_associative_points(law: PointLaw) -> np.ndarray:
    """(Q,) bool: Mohr–Coulomb points with dilation different from friction."""
    return law.shear_limited & ~np.isclose(law.tan_phi, law.tan_psi, rtol=1e-12, atol=0.0)


def frozen_law(law: PointLaw, sigma_bar: np.ndarray) -> PointLaw:
    """The associative law with the normal bound frozen at ``sigma_bar`` (Q,), Pa.

    Non-associative points get friction tan ψ and cohesions (peak and
    residual) raised by ``(tan φ − tan ψ)(−σ̄_n)``, floored at 0; every
    other point is unchanged.
    """
    na = non_associative_points(law)
    shift = np.where(na, (law.tan_phi - law.tan_psi) * -np.asarray(sigma_bar, dtype=float), 0.0)
    return replace(
        law,
        tan_phi=np.where(na, law.tan_psi, law.tan_phi),
        cohesion=np.where(na, np.maximum(law.cohesion + shift, 0.0), law.cohesion),
        res_cohesion=np.where(na, np.maximum(law.res_cohesion + shift, 0.0), law.res_cohesion),
    )


def _frozen_problem(problem: _Problem, sigma_bar: np.ndarray) -> _Problem:
    """The step's problem with the frozen law; it keeps the normal tractions (Q,) of
    the last state it evaluated in ``last_normal`` (a failed solve's last iterate)."""
    fp = copy.copy(problem)
    fp.law = frozen_law(problem.law, sigma_bar)
    fp.associative = True
    respond = fp.respond

    def remembering(dofs: np.ndarray, history: Any) -> Any:
        resp = respond(dofs, history)
        fp.last_normal = np.asarray(resp.local.traction[:, 0], dtype=float).copy()  # type: ignore[attr-defined]
        return resp

    fp.respond = remembering  # type: ignore[method-assign]
    return fp


def _predictor(problem: _Problem, state: _State, lam: float, elastic: LinearSolver) -> np.ndarray:
    """σ_n (Q,) of the committed state plus the elastic correction to ``lam`` (true law).

    Where the step has a secant prediction (``state.guess``: the last two
    converged states extrapolated to ``lam``) its normal tractions are taken
    instead: near a collapse the elastic correction spreads the increment over
    joints that no longer carry it, and the fixed point started from it took
    13 frozen solves a step on the 43-block running-bond wall (ψ = 0).
    """
    u = state.dofs.copy()
    pres = ~problem.free_mask
    u[pres] = problem.q0[pres] + lam * (problem.q[pres] - problem.q0[pres])
    if state.guess is not None and problem.all(np.isfinite(state.guess)):
        g = state.guess.copy()
        g[pres] = u[pres]
        return np.asarray(problem.respond(g, state.history).local.traction[:, 0], dtype=float)
    resp = problem.respond(u, state.history)
    r, _ = problem.residual(lam, resp)
    with np.errstate(all="ignore"):
        du = elastic.solve(r)
    du[~problem.keep] = 0.0
    if problem.all(np.isfinite(du)):
        u[problem.rows] += du
        resp = problem.respond(u, state.history)
    return np.asarray(resp.local.traction[:, 0], dtype=float).copy()


def _anderson(
    xs: list[np.ndarray], gs: list[np.ndarray], problem: _Problem, na: np.ndarray
) -> np.ndarray:
    """Next frozen bound by Anderson mixing of the last :data:`ANDERSON_DEPTH` updates.

    The plain update σ̄ ← σ_n(σ̄) converges linearly, and slowly where sliding
    redistributes the normal tractions within a face (measured on the wedge:
    about 40 solves per step to a force ratio of 1e-8). Anderson's
    extrapolation from the last few (σ̄, σ_n(σ̄) − σ̄) pairs is the standard
    accelerator of such fixed points. The least squares run over the whole
    model's non-associative points ``na`` (:meth:`_Problem.point_lstsq`: on a
    distributed model every rank must take the same mixing).
    """
    x, g = xs[-1], gs[-1]
    if len(gs) < 2:
        return x + g
    X = np.array(xs[-ANDERSON_DEPTH - 1 :])
    G = np.array(gs[-ANDERSON_DEPTH - 1 :])
    dX, dG = np.diff(X, axis=0).T, np.diff(G, axis=0).T
    gamma = problem.point_lstsq(dG, g, na)
    out = x + g - (dX + dG) @ gamma
    return out if problem.all(np.isfinite(out)) else x + g


def frozen_step(
    problem: _Problem,
    state: _State,
    lam: float,
    tol: float,
    energy_tol: float,
    opts: NewtonOptions,
    M: spla.LinearOperator,
    elastic: LinearSolver,
    tangent_solver: LinearSolver | None = None,
) -> tuple[np.ndarray, Any, dict[str, Any]]:
    """One load step of a non-associative model by frozen-bound associative solves.

    Same arguments and return value as :func:`ffdem.analyses.step._newton_step`:
    the new DOFs (6N,), the true law's response there (its history is the one
    to commit) and the step's record, with ``fixed_point_iterations`` and
    ``true_residual`` (force ratio of the true law) added.

    Where the frozen iteration fails, the step is solved once more by Newton
    on the true law (``record["fallback"] = "residual"``).

    Raises
    ------
    _StepFailed
        Both failed. ``.problem`` is the frozen problem where a frozen solve
        failed with self-consistent bounds (the certificate's potential).
    """
    args = (tol, energy_tol, opts, M, elastic, tangent_solver)
    out, iters = _fixed_point(problem, state, lam, args)
    if isinstance(out, tuple):
        return out
    # The frozen scheme failed (a frozen collapse, or no fixed point). Newton on the
    # true law's own residual from the same state decides: the frozen bounds can lag
    # behind normal tractions that the true joints would build up, so a frozen
    # collapse is kept only where the true law finds no equilibrium either.
    try:
        dofs, true, record = _newton_step(problem, state, lam, *args)
    except _StepFailed:
        raise out from None
    record.update(iterations=iters + record["iterations"], fallback="residual")
    return dofs, true, record


def true_first_step(
    problem: _Problem,
    state: _State,
    lam: float,
    tol: float,
    energy_tol: float,
    opts: NewtonOptions,
    M: spla.LinearOperator,
    elastic: LinearSolver,
    tangent_solver: LinearSolver | None = None,
) -> tuple[np.ndarray, Any, dict[str, Any]]:
    """One load step by Newton on the true law first, the frozen-bound sequence on failure.

    The default scheme (``non_associative="auto"``). Where the true-law Newton
    step converges (most steps: nothing slides, or sliding that its merit
    handles) it is the answer and costs no more than ``"residual"``; the
    frozen-bound sequence runs only for the steps it fails, to solve them or
    to certify the collapse of the frozen problem. On the Mohr–Coulomb seed
    cube at 25³ (φ = 30°, ψ = 0) the frozen-first scheme took 3.3× the time of
    the true-law Newton for the same answer (docs/nonlinear.md).

    Same arguments, return value and exceptions as :func:`frozen_step`;
    ``record["fallback"] = "frozen"`` marks a step that the frozen sequence solved.
    """
    args = (tol, energy_tol, opts, M, elastic, tangent_solver)
    if problem.prefer_frozen:
        # The last step needed the frozen sequence: near a collapse the true-law
        # Newton then fails its whole iteration budget step after step (measured on
        # the 43-block running-bond wall, ψ = 0: 30 lost iterations a step), so the
        # frozen sequence goes first, and the true law only where it fails.
        out, iters = _fixed_point(problem, state, lam, args)
        if isinstance(out, tuple):
            dofs, resp, record = out
            record.update(iterations=iters, fallback="frozen")
            return dofs, resp, record
        try:
            dofs, resp, record = _newton_step(problem, state, lam, *args)
        except _StepFailed:
            raise out from None
        problem.prefer_frozen = False
        record.update(iterations=iters + record["iterations"])
        return dofs, resp, record
    try:
        return _newton_step(problem, state, lam, *args)
    except _StepFailed as first:
        out, iters = _fixed_point(problem, state, lam, args)
        if isinstance(out, tuple):
            dofs, resp, record = out
            record.update(iterations=iters, fallback="frozen")
            problem.prefer_frozen = True
            return dofs, resp, record
        if getattr(out, "problem", None) is None:
            raise first from None  # no self-consistent frozen problem to certify
        raise out from None


def _fixed_point(
    problem: _Problem, state: _State, lam: float, args: tuple[Any, ...]
) -> tuple[Any, int]:
    """The frozen-bound iteration of one step: ``((dofs, response, record), iterations)``
    on convergence, else ``(_StepFailed, iterations)``, with ``.problem`` set where a
    frozen problem failed with self-consistent bounds (the certificate's potential)."""
    sigma = _predictor(problem, state, lam, args[4])
    na = non_associative_points(problem.law)
    xs: list[np.ndarray] = []  # frozen bounds tried (non-associative points)
    gs: list[np.ndarray] = []  # their fixed-point residuals σ_n(σ̄) − σ̄
    start = state
    iters = 0
    ratio = np.inf
    plain = True  # σ̄ is the predictor or a frozen solution's σ_n (not extrapolated)
    failures = 0
    ratios: list[float] = []  # true-law force ratio after each converged frozen solve
    for k in range(1, MAX_FIXED_POINT + 1):
        fp = _frozen_problem(problem, sigma)
        try:
            dofs, resp, record = _newton_step(fp, start, lam, *args)
        except _StepFailed as exc:
            failures += 1
            if not plain and gs:
                # An extrapolated bound failed: fall back to the plain update, whose
                # bound is the last frozen solution's.
                sigma = sigma.copy()
                sigma[na] = xs[-1] + gs[-1]
                xs, gs, plain = [], [], True
                continue
            # The frozen problem has no equilibrium at these bounds. That says something
            # about the true joints only if the bounds are those of the state the solve
            # ran to: sliding aligns the shear with the motion, and the normal tractions
            # must then grow to carry what the in-plane shear carried before (measured on
            # the wedge: bounds frozen at the last converged state certified a collapse
            # 12 % below Hoek–Bray). Take the failed iterate's normals and solve again;
            # certify once they reproduce the bounds (a self-consistent failure), or
            # after MAX_FROZEN_FAILURES such solves, against the last bounds tried.
            last = getattr(fp, "last_normal", None)
            if last is not None and k < MAX_FIXED_POINT and failures < MAX_FROZEN_FAILURES:
                scale = max(problem.max(np.abs(sigma[na])), 1e-300)
                if problem.max(np.abs(last[na] - sigma[na])) > CONSISTENT * scale:
                    sigma = last.copy()
                    xs, gs, plain = [], [], True
                    continue
            exc.problem = fp  # type: ignore[attr-defined]
            return exc, iters
        iters += record["iterations"]
        true = problem.respond(dofs, state.history)
        r, ref = problem.residual(lam, true)
        ratio = problem.norm(r) / ref
        if ratio <= args[0]:
            record.update(iterations=iters, fixed_point_iterations=k, true_residual=ratio)
            return (dofs, true, record), iters
        new = np.asarray(resp.local.traction[:, 0], dtype=float)
        ratios.append(ratio)
        # Below a certified collapse a stagnating sequence is given up sooner: there it
        # can only raise the bracket's lower end, and on the hard set's jointed slope
        # (ψ = 0) every such step stagnated, costing a third of its failed-step time.
        window = STAGNANT_BRACKETED if getattr(problem, "in_certified_bracket", False) else STAGNANT
        if _stagnant(ratios, window):
            return _StepFailed(
                f"the frozen-normal-bound iteration stagnated after {k} associative solves "
                f"(true-law force ratio {min(ratios):.2e} at best)"
            ), iters
        xs.append(sigma[na].copy())
        gs.append(new[na] - sigma[na])
        sigma = new.copy()
        sigma[na] = _anderson(xs, gs, problem, na)
        plain = len(gs) < 2
        # Warm start: the frozen law is path-independent within the step (the
        # history is the committed one), so the last solution is a fine iterate.
        start = _State(state.lam, dofs, state.history)
    fail = _StepFailed(
        f"the frozen-normal-bound iteration reached no fixed point in {MAX_FIXED_POINT} "
        f"associative solves (true-law force ratio {ratio:.2e})"
    )
    return fail, iters


#: Converged frozen solves compared by :func:`_stagnant`.
STAGNANT = 6
#: The same below a collapse that a failed step certified (``in_certified_bracket``).
STAGNANT_BRACKETED = 2


def _stagnant(ratios: list[float], window: int = STAGNANT) -> bool:
    """True when the last ``window`` frozen solves did not halve the best true-law
    force ratio of the ones before them.

    Anderson-accelerated fixed points that converge do so by decades within a
    few solves (8–13 a step near the collapse of the running-bond wall); where
    the bounds only wander (a 92-block jointed slope with ψ = 0 loaded from zero
    beyond its collapse) the cap of MAX_FIXED_POINT solves cost 20 s a failed
    step.
    """
    if len(ratios) <= window:
        return False
    return min(ratios[-window:]) > 0.5 * min(ratios[:-window])


def label(err: ConvergenceError) -> ConvergenceError:
    """The solve's error, saying what a certified collapse of this scheme means."""
    if err.result is not None and err.result.info.get("certificate") is not None:
        return err  # certified by the limit analysis (:mod:`.collapse_bound`), not this scheme
    if err.result is not None:
        err.result.info["certificate"] = CERTIFICATE if err.collapse else None
    if not err.collapse:
        return err
    msg = str(err).replace(
        "collapse:",
        "collapse of the frozen-normal-bound problem (non-associative joints solved as a "
        "sequence of associative problems; with the normal tractions held at their last "
        "values no equilibrium exists, which proves the collapse of the true joints only "
        "where equilibrium fixes those tractions, see docs/nonlinear.md):",
        1,
    )
    return ConvergenceError(
        msg, result=err.result, collapse=True, bracket=err.bracket, blocks=err.blocks
    )


__all__ = [
    "CERTIFICATE",
    "MAX_FIXED_POINT",
    "MAX_FROZEN_FAILURES",
    "NON_ASSOCIATIVE",
    "frozen_law",
    "frozen_step",
    "label",
    "non_associative_points",
]
