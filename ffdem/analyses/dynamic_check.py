"""A second opinion on a collapse search that ended undecided: dynamic relaxation.

Newton's load steps can fail without a certificate. The common case is a
non-associative model (ψ < φ) at a fold of its frozen-bound iteration: the
frozen problems keep converging, but their normal tractions never reproduce
the bounds, so neither an equilibrium nor a mechanism is found
(docs/nonlinear.md, "Dynamic check of an undecided stop"). The search then
ends as a solver failure with the bracket ``[λ_n, λ_fail]``.

This module asks a method that shares none of Newton's iteration: from Newton's
last converged state (its DOFs and the joints' committed history), the load
factor is raised to ``λ_t = max(λ_fail, λ_n (1 + MARGIN))`` in dynamic
relaxation (the explicit driver's damped central differences with its masses:
physical ones at the explicit default density for rigid blocks, density-scaled
ones for deformable blocks; Cundall's local damping; the same joint law;
:mod:`ffdem.solvers.explicit`) and held. The verdict is

- **runs away**: some block that is not fully supported has moved
  :data:`RUNAWAY` of the model's size since the trial began. Under small
  displacements that is a mechanism, some 10⁴ times the elastic motion of
  these scenes; the solve then ends in a collapse *indicated by dynamic
  relaxation* in ``[λ_n, λ_t]`` (``result.info["certificate"] = "dynamic
  relaxation"``). This is the criterion an explicit-DEM user applies, not a
  bound theorem: a damped dynamic path can overshoot a static equilibrium,
  which the slow ramp and the damping make unlikely, not impossible;
- **stands**: after the ramp, at two measurements in a row, the local
  unbalanced-force ratio (the explicit driver's) is at most
  :data:`STANDS_RATIO` and no block moved more than :data:`STILL` of the
  model's size since the measurement before; a state in equilibrium to that
  ratio then exists at λ_t, so the stop was most likely the solver's: the solve
  goes on from that state (:func:`resume`, :func:`polish`; at most
  :data:`MAX_RESUMES` times), or, where it cannot, the message says so;
- **undecided**: neither within the time-step budget (:func:`step_budget`), or
  the relaxation became non-finite.

The check is skipped (the stop stays a plain solver failure) on models it
cannot follow: bolts, an in-situ stress, an excavation stage, a distributed
problem, or a model whose budget would not cover the ramp and a short hold with
``dynamic_check="auto"`` (more than :data:`AUTO_MAX_BLOCKS` blocks).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..errors import ConvergenceError
from ..solvers.explicit import Diverged, relax
from . import stages
from .explicit import Options, _Relaxation
from .options import NewtonOptions
from .step import _Problem, _State, _StepFailed

log = logging.getLogger(__name__)

#: The trial load lies at least this far (relative) above the last converged λ: a
#: trial just above a fold creeps for a long time before it runs away (the ψ = 0
#: window wall of the hard set: 14,000 steps at 0.05 % above the fold, 6,500 at 0.7 %;
#: ``experiments/psi0_explicit.py``).
MARGIN = 1e-2
#: Largest block motion since the trial began, relative to the model's size
#: (``BlockSystem.length_scale``), that counts as a runaway (2 cm on the 1.9 m window
#: wall, as in ``experiments/psi0_explicit.py``).
RUNAWAY = 1e-2
#: Local unbalanced-force ratio (the explicit driver's) at which a held trial stands.
STANDS_RATIO = 1e-6
#: Largest block motion between two measurements (relative to the model's size) of a
#: trial that stands: 2 µm a chunk on the window wall, where its creep just above the
#: fold moved some 10⁻⁷ m a time step (25 µm a chunk; docs/nonlinear.md).
STILL = 1e-6
#: Time steps of the ramp from λ_n to λ_t (a cosine ramp, as the explicit driver's).
RAMP_STEPS = 4000
#: Time steps between two measurements of the trial.
CHUNK = 250
#: Shortest run a check is worth: the ramp and a hold of 8 measurements.
MIN_STEPS = RAMP_STEPS + 8 * CHUNK
#: Block-steps (blocks × time steps) of a check, ramp included; the hold ends there
#: undecided. About 2 µs each on the hard set's ψ = 0 window wall (8,750 steps of 48
#: blocks, 0.9 s, rigid) and 17 µs with its blocks deformable (6,750 steps, 5.5 s): some
#: 4 s or 34 s at most. A 48-block model may run 41,000 steps, 4.6 times what that
#: wall's runaway took (``python -m experiments.unseen_scenes --only "window wall"``).
MAX_BLOCK_STEPS = 2_000_000
#: Largest model that ``dynamic_check="auto"`` checks: its budget covers MIN_STEPS.
AUTO_MAX_BLOCKS = MAX_BLOCK_STEPS // MIN_STEPS
#: Local damping of the relaxation (Cundall's α, the explicit driver's default).
DAMPING = 0.8
#: Rests that one solve goes on from (:func:`resume`); each costs a relaxation.
MAX_RESUMES = 2


@dataclass(frozen=True)
class DynamicVerdict:
    """What the dynamic relaxation from Newton's last converged state found.

    Attributes
    ----------
    verdict : {"runs away", "stands", "undecided"}
    load_factor : float
        λ_t, the trial load factor.
    steps : int
        Time steps taken (ramp included).
    moved : float, m
        Largest translation of a block not fully supported since the trial began.
    ratio : float
        Local unbalanced-force ratio at the end.
    time : float, s
    dofs : (N nd,) float or None
        Where it came to rest, that state's DOFs (the next step's start,
        :func:`resume`); else None.
    history : History or None
        Where it came to rest, the joint history its path committed; else None.
    """

    verdict: str
    load_factor: float
    steps: int
    moved: float
    ratio: float
    time: float
    dofs: np.ndarray | None = None
    history: Any = None

    def as_dict(self) -> dict[str, Any]:
        """The verdict as a plain dict (``result.info["dynamic_check"]``)."""
        return {
            "verdict": self.verdict,
            "load_factor": self.load_factor,
            "steps": self.steps,
            "moved": self.moved,
            "ratio": self.ratio,
            "time": self.time,
        }


def step_budget(n_blocks: int, mode: str) -> int:
    """Time steps a check of ``n_blocks`` blocks may take: :data:`MAX_BLOCK_STEPS` over
    the blocks, and at least :data:`MIN_STEPS` when forced (``mode="explicit"``, whose
    cost then grows with the model: ``MIN_STEPS`` block-steps a block)."""
    cap = MAX_BLOCK_STEPS // max(int(n_blocks), 1)
    return max(cap, MIN_STEPS) if mode == "explicit" else cap


def why_not(problem: Any, mode: str, staged_stage: bool) -> str | None:
    """Why the check does not apply to this solve, or None where it does.

    Parameters
    ----------
    problem : _Problem
        The Newton solve's problem.
    mode : {"auto", "explicit", "none"}
        The ``dynamic_check`` option.
    staged_stage : bool
        The solve starts an excavation stage (:func:`.stages.starts_stage`).
    """
    model = problem.setup.model
    if mode == "none":
        return "dynamic_check='none'"
    if type(problem) is not _Problem:
        return "a distributed problem"
    if mode == "auto" and model.system.n_blocks > AUTO_MAX_BLOCKS:
        return f"more than {AUTO_MAX_BLOCKS} blocks (dynamic_check='explicit' forces it)"
    if problem.bolts is not None:
        return "bolts"
    if model.initial_stress is not None:
        return "an in-situ stress"
    if staged_stage:
        return "an excavation stage"
    if problem.nd % 6:
        return f"a layout of {problem.nd} DOFs a block"
    return None


class _Trial(_Relaxation):
    """A relaxation from Newton's state at ``lam_n`` with the load ramped to ``lam_t``."""

    def __init__(self, problem: _Problem, state: _State, lam_t: float) -> None:
        keywords = {"damping": DAMPING, "progress": False, "ramp_steps": RAMP_STEPS}
        opts = Options.from_keywords(problem.setup.model, keywords)
        super().__init__(problem.setup, opts, STANDS_RATIO, 1, time.perf_counter())
        self.problem = problem
        self.lam_n, self.lam_t = float(state.lam), float(lam_t)
        # The relaxation's own copy of the DOFs; the history is shared, never written
        # (the joint law returns new arrays).
        self.state.dofs[...] = state.dofs.reshape(self.state.dofs.shape)
        self.forces.history = state.history
        #: Blocks with a free DOF: a fully supported block's motion is prescribed.
        self.free = ~self.constrained.all(axis=1)
        self.start = self.blocks(self.state.dofs)[:, :3].copy()
        self.last = self.start.copy()

    def lam_at(self, step: int) -> float:
        """λ at time step ``step``: a cosine ramp from λ_n to λ_t, then held."""
        f = min(step / RAMP_STEPS, 1.0)
        return self.lam_n + (self.lam_t - self.lam_n) * 0.5 * (1.0 - np.cos(np.pi * f))

    def external(self, step: int) -> np.ndarray:
        """The solve's loads F₀ + λ (F − F₀) at ``step``, (N, nd)."""
        return self.problem.loads(self.lam_at(step)).reshape(-1, self.nd)

    def set_constrained(self, q: np.ndarray, step: int) -> None:
        """Prescribed DOFs at ``step``: q₀ + λ (q − q₀), as Newton's steps move them."""
        p, lam = self.problem, self.lam_at(step)
        presc = (p.q0 + lam * (p.q - p.q0)).reshape(-1, self.nd)
        c = self.constrained
        self.blocks(q)[c] = presc[c]

    def unbalanced(self, q: np.ndarray, step: int) -> np.ndarray:
        """F_ext − F_int at ``step`` in the integrator's rows (the history committed)."""
        F = self.external(step) - self.forces.internal(self.blocks(q), commit=True)
        return F.reshape(-1, 6)

    def advance(self, n: int) -> None:
        """``n`` time steps (raises :class:`~ffdem.solvers.explicit.Diverged`)."""
        relax(self.state, self.unbalanced, self.inv_t, self.inv_r, self.rows_constrained,
              self.dt, self.opts.damping, n, self.set_constrained)  # fmt: skip

    def measure(self) -> tuple[float, float, float]:
        """(largest translation of a free block since the start, m; since the last
        measurement, m; local unbalanced-force ratio)."""
        q = self.blocks(self.state.dofs)
        if not np.all(np.isfinite(q)):
            return np.inf, np.inf, np.inf
        ext = self.external(self.state.step)
        F_int, tau = self.forces.check(q)
        F = ext - F_int
        F[self.constrained] = 0.0
        # The driver's ratios (rigid DOFs per block, further DOFs over the model) of
        # these loads: they read the loads from the set-up and from ``loads``.
        self.setup, self.loads = replace(self.setup, loads=ext), ext
        local, _ = self._ratios(F, tau, 1.0, self.forces.elastic_scale(q))
        x = q[:, :3]
        moved = float(np.linalg.norm((x - self.start)[self.free], axis=1).max(initial=0.0))
        step = float(np.linalg.norm((x - self.last)[self.free], axis=1).max(initial=0.0))
        self.last = x.copy()
        return moved, step, float(local)


