"""Incremental Newton solve for models with Mohr–Coulomb or no-tension joints.

The load factor λ scales the external loads and the prescribed displacements.
Each load step from λ_n to λ_n + Δλ is solved by Newton iterations on the
free DOFs:

    r(u) = λ F_ext − F_int(u),        K_t Δu = r,        u ← u + η Δu,

with F_int and the consistent tangent K_t from the joint constitutive
function (:mod:`ffdem.laws.constitutive`) evaluated from the history of the
last converged step, so a step can be retried from a clean state.

Convergence needs both (defaults in :data:`DEFAULTS`):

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
from), ``callback(step, dofs (N, 6), tau (Q, 3))`` called after every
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
retried; an easy step (≤ 4 iterations) lets the next one grow by 1.5×
(:class:`_StepControl`). When Δλ falls below ``min_step`` the solve raises
:class:`~ffdem.errors.ConvergenceError` holding the last converged state and
the bracket ``(λ_lo, λ_hi)``; ``collapse`` is True only when a failed step's
potential was found unbounded below (a mechanism), see docs/nonlinear.md.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components

from ..assembly import stiffness_pattern
from ..assembly.constraints import identity_rows
from ..assembly.joints import (
    JointResponse,
    elastic_face_D,
    tangent_stiffness,
    tangent_update,
)
from ..errors import InputError
from ..laws.constitutive import OPEN, SLIP, History, face_rotations, tangent_to_global
from ..solvers.base import LinearSolver
from ..solvers.krylov import forcing_term
from ..solvers.registry import Chosen, SolverSpec
from . import checkpoint, potential
from .common import Setup, elastic_springs, finish, point_law
from .corrector import LADDER, _Corrector, _StepFailed
from .dofs import block_solver, engine_dofs, initial_dofs, with_kind_fields
from .options import TANGENTS, NewtonOptions
from .progress import StepProgress
from .result import Result
from .step_control import _StepControl

log = logging.getLogger(__name__)

#: Newton keywords of :func:`ffdem.solve` and their defaults (the fields of
#: :class:`~ffdem.analyses.options.NewtonOptions`; ``max_iterations`` is the
#: keyword alias of ``maxiter``).
DEFAULTS: dict[str, Any] = {
    ("max_iterations" if f.name == "maxiter" else f.name): f.default for f in fields(NewtonOptions)
}


#: Largest number of free DOFs for which a failed step factors the regularised
#: tangent (twice) to look for a collapse mechanism; above it only the step's
#: own directions are tested (docs/nonlinear.md, "Known limits").
MAX_CANDIDATE_DOFS = 60_000


@dataclass
class _State:
    lam: float
    dofs: np.ndarray
    history: History
    #: Predicted DOFs (6N,) at the step's λ to start Newton from, or None: the
    #: start is ``dofs`` with the prescribed DOFs moved (see :func:`_secant`).
    guess: np.ndarray | None = None


class _Problem:
    """Residual and tangent of one model on its block-reduced free DOFs."""

    def __init__(self, setup: Setup) -> None:
        model = setup.model
        self.setup = setup
        self.system = model.system
        self.law = point_law(model)
        self.R = face_rotations(self.system)
        self.pattern = stiffness_pattern(self.system)
        #: The DOF arrays on the model's layout (:mod:`.dofs`): 6 DOFs a block for
        #: rigid blocks, more for other kinds; the driver never asks which.
        self.dofs = engine_dofs(setup)
        self.layout = self.dofs.layout
        self.nd = self.dofs.nd
        self.free_mask = self.dofs.free_mask
        self.red = self.pattern.reduced_blocks(self.free_mask)
        self.rows = self.red.dofs
        self.keep = self.red.keep.ravel()
        self.F = self.dofs.loads.ravel()
        self.q = self.dofs.prescribed.ravel()
        # A staged solve starts from an earlier state whose loads stay applied:
        # F(λ) = F0 + λ (F − F0), and prescribed DOFs move from their values there.
        self.F0 = np.zeros_like(self.F)
        self.q0 = np.zeros_like(self.q)
        # ... and so do its load dyads and traction couples (the stress read-outs).
        self.D = model.load_dyads
        self.C = model.load_couples
        self.D0 = np.zeros_like(self.D)
        self.C0 = np.zeros_like(self.C)
        # ψ = φ everywhere: the step has a convex potential to search on.
        self.associative = potential.is_associative(self.law)
        # No-tension points: unlimited friction while closed, none once open.
        self.shear_restarts = self.law.tension_limited & ~self.law.shear_limited
        self._D: np.ndarray | None = None
        #: The reduced elastic K of the linear solvers (set by :func:`_linear_solvers`):
        #: tangents are formed from it (:meth:`_updated`); None: assembled in full.
        self.K_e: sp.bsr_matrix | None = None
        self._slot_map: np.ndarray | None = None

    def loads(self, lam: float) -> np.ndarray:
        return self.F0 + lam * (self.F - self.F0)

    def respond(self, dofs: np.ndarray, history: History) -> JointResponse:
        q = dofs.reshape(-1, self.nd)
        return self.layout.joint_response(self.system, self.law, q, history, self.R)

    def relative(self, dofs: np.ndarray) -> np.ndarray:
        """Relative displacement (Q, 3) at the contact points for DOFs (nd N,)."""
        return self.layout.relative_displacement(self.system, dofs.reshape(-1, self.nd))

    def block_energy(self, dofs: np.ndarray) -> float:
        """The blocks' own strain energy ½ qᵀ K_b q, J (0 for rigid blocks)."""
        if self.layout.rigid:
            return 0.0
        q = dofs.reshape(-1, self.nd)
        return 0.5 * float(np.sum(q * self.layout.block_force(self.system, q)))

    def residual(self, lam: float, resp: JointResponse) -> tuple[np.ndarray, float]:
        """Free residual (rows of the reduced system) and its force reference."""
        f_int = self.layout.internal_force(self.system, resp).ravel()
        f_ext = self.loads(lam)
        r = (f_ext - f_int)[self.rows]
        r[~self.keep] = 0.0
        ref = max(float(np.linalg.norm(f_ext)), float(np.linalg.norm(f_int)), 1e-300)
        return r, ref

    def tangent(
        self, resp: JointResponse, mu: float = 0.0, regularise: float = 0.0
    ) -> sp.bsr_matrix:
        """Consistent tangent, optionally with elastic stiffness put back.

        Parameters
        ----------
        resp : JointResponse
        mu : float
            Share of their elastic stiffness given to the open points, which
            have none in the consistent tangent (``0``: the consistent tangent;
            see :class:`~.corrector._Corrector`).
        regularise : float
            When positive, every point gets this share of its elastic stiffness
            added instead (for :meth:`mechanism_candidate`).

        Only the tangent changes; the residual stays the true one, so the
        converged state does not depend on these choices.
        """
        local = resp.local
        k = np.stack([self.law.kn, self.law.ks, self.law.ks], axis=1)
        diag = (slice(None), [0, 1, 2], [0, 1, 2])
        if regularise > 0.0:
            C = local.tangent.copy()
            C[diag] += regularise * k
            local = replace(local, tangent=C)
        elif mu > 0.0 and np.any(local.state == OPEN):
            o = local.state == OPEN
            D = np.zeros((int(o.sum()), 3, 3))
            D[diag] = mu * k[o]
            C = local.tangent.copy()
            C[o] = D
            local = replace(local, tangent=C)
        if not self.layout.rigid:  # the layout's kernels, per-point tangents
            Ct = tangent_to_global(self.system, local.tangent, self.R)
            return self.red.matrix(self.layout.assemble(self.system, Ct, per_point=True))
        if self._D is None:  # the elastic springs, kept across tangents
            self._D = elastic_face_D(self.system, self.law)
        if self.K_e is not None:  # K_e plus the change at the inelastic contacts
            return self._updated(*tangent_update(self.system, self.law, local, self.R, self._D))
        K = tangent_stiffness(self.system, self.law, local, self.R, D=self._D)
        return self.red.matrix(K)

    def _updated(self, idx: np.ndarray, dK: np.ndarray) -> sp.bsr_matrix:
        """The reduced elastic K with the contact matrices ``dK`` (k, 12, 12) added.

        Equals ``red.matrix`` of the assembled tangent to rounding: the sticking
        contacts' blocks are K_e's, and the rows and columns of constrained DOFs
        are made identity rows again, as ``red.matrix`` does. Assembling every
        contact again cost about a V-cycle per tangent on the seed cube at 35³.
        """
        assert self.K_e is not None
        data = self.K_e.data.copy()
        if len(idx):
            red = self.red
            if self._slot_map is None:  # full-pattern block → reduced block (−1: dropped)
                self._slot_map = np.full(self.pattern.nnzb, -1, dtype=np.int64)
                self._slot_map[red.take] = np.arange(len(red.take))
            slots = self.pattern.slots[idx]
            for x in range(2):
                for y in range(2):
                    at = self._slot_map[slots[:, 2 * x + y]]
                    ok = at >= 0
                    np.add.at(data, at[ok], dK[ok, 6 * x : 6 * x + 6, 6 * y : 6 * y + 6])
            if not red.keep.all():  # constrained DOFs: identity rows, as red.matrix makes
                data = identity_rows(data, red.indptr, red.indices, red.diag, red.keep,
                                     overwrite=True)  # fmt: skip
        return self.red.with_data(data)

    def detached(self, resp: JointResponse) -> np.ndarray:
        """Blocks of groups held by no closed point and no support (fully open)."""
        c = self.system.contacts
        n = self.system.n_blocks
        closed = np.bincount(c.qp_face, resp.local.state != OPEN, c.n_contacts) > 0
        pairs = c.pairs[closed]
        g = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        n_comp, labels = connected_components(g, directed=False)
        held = np.zeros(n_comp, dtype=bool)
        held[labels[self.setup.plan.constrained.any(axis=1)]] = True
        if not held.any():  # a floating model: its largest group is the reference
            held[np.bincount(labels).argmax()] = True
        return np.flatnonzero(~held[labels])

    def mechanism_candidate(self, resp: JointResponse, r: np.ndarray) -> np.ndarray | None:
        """A direction dominated by the null space of the consistent tangent.

        Every point gets 10⁻⁸ of its elastic stiffness added, so the correction
        ``(K_t + ε K_e)⁻¹ r`` is large along any motion the closed and sliding
        points do not resist (a hinge rotation, a dilating slip): the collapse
        mechanism, when the step failed because the load exceeds collapse.
        """
        try:
            lu = spla.splu(self.tangent(resp, regularise=1e-8).tocsc(), permc_spec="MMD_AT_PLUS_A")
            with np.errstate(all="ignore"):
                d = lu.solve(r)
        except RuntimeError:
            return None
        return d if np.all(np.isfinite(d)) else None


