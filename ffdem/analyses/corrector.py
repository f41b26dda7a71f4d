"""The corrections of a Newton load step: tangent solves, line search, damped ladder.

One iteration of :func:`ffdem.analyses.step._newton_step` asks
:class:`_Corrector` for the next iterate. It solves the tangent at the current
iterate (:func:`_solve_tangent`: the back end's own tangent solver, GMRES
preconditioned by the elastic factor or V-cycle, or an LU of the tangent),
searches along the correction (:func:`_line_search`, on the step's merit,
:mod:`.potential`), and where the consistent correction is rejected or the
tangent is singular tries the damped corrections of :data:`LADDER`
(docs/nonlinear.md, "How a load step is solved").
"""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import Any, Protocol

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import SolverError
from ..laws.constitutive import OPEN, History
from ..solvers.base import LinearSolver
from ..solvers.krylov import forcing_term
from . import potential
from .options import NewtonOptions

log = logging.getLogger("ffdem.analyses.newton")  # one logger for the Newton solve


class TangentProblem(potential.StepProblem, Protocol):
    """What the corrector needs from the Newton problem (:class:`~.step._Problem`)."""

    keep: np.ndarray
    associative: bool
    shear_restarts: np.ndarray

    def tangent(self, resp: Any, mu: float = 0.0, regularise: float = 0.0) -> sp.bsr_matrix: ...
    def all(self, x: np.ndarray) -> bool: ...


#: Shares μ of their elastic stiffness given to the open points when the
#: consistent correction is rejected (:class:`_Corrector`), least damped first.
#: Successive μ differ by 100×, well inside the 2¹² range of step lengths the
#: line search tries along each, so no length along a near-mechanism is skipped.
LADDER = (1e-6, 1e-4, 1e-2, 1.0)


class _StepFailed(Exception):
    """A load step that did not converge; ``directions`` are where its iterates went."""

    def __init__(self, why: str, blocks: np.ndarray | None = None, directions: tuple = ()) -> None:
        super().__init__(why)
        self.blocks = blocks
        self.directions = [d for d in directions if d is not None]


class _Corrector:
    """The corrections of one load step: consistent Newton first, then a damped ladder.

    A consistent correction that the line search rejects, or a singular
    consistent tangent, is replaced by the correction with the open points at
    ``μ`` × their elastic stiffness, for ``μ`` in :data:`LADDER` until the line
    search accepts one (a Levenberg–Marquardt ladder on the hinges). Where the
    closed points leave a mechanism (an arch near its minimum thickness, hinges
    at many joints) the consistent tangent is singular or nearly so and its
    correction runs far along the mechanism; the damping bounds that run, and
    ``μ = 1`` (every open point at its elastic stiffness) is the most damped
    rung. Every rung is a descent direction of the potential (its tangent is
    the consistent one plus a positive semidefinite term); only the tangent
    changes and the residual is the true one, so which rung was taken does
    not change the equilibrium that is accepted (docs/nonlinear.md, "How a
    load step is solved").

    The corrector also holds the step's history: a no-tension point found
    open at an accepted iterate restarts its shear spring there
    (:meth:`reopen`).
    """

    def __init__(
        self,
        problem: TangentProblem,
        history: History,
        lam: float,
        opts: NewtonOptions,
        M: spla.LinearOperator,
        elastic: LinearSolver,
        tangent_solver: LinearSolver | None,
    ) -> None:
        self.problem, self.lam, self.opts = problem, lam, opts
        self.history = history
        self.M, self.elastic, self.tangent_solver = M, elastic, tangent_solver
        self.mode = "full" if opts.tangent == "full" else "modified"
        self.krylov_iterations = 0
        self.rescued = 0  # iterations that took a damped correction
        #: Relative tolerance of the linear solves of this iteration (the
        #: forcing term, set by the Newton loop through :meth:`tolerance`; None:
        #: ``krylov_tol``).
        self.rtol: float | None = None

    def tolerance(self, ratios: list[float], tol: float) -> float:
        """Set (and return) the forcing term of the next solve from the step's force ratios.

        Eisenstat–Walker (:func:`~ffdem.solvers.krylov.forcing_term`), except
        for a tangent solver whose tight solves are cheap (``tight_forcing``,
        the AMG tangent), which is asked at every iteration for the accuracy
        that ends the step where the joints keep their states.
        """
        adaptive = not getattr(self.tangent_solver, "tight_forcing", False)
        self.rtol = forcing_term(ratios, self.rtol, tol, self.opts.krylov_tol, adaptive)
        return self.rtol

    def reopen(self, cur: potential.Trial) -> None:
        """Restart the shear spring of the no-tension points open at the iterate ``cur``.

        A no-tension law has unlimited friction while closed and drops its
        shear traction when it opens, so re-closing a point that moved
        tangentially while open puts back ``½ ks |Δδ_s|²`` at once: a step up
        in the potential that no short enough line-search step avoids, and the
        iterates stall at its edge (measured on the 8-voussoir arch near its
        lateral collapse, docs/nonlinear.md). The law says that an open
        point's shear spring restarts from where it re-closes; here the
        restart is applied at every accepted iterate instead of only at the
        converged state. An open point carries nothing either way, so the
        residual and the potential at ``cur`` do not change, the potential
        only loses that step, and the merit still falls monotonically. The
        price: the shear traction of a point that re-closes within the step
        is measured from an iterate, not from the step's start, so the
        elastic shear state (not the statics of collapse) depends on the path
        of the iterates there.
        """
        o = self.problem.shear_restarts & (cur.resp.local.state == OPEN)
        if o.any():
            g = self.history.plastic.copy()
            g[o, 1:] = cur.resp.local.history.plastic[o, 1:]  # δ_s at cur (the law's reset)
            self.history = replace(self.history, plastic=g)

    def solve(self, cur: potential.Trial, mu: float = 0.0) -> np.ndarray:
        """The correction (free rows) of the tangent at ``cur``; raises _StepFailed if singular."""
        problem = self.problem
        rtol = self.opts.krylov_tol if self.rtol is None else self.rtol
        if problem.all(cur.resp.local.state == 0):  # every point sticks: K_t = K_e
            du = self.elastic.solve_to(cur.r, rtol)  # a direct factor ignores rtol
            du[~problem.keep] = 0.0
            return du
        K = problem.tangent(cur.resp, mu)
        du, k_it, self.mode = _solve_tangent(
            K, cur.r, self.M, self.mode, self.opts, self.tangent_solver, rtol
        )
        self.krylov_iterations += k_it
        return du

    def next(self, cur: potential.Trial) -> tuple[np.ndarray | None, potential.Trial | None, str]:
        """(correction, accepted trial, why not): the trial is None when every rung failed."""
        du: np.ndarray | None = None
        why = "the line search found no decrease of the merit"
        for k, mu in enumerate((0.0, *LADDER)):
            if k == 1:
                self.rescued += 1
            try:
                du = self.solve(cur, mu)
            except _StepFailed as exc:  # singular tangent: the next rung is damped
                why = str(exc)
                continue
            nxt = _line_search(self.problem, self.history, cur, du, self.lam, self.opts.line_search)
            if nxt is not None:
                if k:
                    log.debug("   damped correction: open points at μ = %g", mu)
                return du, nxt, why
            why = "the line search found no decrease of the merit"
        return du, None, why