def check(problem: _Problem, state: _State, lam_fail: float, mode: str = "auto") -> DynamicVerdict:
    """Relax from Newton's last converged state at λ_t and say what happened.

    Parameters
    ----------
    problem : _Problem
    state : _State
        Newton's last converged state (λ_n, DOFs, committed history); not changed.
    lam_fail : float
        The lowest λ whose step failed; λ_t is the larger of it and λ_n (1 +
        :data:`MARGIN`), at most 1.
    mode : {"auto", "explicit"}
        The ``dynamic_check`` option (the step budget, :func:`step_budget`).

    Returns
    -------
    DynamicVerdict
    """
    t0 = time.perf_counter()
    lam_t = min(max(float(lam_fail), state.lam * (1.0 + MARGIN)), 1.0)
    run = _Trial(problem, state, lam_t)
    size = problem.system.length_scale
    budget = step_budget(problem.system.n_blocks, mode)
    verdict, moved, ratio, still = "undecided", 0.0, np.inf, 0
    with np.errstate(all="ignore"):  # a runaway may overflow before it is measured
        while run.state.step < budget:
            try:
                run.advance(CHUNK)
            except Diverged:  # non-finite: no statement either way
                moved, ratio = np.inf, np.inf
                break
            moved, step, ratio = run.measure()
            if moved > RUNAWAY * size:
                verdict = "runs away"
                break
            held = run.state.step >= RAMP_STEPS
            still = still + 1 if held and ratio <= STANDS_RATIO and step <= STILL * size else 0
            if still >= 2:
                verdict = "stands"
                break
    rest = run.state.dofs.ravel().copy() if verdict == "stands" else None
    out = DynamicVerdict(verdict, lam_t, int(run.state.step), moved, ratio,
                         time.perf_counter() - t0, rest,
                         run.forces.history if rest is not None else None)  # fmt: skip
    log.info("dynamic relaxation at λ = %.6g: %s after %d time steps (%.2f s)", lam_t,
             verdict, out.steps, out.time)  # fmt: skip
    return out