def _linear_solvers(
    problem: _Problem, chosen: Chosen, krylov_tol: float
) -> tuple[LinearSolver, spla.LinearOperator]:
    """The elastic solver (factored once) and the preconditioner built from it.

    While every point sticks the tangent *is* the elastic stiffness, and the
    elastic solver gives the Newton correction directly.
    """
    model = problem.setup.model
    D = elastic_springs(model)
    if problem.layout.rigid:
        K_e = problem.red.matrix(problem.pattern.assemble_elastic(problem.system, D))
        problem.K_e = K_e  # the tangents start from it (an AMG solver keeps it anyway)
    else:
        K_e = problem.red.matrix(problem.layout.assemble(problem.system, D))
    solver = block_solver(chosen.make(krylov_tol, problem.system, problem.rows), problem.nd)
    if chosen.block_rows:
        B = problem.layout.near_nullspace(problem.system, problem.red.blocks, problem.red.keep)
        solver.factorize(K_e, near_nullspace=B)
    else:
        solver.factorize(K_e.tocsr())
    return solver, solver.preconditioner(K_e.shape[0])


def solve_nonlinear(
    setup: Setup, spec: SolverSpec, steps: int, tol: float, opts: NewtonOptions, t0: float
) -> Result:
    """Incremental Newton solve of a model with nonlinear joints (see module docstring).

    ``spec`` names the linear solver (``"auto"`` estimates the factor cost as
    for an elastic model); its elastic factor preconditions the tangent.
    """
    energy_tol = tol if opts.energy_tol is None else float(opts.energy_tol)
    # A bad checkpoint path fails now, not after the first converged step.
    ck_path = None if opts.checkpoint is None else checkpoint.check_path(opts.checkpoint)
    problem = _Problem(setup)
    n_pts = problem.law.n_points
    timings: dict[str, float] = {"build": time.perf_counter() - t0}
    t = time.perf_counter()
    chosen = spec.choose(problem.red)
    elastic, M = _linear_solvers(problem, chosen, opts.krylov_tol)
    # A solver of its own for the nonsymmetric tangent, where the back end has
    # one (PETSc: GMRES + GAMG whose interpolation is reused); else SciPy below.
    tangent_solver = (
        chosen.make_tangent(opts.krylov_tol, problem.system, problem.rows, elastic=elastic)
        if problem.layout.rigid
        else None  # SciPy's GMRES on the elastic preconditioner, LU as the fall-back
    )
    timings["factor"] = time.perf_counter() - t

    state = _State(0.0, np.zeros(problem.nd * problem.system.n_blocks), History.initial(n_pts))
    if opts.initial is not None:
        state = _initial_state(problem, opts.initial)
    # The converged state before `state` (λ, DOFs), for the secant predictor; None
    # at the start, after a resume from a checkpoint without it, and after a failure.
    prev: tuple[float, np.ndarray] | None = None
    dlam = 1.0 / steps
    step_no = 0
    lowest_certified = np.inf
    fp = checkpoint.fingerprint(setup.model, problem.dofs.loads, (problem.F0, problem.q0))
    if opts.resume is not None:  # validated against this model (analyses/checkpoint.py)
        cp = checkpoint.load(opts.resume, fp, state.dofs.size, n_pts)
        state = _State(cp.lam, cp.dofs, History(failed=cp.failed, plastic=cp.plastic))
        dlam, step_no, lowest_certified = cp.dlam, cp.step, cp.lowest_certified
        prev = None if cp.prev_dofs is None else (cp.prev_lam, cp.prev_dofs)
        log.info("resumed at λ = %.6g from %s", state.lam, opts.resume)
    max_step = 4.0 / steps if opts.max_step is None else float(opts.max_step)
    history: list[dict[str, Any]] = []
    total_iters = 0
    last_resp: JointResponse | None = None  # that of `state` (evaluated at the end if none)
    timings.setdefault("solve", 0.0)

    control = _StepControl(dlam, max_step, opts.min_step)
    control.lowest_certified = lowest_certified
    progress = StepProgress(log, opts.progress, state.lam)
    kept: list[Result] = []  # keep_steps=True: the Result of every converged step
    backend = {"backend": elastic.name}
    if tangent_solver is not None:
        backend["tangent_backend"] = tangent_solver.name
    step_fn = _newton_step
    if not problem.associative and opts.non_associative != "residual":
        from . import nonassociative  # ψ ≠ φ: a sequence of associative problems

        step_fn = (
            nonassociative.frozen_step
            if opts.non_associative == "frozen"
            else nonassociative.true_first_step
        )
    while state.lam < 1.0 - 1e-12:
        if control.bracketed(state.lam):
            break  # a certified collapse within min_step above: bisecting on cannot end
        lam = state.lam + control.next(state.lam)
        ts = time.perf_counter()
        try:
            new_dofs, resp, record = step_fn(
                problem,
                replace(state, guess=_secant(problem, prev, state, lam) if opts.secant else None),
                lam, tol, energy_tol, opts, M, elastic, tangent_solver,
            )  # fmt: skip
        except _StepFailed as exc:
            timings["solve"] += time.perf_counter() - ts  # failed attempts cost time too
            # A frozen-bound step fails on its own (associative) problem: certify that one.
            certified = _certify(getattr(exc, "problem", problem), state, lam, exc)
            log.info("step to λ = %.6g failed (%s%s)", lam, exc, "; Π unbounded" * certified)
            if not control.failed(state.lam, lam, exc, certified):
                break
            prev = None  # the retry starts plainly: the secant led to a failure
            continue
        timings["solve"] += time.perf_counter() - ts
        step_no += 1
        total_iters += record["iterations"]
        prev = (state.lam, state.dofs)
        state = _State(lam, new_dofs, resp.local.history)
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
            cp = checkpoint.Checkpoint(state.lam, state.dofs, state.history.failed,
                                       state.history.plastic, control.dlam, step_no,
                                       control.lowest_certified, *prev)  # fmt: skip
            checkpoint.save(ck_path, cp, fp)

    progress.close()
    done = state.lam >= 1.0 - 1e-12
    if last_resp is None:  # no step converged: the response of the starting state
        last_resp = problem.respond(state.dofs, state.history)
    result = _result(problem, state, last_resp, history, total_iters, timings, t0, chosen, done,
                     backend, tuple(kept))  # fmt: skip
    if not done:
        err = control.error(state.lam, result)
        if step_fn is not _newton_step:
            err = nonassociative.label(err)
        raise err
    return result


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
    return u if np.all(np.isfinite(u)) else None


