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

A backtracking line search halves η while the residual norm does not
decrease. A step that fails (iteration cap, divergence, a singular tangent)
is cut in half and retried; an easy step (≤ 4 iterations) lets the next one
grow by 1.5×. When Δλ falls below ``min_step`` the solve stops with
:class:`~ffdem.errors.ConvergenceError` holding the last converged state:
its λ brackets the collapse load factor of a mechanism to within ``min_step``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components

from ..assembly import gather_point_forces, stiffness_pattern
from ..assembly.joints import JointResponse, joint_response, tangent_stiffness
from ..assembly.nullspace import near_nullspace
from ..errors import ConvergenceError, InputError, MechanismError, SolverError
from ..laws.constitutive import OPEN, SLIP, History, face_rotations
from ..solvers.base import LinearSolver
from ..solvers.registry import Chosen, SolverSpec
from .common import Setup, elastic_springs, finish, point_law
from .options import TANGENTS, NewtonOptions
from .result import Result

log = logging.getLogger(__name__)

#: Newton keywords of :func:`ffdem.solve` and their defaults (the fields of
#: :class:`~ffdem.analyses.options.NewtonOptions`; ``max_iterations`` is the
#: keyword alias of ``maxiter``).
DEFAULTS: dict[str, Any] = {
    ("max_iterations" if f.name == "maxiter" else f.name): f.default for f in fields(NewtonOptions)
}


@dataclass
class _State:
    lam: float
    dofs: np.ndarray
    history: History


class _StepFailed(Exception):
    def __init__(self, why: str, blocks: np.ndarray | None = None) -> None:
        super().__init__(why)
        self.blocks = blocks


class _Problem:
    """Residual and tangent of one model on its block-reduced free DOFs."""

    def __init__(self, setup: Setup) -> None:
        model = setup.model
        self.setup = setup
        self.system = model.system
        self.law = point_law(model)
        self.R = face_rotations(self.system)
        self.pattern = stiffness_pattern(self.system)
        self.red = self.pattern.reduced_blocks(setup.free_mask)
        self.rows = self.red.dofs
        self.keep = self.red.keep.ravel()
        self.F = setup.loads.ravel()
        self.q = setup.prescribed.ravel()
        # A staged solve starts from an earlier state whose loads stay applied:
        # F(λ) = F0 + λ (F − F0), and prescribed DOFs move from their values there.
        self.F0 = np.zeros_like(self.F)
        self.q0 = np.zeros_like(self.q)

    def loads(self, lam: float) -> np.ndarray:
        return self.F0 + lam * (self.F - self.F0)

    def respond(self, dofs: np.ndarray, history: History) -> JointResponse:
        return joint_response(self.system, self.law, dofs.reshape(-1, 6), history, self.R)

    def residual(self, lam: float, resp: JointResponse) -> tuple[np.ndarray, float]:
        """Free residual (rows of the reduced system) and its force reference."""
        f_int = gather_point_forces(self.system, resp.tau).ravel()
        f_ext = self.loads(lam)
        r = (f_ext - f_int)[self.rows]
        r[~self.keep] = 0.0
        ref = max(float(np.linalg.norm(f_ext)), float(np.linalg.norm(f_int)), 1e-300)
        return r, ref

    def tangent(self, resp: JointResponse, stabilise: bool = False) -> sp.bsr_matrix:
        """Consistent tangent; ``stabilise`` gives open points their elastic stiffness.

        Open points have a zero tangent, so a correction can swing far and
        flip many points between open and closed (ping-pong). Their elastic
        stiffness in the tangent only damps the correction; the residual is
        still the true one, so the converged state is unchanged.
        """
        local = resp.local
        if stabilise and np.any(local.state == OPEN):
            C = local.tangent.copy()
            o = local.state == OPEN
            C[o] = 0.0
            C[o, 0, 0] = self.law.kn[o]
            C[o, 1, 1] = self.law.ks[o]
            C[o, 2, 2] = self.law.ks[o]
            local = replace(local, tangent=C)
        return self.red.matrix(tangent_stiffness(self.system, self.law, local, self.R))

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