def second_opinion(
    state: _State, err: ConvergenceError, control: Any, v: DynamicVerdict
) -> ConvergenceError:
    """The solve's error after the check ``v`` of its undecided stop ``err`` (Newton's
    last converged ``state``; ``control`` the search's step control, whose last failure
    and bound the messages name): a collapse indicated by dynamic relaxation where the
    relaxation ran away, else ``err`` with what the relaxation found said in its
    message. ``err.result.info["dynamic_check"]`` records the verdict."""
    result = err.result
    if result is not None:
        result.info["dynamic_check"] = v.as_dict()
    lam = state.lam
    how = (
        f"dynamic relaxation from the last converged state (λ = {lam:.6g}) with the load "
        f"raised to λ = {v.load_factor:.6g}"
    )
    if v.verdict == "runs away":
        if result is not None:
            result.info["certificate"] = "dynamic relaxation"
        msg = (
            f"collapse, indicated by dynamic relaxation: Newton carried the load up to "
            f"λ = {lam:.6g} and its steps beyond failed without a certificate (last "
            f"failure: {control.last_failure}); {how} ran away (a block moved {v.moved:.3g} "
            f"m, {100 * RUNAWAY:g} % of the model's size, in {v.steps} time steps); the "
            f"collapse load factor lies in [{lam:.6g}, {v.load_factor:.6g}] (a dynamic "
            f"criterion, not a bound: docs/nonlinear.md){control.bound_text}. The last "
            f"converged state is in .result"
        )
        return ConvergenceError(msg, result=result, collapse=True,
                                bracket=(lam, v.load_factor), blocks=err.blocks)  # fmt: skip
    if v.verdict == "stands":
        note = (
            f"; {how} came to rest (local unbalanced-force ratio {v.ratio:.1e} after "
            f"{v.steps} time steps): a state in equilibrium to that ratio exists there, so "
            f"this stop is most likely the solver's"
        )
    else:
        note = (
            f"; {how} neither came to rest nor ran away in {v.steps} time steps (a block "
            f"moved {v.moved:.3g} m, local unbalanced-force ratio {v.ratio:.1e})"
        )
    text = str(err).replace(". The last converged state is in .result", "")
    return ConvergenceError(text + note + ". The last converged state is in .result",
                            result=result, collapse=False, bracket=err.bracket,
                            blocks=err.blocks)  # fmt: skip