def _certify(problem: _Problem, state: _State, lam: float, exc: _StepFailed) -> bool:
    """True when the failed step's potential is unbounded below along its direction."""
    if not problem.associative:
        return False
    u = state.dofs.copy()
    pres = ~problem.free_mask
    u[pres] = problem.q0[pres] + lam * (problem.q[pres] - problem.q0[pres])
    length = problem.system.length_scale
    return any(
        potential.unbounded_along(
            problem, state.history, lam, u, np.where(problem.keep, d, 0.0), length, True
        )
        for d in exc.directions
    )


def _start(
    problem: _Problem, state: _State, lam: float, tol: float
) -> tuple[potential.Trial, potential.Trial]:
    """(plain start, start): the committed DOFs with the prescribed ones at ``lam``,
    and the secant prediction ``state.guess`` instead where its merit is lower.

    A prediction whose force ratio is already within ``tol`` ends the step at
    once (no iterate could improve on it), and the plain start is not evaluated.
    """
    u = state.dofs.copy()
    pres = ~problem.free_mask
    u[pres] = problem.q0[pres] + lam * (problem.q[pres] - problem.q0[pres])
    use_pot = problem.associative
    pred = None
    if state.guess is not None:
        g = state.guess.copy()
        g[pres] = u[pres]
        pred = potential.evaluate(problem, g, state.history, lam, 1.0, use_pot)
        if float(np.linalg.norm(pred.r)) <= tol * pred.ref:
            log.debug("  secant predictor taken (force ratio within tol)")
            return pred, pred
    plain = potential.evaluate(problem, u, state.history, lam, 1.0, use_pot)
    if pred is None:
        return plain, plain
    better = np.isfinite(pred.merit) and pred.merit < plain.merit
    log.debug("  secant predictor %s (merit %.3e vs %.3e)", "taken" if better else "refused",
              pred.merit, plain.merit)  # fmt: skip
    return plain, (pred if better else plain)