def _linear_solvers(
    problem: _Problem, chosen: Chosen, krylov_tol: float
) -> tuple[LinearSolver, spla.LinearOperator]:
    """The elastic solver (factored once) and the preconditioner built from it.

    While every point sticks the tangent *is* the elastic stiffness, and the
    elastic solver gives the Newton correction directly.
    """
    model = problem.setup.model
    D = elastic_springs(model)
    K_e = problem.red.matrix(problem.pattern.assemble_elastic(problem.system, D))
    solver = chosen.make(krylov_tol, problem.system, problem.rows)
    if chosen.block_rows:
        B = near_nullspace(problem.system, problem.red.blocks, problem.red.keep)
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
    problem = _Problem(setup)
    n_pts = problem.law.n_points
    timings: dict[str, float] = {"build": time.perf_counter() - t0}
    t = time.perf_counter()
    chosen = spec.choose(problem.red)
    elastic, M = _linear_solvers(problem, chosen, opts.krylov_tol)
    # A solver of its own for the nonsymmetric tangent, where the back end has
    # one (PETSc: GMRES + GAMG whose interpolation is reused); else SciPy below.
    tangent_solver = chosen.make_tangent(opts.krylov_tol, problem.system, problem.rows)
    timings["factor"] = time.perf_counter() - t

    state = _State(0.0, np.zeros(6 * problem.system.n_blocks), History.initial(n_pts))
    if opts.initial is not None:
        state = _initial_state(problem, opts.initial)
    dlam = 1.0 / steps
    step_no = 0
    if opts.resume is not None:
        state, dlam, step_no = _load_checkpoint(Path(opts.resume), n_pts, problem)
        log.info("resumed at λ = %.6g from %s", state.lam, opts.resume)
    max_step = 4.0 / steps if opts.max_step is None else float(opts.max_step)
    history: list[dict[str, Any]] = []
    total_iters = 0
    last_resp = problem.respond(state.dofs, state.history)
    last_failure: _StepFailed | None = None
    timings.setdefault("solve", 0.0)

    while state.lam < 1.0 - 1e-12:
        dlam = min(dlam, 1.0 - state.lam, max_step)
        lam = state.lam + dlam
        ts = time.perf_counter()
        try:
            new_dofs, resp, record = _newton_step(
                problem, state, lam, tol, energy_tol, opts, M, elastic, tangent_solver
            )
        except _StepFailed as exc:
            timings["solve"] += time.perf_counter() - ts  # failed attempts cost time too
            last_failure = exc
            log.info("step to λ = %.6g failed (%s); cutting Δλ to %.3g", lam, exc, dlam / 2)
            dlam /= 2
            if dlam < opts.min_step:
                break
            continue
        timings["solve"] += time.perf_counter() - ts
        step_no += 1
        total_iters += record["iterations"]
        state = _State(lam, new_dofs, resp.local.history)
        last_resp = resp
        record.update(step=step_no, load_factor=lam, time=time.perf_counter() - ts)
        history.append(record)
        log.info(
            "step %d: λ = %.6g in %d iterations (%d slipping, %d open points)",
            step_no,
            lam,
            record["iterations"],
            record["n_slip"],
            record["n_open"],
        )
        if opts.callback is not None:
            opts.callback(record, new_dofs.reshape(-1, 6).copy(), resp.tau.copy())
        if opts.checkpoint is not None:
            _save_checkpoint(Path(opts.checkpoint), state, dlam, step_no)
        if record["iterations"] <= 4:
            dlam *= 1.5

    done = state.lam >= 1.0 - 1e-12
    result = _result(problem, state, last_resp, history, total_iters, timings, t0, chosen, done)
    if not done:
        why = str(last_failure) if last_failure else "no progress"
        if last_failure is not None and last_failure.blocks is not None:
            blocks = last_failure.blocks
            shown = ", ".join(str(b) for b in blocks[:10]) + (" ..." if len(blocks) > 10 else "")
            raise MechanismError(
                f"opening joints leave {len(blocks)} block(s) without stiffness [{shown}] "
                f"beyond λ = {state.lam:.6g}; the last converged state is in .result",
                blocks=blocks,
                result=result,
            )
        raise ConvergenceError(
            f"the load could not be carried beyond λ = {state.lam:.6g} (step cut below "
            f"min_step = {opts.min_step:g}; last failure: {why}); for a mechanism this "
            "λ is the collapse load factor. The last converged state is in .result",
            result=result,
        )
    return result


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
    u = state.dofs.copy()
    pres = ~problem.setup.free_mask
    u[pres] = problem.q0[pres] + lam * (problem.q[pres] - problem.q0[pres])
    resp = problem.respond(u, state.history)
    r, ref = problem.residual(lam, resp)
    residuals = [float(np.linalg.norm(r)) / ref]
    energies: list[float] = []
    e0 = None
    tangent = "full" if opts.tangent == "full" else "modified"
    krylov_iters = 0
    stabilise = False

    def record(it: int) -> dict[str, Any]:
        st = resp.local.state
        return {
            "iterations": it,
            "residuals": residuals,
            "energies": energies,
            "tangent": tangent,
            "krylov_iterations": krylov_iters,
            "n_slip": int(np.sum(st == SLIP)),
            "n_open": int(np.sum(st == OPEN)),
            "stabilised": stabilise,
        }

    if residuals[0] <= tol:  # the increment changes nothing the free DOFs feel
        return u, resp, record(0)
    for it in range(1, opts.maxiter + 1):
        if np.all(resp.local.state == 0):  # every point sticks: K_t = K_e
            du = elastic.solve(r)
            du[~problem.keep] = 0.0
        else:
            # After 3 iterations without halving the residual, damp open points.
            stall = it > 3 and residuals[-1] > 0.5 * residuals[-4]
            stabilise = stabilise or stall
            K = problem.tangent(resp, stabilise)
            try:
                du, k_it, tangent = _solve_tangent(K, r, M, tangent, opts, tangent_solver)
            except _StepFailed:
                detached = problem.detached(resp)
                if len(detached):
                    raise _StepFailed("blocks detached by opening", blocks=detached) from None
                raise
            krylov_iters += k_it
        with np.errstate(all="ignore"):  # a singular tangent's correction may overflow
            if e0 is None:
                # Floor: the energy of this correction against a residual at tol.
                e0 = max(abs(float(du @ r)), tol * ref * float(np.linalg.norm(du)))
            eta, resp, r, ref = _line_search(problem, state, u, du, lam, r, opts.line_search)
            u[problem.rows] += eta * du
            residuals.append(float(np.linalg.norm(r)) / ref)
            # Out-of-balance work left along the correction just taken.
            energies.append(abs(float(eta * du @ r)) / max(e0, 1e-300))
        if not np.isfinite(residuals[-1]):
            raise _StepFailed("non-finite residual")
        log.debug("  iteration %d: force ratio %.3e, energy ratio %.3e, η = %.3g",
                  it, residuals[-1], energies[-1], eta)  # fmt: skip
        if residuals[-1] <= tol and energies[-1] <= energy_tol:
            return u, resp, record(it)
        if it >= 4 and residuals[-1] > 1e3 * residuals[0]:
            break
    detached = problem.detached(resp)
    if len(detached):
        raise _StepFailed("blocks detached by opening", blocks=detached)
    raise _StepFailed(
        f"no convergence in {opts.maxiter} iterations (force ratio {residuals[-1]:.2e})"
    )