def _checked_stop(problem: _Problem, state: _State, hi: float, opts: NewtonOptions) -> str | None:
    """Why an undecided stop below ``hi`` (the lowest failed λ) is not checked, or None."""
    staged = stages.starts_stage(problem.setup.model, opts.initial)
    why = why_not(problem, opts.dynamic_check, staged)
    if why is None and not (np.isfinite(hi) and hi > state.lam):
        why = "no failed load factor above the last converged one"
    if why is not None:
        log.debug("no dynamic check of the undecided stop: %s", why)
    return why


def resume(
    problem: _Problem, state: _State, control: Any, opts: NewtonOptions, resumed: int
) -> tuple[DynamicVerdict | None, tuple[float, np.ndarray, Any] | None]:
    """At the end of a collapse search: the check's verdict, and where the relaxation came
    to rest the state ``(λ_t, DOFs, history)`` that the solve goes on from (brought to
    its tolerance by a Newton step at λ_t).

    Parameters
    ----------
    problem, state : the Newton solve's problem and last converged state
    control : _StepControl
        The search's step control; told to go on to λ_t (:meth:`resume`) on a rest.
    opts : NewtonOptions
    resumed : int
        Rests already gone on from in this solve; at :data:`MAX_RESUMES` the verdict
        is only reported.

    Returns
    -------
    (DynamicVerdict or None, (float, (N nd,) array, History) or None)
        (None, None) where the stop is no undecided one or is not checked.
    """
    err = control.error(state.lam, None)
    hi = float(err.bracket[1]) if err.bracket is not None else np.nan
    if err.collapse or _checked_stop(problem, state, hi, opts) is not None:
        return None, None
    log.info("the search ended undecided above λ = %.6g: dynamic relaxation from there",
             state.lam)  # fmt: skip
    v = check(problem, state, hi, opts.dynamic_check)
    top = min(control.bound, control.lowest_certified)  # no equilibrium beyond it
    if v.verdict != "stands" or v.dofs is None or resumed >= MAX_RESUMES:
        return v, None
    if not v.load_factor < top:
        return v, None
    log.info("dynamic relaxation came to rest at λ = %.6g: the solve goes on from there",
             v.load_factor)  # fmt: skip
    return v, (v.load_factor, v.dofs, v.history)