def _solve_tangent(
    K: sp.bsr_matrix,
    r: np.ndarray,
    M: spla.LinearOperator,
    tangent: str,
    opts: NewtonOptions,
    own: LinearSolver | None = None,
    rtol: float | None = None,
) -> tuple[np.ndarray, int, str]:
    rtol = opts.krylov_tol if rtol is None else rtol
    # The back end's own tangent solver (PETSc: always; AMG: in place of the
    # modified tangent, with the same fall-back to LU when it fails).
    lu_fallback = bool(getattr(own, "lu_fallback", False))
    if own is not None and not (lu_fallback and tangent == "full"):
        try:
            own.factorize(K)
            du = own.solve_to(r, rtol)
            return du, int(own.info.get("iterations", 0)), own.name
        except SolverError as exc:
            if not lu_fallback or opts.tangent == "modified":
                raise _StepFailed(f"{own.name} tangent solve failed ({exc})") from exc
            log.debug("%s tangent solve failed (%s); full Newton for the rest of the step",
                      own.name, exc)  # fmt: skip
            tangent = "full"
    if tangent == "modified":
        count = [0]

        def cb(_: Any) -> None:
            count[0] += 1

        du, info = spla.gmres(
            K,
            r,
            M=M,
            rtol=rtol,
            restart=opts.krylov_restart,
            maxiter=-(-opts.krylov_maxiter // opts.krylov_restart),
            callback=cb,
            callback_type="pr_norm",
        )
        if info == 0 and np.all(np.isfinite(du)):
            return du, count[0], "modified"
        if opts.tangent == "modified":
            raise _StepFailed(f"GMRES on the tangent did not converge ({count[0]} iterations)")
        log.debug("GMRES did not converge; full Newton for the rest of the step")
    try:
        # The tangent is structurally symmetric: order on A + Aᵀ (COLAMD, for
        # general unsymmetric matrices, gave several times the fill here).
        lu = spla.splu(K.tocsc(), permc_spec="MMD_AT_PLUS_A")
        with np.errstate(all="ignore"):
            du = lu.solve(r)
    except RuntimeError as exc:  # singular tangent
        raise _StepFailed(f"singular tangent ({exc})") from exc
    if not np.all(np.isfinite(du)):
        raise _StepFailed("singular tangent (non-finite solution)")
    return du, 0, "full"


def _line_search(
    problem: TangentProblem,
    history: History,
    cur: potential.Trial,
    du: np.ndarray,
    lam: float,
    enabled: bool,
) -> potential.Trial | None:
    """The next iterate along ``du``: Armijo on the merit, or the full step when disabled.

    Only the potential of an associative model is a merit the Newton direction
    must decrease. For non-associative joints ½‖r‖² is not: a semismooth Newton
    step that changes the set of slipping and open points may raise it and still
    converge (measured: a softening Mohr–Coulomb column reaches λ = 1 with full
    steps, and stalls at 0.82 when a rise is refused). There a full step is taken
    when no backtracked one lowers ½‖r‖²; the iteration cap still bounds the step.
    """
    if enabled:
        t = potential.line_search(problem, history, lam, cur, du, problem.associative)
        if t is not None or problem.associative:
            return t
    dofs = cur.dofs.copy()
    dofs[problem.rows] += du
    return potential.evaluate(problem, dofs, history, lam, 1.0, problem.associative)


__all__ = ["LADDER", "TangentProblem"]