def _solve_tangent(
    K: sp.bsr_matrix,
    r: np.ndarray,
    M: spla.LinearOperator,
    tangent: str,
    opts: NewtonOptions,
    petsc: LinearSolver | None = None,
) -> tuple[np.ndarray, int, str]:
    if petsc is not None:
        try:
            petsc.factorize(K)
            du = petsc.solve(r)
        except SolverError as exc:
            raise _StepFailed(f"PETSc tangent solve failed ({exc})") from exc
        return du, int(petsc.info.get("iterations", 0)), "petsc"
    if tangent == "modified":
        count = [0]

        def cb(_: Any) -> None:
            count[0] += 1

        du, info = spla.gmres(
            K,
            r,
            M=M,
            rtol=opts.krylov_tol,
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
    problem: _Problem,
    state: _State,
    u: np.ndarray,
    du: np.ndarray,
    lam: float,
    r0: np.ndarray,
    enabled: bool,
) -> tuple[float, JointResponse, np.ndarray, float]:
    norm0 = float(np.linalg.norm(r0))
    eta = 1.0
    enabled = enabled and norm0 > 0
    best: tuple[float, JointResponse, np.ndarray, float] | None = None
    for _ in range(6 if enabled else 1):
        trial = u.copy()
        trial[problem.rows] += eta * du
        with np.errstate(all="ignore"):  # a singular tangent's step may overflow
            resp = problem.respond(trial, state.history)
            r, ref = problem.residual(lam, resp)
            norm = float(np.linalg.norm(r))
        if best is None or norm < float(np.linalg.norm(best[2])):
            best = (eta, resp, r, ref)
        if norm <= (1.0 - 1e-4 * eta) * norm0:
            break
        eta /= 2
    assert best is not None
    return best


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
) -> Result:
    st = resp.local.state
    applied = problem.loads(state.lam).reshape(-1, 6)
    info = {
        "method": chosen.name,
        "solver": "newton",
        "n_points": problem.law.n_points,
        "point_state": st.copy(),  # compatibility: the same as Result.point_state
        "point_history": state.history,
        "opening": resp.local.opening.copy(),
        "applied_loads": applied,
        **({"auto": chosen.describe()} if chosen.choice is not None else {}),
    }
    return finish(
        problem.setup,
        state.dofs.reshape(-1, 6),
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
    )