def polish(
    problem: _Problem, control: Any, state: _State, rest: tuple[float, np.ndarray, Any],
    verdict: DynamicVerdict, failed: list[dict[str, Any]], step_fn: Any, args: tuple[Any, ...],
) -> tuple[np.ndarray, Any, dict[str, Any]] | None:  # fmt: skip
    """The Newton step at λ_t from the relaxation's state at rest (:func:`resume`).

    Parameters
    ----------
    problem, control, state : the solve's problem, step control and last converged state
    rest : (λ_t, DOFs (N nd,), History)
        Where the relaxation came to rest, and the history its path committed.
    verdict : DynamicVerdict
        Recorded in the step's record (``"dynamic_relaxation"``).
    failed : list of dict
        The solve's failed steps; a failed polish is appended.
    step_fn, args : the solve's step function and its trailing arguments

    Returns
    -------
    (DOFs, JointResponse, record) or None
        The converged step (the step control then goes on from λ_t,
        :meth:`~.step_control._StepControl.resume`), or None where it failed: that
        failure is recorded and said in the stop's message, and the search's bracket
        is left as it was.
    """
    lam_t, dofs, hist = rest
    ts = time.perf_counter()
    try:
        new_dofs, resp, record = step_fn(problem, _State(lam_t, dofs, hist), lam_t, *args)
    except _StepFailed as exc:
        log.info("the state at rest did not converge to tol (%s): the search ends", exc)
        failed.append({"load_factor": lam_t, "time": time.perf_counter() - ts,
                       "certified": False, "why": f"from the state at rest: {exc}"})  # fmt: skip
        control.note += (
            f"; the Newton step at λ = {lam_t:.6g} from where dynamic relaxation came to rest "
            f"failed too ({exc})"
        )
        return None
    control.resume(state.lam, lam_t)
    record["dynamic_relaxation"] = verdict.as_dict()
    return new_dofs, resp, record


def after_undecided_stop(
    state: _State, err: ConvergenceError, control: Any, verdict: DynamicVerdict | None
) -> ConvergenceError:
    """The error of a search that ended undecided (``err``, not a collapse) after the
    check :func:`resume` made of it (``verdict``; None where it did not apply: ``err``
    as it is); the check's time counts as failed-step time (the solve's timings hold it
    already)."""
    if verdict is None:
        return err
    err = second_opinion(state, err, control, verdict)
    if err.result is not None:
        info = err.result.info
        info["failed_step_time"] = info.get("failed_step_time", 0.0) + verdict.time
    return err


__all__ = [
    "DynamicVerdict",
    "after_undecided_stop",
    "check",
    "polish",
    "resume",
    "second_opinion",
    "step_budget",
    "why_not",
]