def _newton_step(
    problem: _Problem,
    state: _State,
    lam: float,
    tol: float,
    energy_tol: float,
    opts: NewtonOptions,
    M: spla.LinearOperator,
    elastic: LinearSolver,
    tangent_solver: LinearSolver | None = None,
) -> tuple[np.ndarray, JointResponse, dict[str, Any]]:
    """Newton iterations from ``state`` to load factor ``lam`` (see the module docstring)."""
    use_pot = problem.associative
    start, cur = _start(problem, state, lam, tol)
    residuals = [float(np.linalg.norm(cur.r)) / cur.ref]
    # The divergence test below measures from the plain start (a predicted start's
    # residual may be orders of magnitude lower than what the step has to remove).
    r_plain = float(np.linalg.norm(start.r)) / start.ref
    energies: list[float] = []
    e0 = None
    corr = _Corrector(problem, state.history, lam, opts, M, elastic, tangent_solver)
    if cur is not start:
        corr.reopen(cur)  # the predicted start is an accepted iterate too

    def record(it: int) -> dict[str, Any]:
        st = cur.resp.local.state
        return {
            "iterations": it,
            "residuals": residuals,
            "energies": energies,
            "tangent": corr.mode,
            "krylov_iterations": corr.krylov_iterations,
            "n_slip": int(np.sum(st == SLIP)),
            "n_open": int(np.sum(st == OPEN)),
            "stabilised": corr.rescued,
        }

    def failure(why: str, du: np.ndarray | None = None) -> _StepFailed:
        # Where the step went, for the collapse certificate: the last correction
        # and the step's whole motion (iterates running away along a mechanism
        # are dominated by it), and the regularised-tangent directions at the
        # last iterate and at the step's start (see mechanism_candidate).
        # Non-associative joints have no potential to certify with, and on large
        # models two sparse LUs per failed step cost more than the solve: skip them.
        tests = problem.associative and len(problem.rows) <= MAX_CANDIDATE_DOFS
        return _StepFailed(
            why,
            blocks=problem.detached(cur.resp),
            directions=(
                du,
                cur.dofs[problem.rows] - start.dofs[problem.rows],
                problem.mechanism_candidate(cur.resp, cur.r) if tests else None,
                problem.mechanism_candidate(start.resp, start.r) if tests else None,
            ),
        )

    if residuals[0] <= tol:  # the increment changes nothing the free DOFs feel
        return cur.dofs, cur.resp, record(0)
    du: np.ndarray | None = None
    for it in range(1, opts.maxiter + 1):
        corr.rtol = forcing_term(residuals, corr.rtol, tol, opts.krylov_tol)
        du, nxt, why = corr.next(cur)
        if nxt is None:
            raise failure(why, du)
        assert du is not None  # a trial always comes with its correction
        with np.errstate(all="ignore"):  # a near-singular tangent's correction may be huge
            if e0 is None:
                # Floor: the energy of this correction against a residual at tol.
                e0 = max(abs(float(du @ cur.r)), tol * cur.ref * float(np.linalg.norm(du)))
            # Out-of-balance work left along the correction just taken.
            energies.append(abs(float(nxt.eta * du @ nxt.r)) / max(e0, 1e-300))
        cur = nxt
        corr.reopen(cur)
        residuals.append(float(np.linalg.norm(cur.r)) / cur.ref)
        if not np.isfinite(residuals[-1]):
            raise _StepFailed("non-finite residual")
        log.debug("  iteration %d: force ratio %.3e, energy ratio %.3e, η = %.3g",
                  it, residuals[-1], energies[-1], cur.eta)  # fmt: skip
        if residuals[-1] <= tol and energies[-1] <= energy_tol:
            return cur.dofs, cur.resp, record(it)
        if not use_pot and it >= 4 and residuals[-1] > 1e3 * max(residuals[0], r_plain):
            break
    raise failure(
        f"no convergence in {opts.maxiter} iterations (force ratio {residuals[-1]:.2e})",
        du,
    )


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
    backend: dict[str, str],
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
    return res if problem.layout.rigid else with_kind_fields(problem.setup.model, res, dofs)


def _initial_state(problem: _Problem, initial: Any) -> _State:
    """The state of an earlier :class:`Result` of the same system, as λ = 0 of this solve."""
    if not isinstance(initial, Result) or initial.point_history is None:
        raise InputError("initial must be the Result of an earlier nonlinear solve")
    hist = initial.point_history
    if initial.displacement.shape != (problem.system.n_blocks, 3) or len(hist.failed) != (
        problem.law.n_points
    ):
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


__all__ = ["DEFAULTS", "LADDER", "TANGENTS", "NewtonOptions", "solve_nonlinear"]