def _initial_state(problem: _Problem, initial: Any) -> _State:
    """The state of an earlier :class:`Result` of the same system, as λ = 0 of this solve."""
    if not isinstance(initial, Result) or initial.point_history is None:
        raise InputError("initial must be the Result of an earlier nonlinear solve")
    hist = initial.point_history
    if initial.displacement.shape != (problem.system.n_blocks, 3) or len(hist.failed) != (
        problem.law.n_points
    ):
        raise InputError("initial belongs to a different block system")
    dofs = initial.dofs.ravel().copy()
    assert initial.applied_loads is not None  # set by finish() for every solve
    problem.F0 = np.asarray(initial.applied_loads, dtype=float).ravel().copy()
    problem.q0 = dofs.copy()
    return _State(0.0, dofs, hist)


def _save_checkpoint(path: Path, state: _State, dlam: float, step: int) -> None:
    tmp = path.with_suffix(".tmp.npz")
    np.savez(
        tmp,
        lam=state.lam,
        dofs=state.dofs,
        failed=state.history.failed,
        plastic=state.history.plastic,
        dlam=dlam,
        step=step,
    )
    tmp.replace(path)  # atomic: an interrupted write never replaces a good checkpoint


def _load_checkpoint(path: Path, n_pts: int, problem: _Problem) -> tuple[_State, float, int]:
    try:
        data = np.load(path)
    except OSError as exc:
        raise InputError(f"cannot read checkpoint {path}: {exc}") from exc
    if data["failed"].shape != (n_pts,) or data["dofs"].shape != (6 * problem.system.n_blocks,):
        raise InputError(f"checkpoint {path} belongs to a different model")
    hist = History(failed=data["failed"].astype(bool), plastic=data["plastic"])
    return _State(float(data["lam"]), data["dofs"], hist), float(data["dlam"]), int(data["step"])


__all__ = ["DEFAULTS", "TANGENTS", "NewtonOptions", "solve_nonlinear"]
