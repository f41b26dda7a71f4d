"""Load-step size control of the incremental Newton solve, and its collapse report.

The control halves a failed load increment, grows an easy one, and keeps the
bracket of the collapse load factor: the last converged λ below, and above
it the lowest λ whose step failed, or whose potential was found unbounded
below (a certified collapse). :meth:`_StepControl.error` turns a stop into
the :class:`~ffdem.errors.ConvergenceError` that says which of the two it was
(docs/nonlinear.md, "Failure is reported, and a collapse is told apart from
a solver failure").
"""

from __future__ import annotations

import logging

import numpy as np

from ..errors import ConvergenceError
from .corrector import _StepFailed
from .result import Result

log = logging.getLogger(__name__)

#: A Newton stop on a failure this close (relative) below the limit analysis's
#: bound still ends in a certified collapse: [λ, λ_A] is a proven bracket either
#: way (equilibrium at λ, none beyond λ_A), and this narrow it says what a search
#: to min_step would (measured on a 92-block jointed slope: Newton's last steps
#: failed 1.2e-4 below λ_A, a solver failure before this rule).
LP_RTOL = 1e-3
#: Widest certified bracket (relative to its upper end) that an undecided step ends
#: (:meth:`_StepControl.undecided_at`): on the hard set's ψ = 0 slope (0.8 %) going
#: on gained 3 % of its width from four more undecided steps; on a wall with two
#: windows (ψ = 0) ending at a 3.2 % bracket gave up half its precision
#: (``python -m experiments.trace_collapse_search CASE --undecided-width W``).
UNDECIDED_WIDTH = 1e-2


class _StepControl:
    """Load-step size control that brackets the collapse load factor.

    A failed step from λ_n to λ is retried with half the increment until the
    increment falls below ``min_step``; an easy step (≤ 4 iterations) lets the
    next one grow by 1.5×, up to ``max_step``. The smallest λ that failed
    is the upper end of the bracket, and the steps after it approach it by
    halving the gap; a failed step whose potential was found unbounded below,
    or the limit analysis's bound (:meth:`bound_at`), certifies a collapse at
    or below its λ.
    """

    def __init__(self, dlam: float, max_step: float, min_step: float) -> None:
        self.dlam = dlam
        self.max_step = max_step
        self.min_step = min_step
        self.lowest_failed = np.inf
        self.lowest_certified = np.inf
        self.last: _StepFailed | None = None
        self.last_certified: _StepFailed | None = None
        #: λ_A of the limit analysis (:mod:`.collapse_bound`): no equilibrium beyond it.
        self.bound = np.inf
        #: Blocks that the LP's mechanism moves (named in a collapse the LP certifies).
        self.bound_blocks: np.ndarray | None = None
        #: Said at the end of a solver-failure message (why the search stopped early).
        self.note = ""
        #: Said after a collapse that Newton's potential certified, where that certificate
        #: holds only in part (softening joints: set by the driver).
        self.caveat = ""
        #: λ of the undecided step (failed, not certified) that ended a search inside
        #: a certified bracket (:meth:`undecided_at`), or None.
        self.undecided: float | None = None
        #: The one probe beyond an undecided stop (:meth:`probe_beyond`): whether the
        #: next step is it, the failed λ it went beyond and why that failed, and the λ
        #: of the probe where it failed undecided too (all said in the error).
        self.probing = False
        self.probed_past: float | None = None
        self.probed_why = ""
        self.probe_failed_at: float | None = None

    @property
    def last_failure(self) -> str:
        """Why the search's last undecided failure failed (that of the step a failed
        probe went beyond, where one did)."""
        if self.probe_failed_at is not None:
            return self.probed_why
        return str(self.last) if self.last is not None else "no progress"

    @property
    def bound_text(self) -> str:
        """The limit analysis's bound as a solver-failure message says it ("" without one)."""
        if not np.isfinite(self.bound):
            return ""
        return f"; the limit analysis bounds the collapse load factor by {self.bound:.6g}"

    @property
    def upper(self) -> float:
        """The upper end of the collapse bracket: the lowest failed or certified λ."""
        return float(min(self.lowest_failed, self.lowest_certified))

    def bound_at(self, lam: float, blocks: np.ndarray | None = None) -> None:
        """No equilibrium exists beyond ``lam`` (the LP's bound): a certified collapse there.

        Steps are then never tried past it, and the search ends within
        ``min_step`` below it (:meth:`bracketed`).
        """
        self.bound = float(lam)
        self.bound_blocks = blocks
        if lam < self.lowest_certified:
            self.lowest_certified = float(lam)
            self.last_certified = None

    def next(self, lam: float) -> float:
        # Above a certified collapse every λ collapses too: bisect below it
        # (:meth:`bracketed` ends the bisection).
        if lam + self.dlam >= self.lowest_certified:
            self.dlam = (self.lowest_certified - lam) / 2
        # Towards the LP's bound the steps at most halve the gap: the collapse may
        # lie anywhere below it (ψ < φ), and a step that overshoots a collapse fails
        # at the cost of its whole iteration budget.
        self.dlam = min(self.dlam, (self.bound - lam) / 2)
        # A λ whose step failed is approached by halving the gap, not tried again
        # at once from the next converged state: near a collapse a failed step
        # costs its whole iteration budget (with ψ = 0, five Newton solves) and a
        # converged one a few iterations. Within min_step of it the search has
        # bracketed the stop to min_step (:meth:`stalled`) and ends.
        if np.isfinite(self.lowest_failed):
            gap = self.lowest_failed - lam
            if gap >= self.min_step and lam + self.dlam >= self.lowest_failed:
                self.dlam = gap / 2
        self.dlam = min(self.dlam, 1.0 - lam, self.max_step)
        return self.dlam

    def stalled(self, lam: float) -> bool:
        """True when a failed λ lies less than ``min_step`` above ``lam``.

        A step to it, or to between, is shorter than ``min_step``: the search ends
        there rather than try the failed λ again (with ψ = 0 the retry cost the
        window wall of the hard set one more failed step, and failed again).
        """
        return bool(self.lowest_failed - lam < self.min_step)

    def probe_beyond(self, lam: float) -> bool:
        """Try once beyond a failed step that stalled the search, where a bound says how far.

        The search has stalled (:meth:`stalled`): a step failed within ``min_step``
        above the converged ``lam``, without a certificate. Where the limit
        analysis (or a certified step) bounds the collapse well above ``lam``
        (more than ``min_step`` and :data:`LP_RTOL`), that failure may be the
        solver's, not the model's: a running-bond wall with a window (ψ = φ) had
        its Newton iterates stuck at a force ratio of 1.085e-6 for 29 iterations 0.2 %
        below the LP's λ, where equilibrium exists. The next step then goes halfway
        to the bound, from ``lam``, and is decided as any other: converged (the
        search goes on), certified (the collapse lies below it), or undecided (the
        search ends there, :meth:`probe_failed`). One probe per search. True when
        it is due (the next step is it).
        """
        top = min(self.bound, self.lowest_certified)
        room = top - lam
        if self.probed_past is not None or not np.isfinite(top) or self.last_certified is not None:
            return False
        if room <= max(self.min_step, LP_RTOL * abs(top)):
            return False
        self.probed_past = self.lowest_failed
        self.probed_why = str(self.last) if self.last is not None else "no progress"
        self.lowest_failed = np.inf  # every failure lies above the converged states
        self.dlam = room / 2
        self.probing = True
        return True

    def probe_failed(self, lam: float, certified: bool) -> bool:
        """True when the failed step to ``lam`` was the probe and is undecided: the search
        ends."""
        was, self.probing = self.probing, False
        if was and not certified:
            self.probe_failed_at = lam
        return was and not certified

    def bracketed(self, lam: float) -> bool:
        """True when a certified collapse lies less than ``min_step`` above ``lam``.

        Steps below a certified λ may all converge, each halving the gap; without
        this test the bisection would go on for ever (the increment never fails,
        so ``min_step`` is never reached by :meth:`failed`).
        """
        return bool(self.lowest_certified - lam < self.min_step)

    def resume(self, lam: float, lam_t: float) -> None:
        """Go on from ``lam_t``, where dynamic relaxation from ``lam`` came to rest
        (:func:`.dynamic_check.resume`): the failures in between were the solver's, so
        they no longer bound the collapse; certified ones and the LP's bound stay, and
        the next increment is ``lam_t − lam`` again."""
        self.lowest_failed = np.inf
        self.last = None
        self.note = ""
        self.undecided = None
        self.probing, self.probed_past, self.probed_why = False, None, ""
        self.probe_failed_at = None
        self.dlam = float(lam_t - lam)

    def soften(self, n_points: int) -> bool:
        """Say, after a collapse that Newton's potential certifies, that ``n_points``
        intact points could still soften (:func:`.potential.softening_points`): the
        certificate then holds only with their residual strengths. True when said."""
        if n_points <= 0:
            return False
        self.caveat = (
            f" ({n_points} intact points with residual strengths below their peak: the "
            "certificate proves no equilibrium in which the points that fail in the step "
            "keep only their residual strength, not that none exists; docs/nonlinear.md, "
            "'Softening joints')"
        )
        return True

    def converged(self, iterations: int) -> None:
        self.probing = False
        # lowest_failed is kept: the steps approach it (:meth:`next`); every failure
        # lies above the converged states, so it stays the bracket's upper end.
        if iterations <= 4:
            self.dlam *= 1.5

    def failed(self, lam_n: float, lam: float, exc: _StepFailed, certified: bool) -> bool:
        """Record a failure; False when the increment fell below ``min_step``."""
        self.lowest_failed = min(self.lowest_failed, lam)
        self.last = exc
        if certified and lam < self.lowest_certified:
            self.lowest_certified = lam
            self.last_certified = exc
        self.dlam = (lam - lam_n) / 2
        return self.dlam >= self.min_step

    def undecided_at(self, lam_n: float, lam: float) -> bool:
        """End the search at a step from ``lam_n`` to ``lam`` that failed without a
        certificate, below a collapse that a failed step certified, once that bracket
        ``[lam_n, certified λ]`` is within :data:`UNDECIDED_WIDTH`; False: go on.

        Such a step says nothing of the collapse, and the bisection below it can
        only raise the bracket's lower end: on the hard set's jointed slope (ψ = 0)
        four undecided steps and one converged one raised it by 3 % of the
        bracket's width, at the cost of more time than the whole converged path.
        """
        if self.last_certified is None or not lam < self.lowest_certified:
            return False
        if self.lowest_certified - lam_n > UNDECIDED_WIDTH * abs(self.lowest_certified):
            return False
        self.undecided = float(lam)
        return True

    def error(self, lam: float, result: Result) -> ConvergenceError:
        """The exception for a solve stopped at the last converged ``lam``."""
        collapse = bool(np.isfinite(self.lowest_certified))
        by_lp = collapse and self.last_certified is None  # only the LP's bound certifies
        near = self.lowest_certified - lam <= LP_RTOL * abs(self.lowest_certified)
        if by_lp and not (self.bracketed(lam) or near):
            # Newton stopped on a failure well below the LP's bound: the collapse is
            # somewhere in between, but the stop itself is a solver failure.
            collapse = False
        # A search ended by a failed probe: the failed step it went beyond stays the
        # lowest failed λ. (A probe that converged leaves that step below the converged
        # states, out of the bracket.)
        past = self.probed_past if self.probe_failed_at is not None else None
        ended_by_probe = past is not None
        hi = self.lowest_certified if collapse else min(self.lowest_failed, past or np.inf)
        bracket = (lam, float(hi))
        exc = self.last_certified if collapse else self.last
        why = str(exc) if exc is not None else "no progress"
        first = self.last_failure if not collapse else why
        blocks = exc.blocks if exc is not None and exc.blocks is not None else None
        blocks = blocks if blocks is not None and len(blocks) else None
        detail = ""
        if blocks is not None:
            shown = ", ".join(str(b) for b in blocks[:10]) + (" ..." if len(blocks) > 10 else "")
            detail = f"; opening joints leave {len(blocks)} block(s) without stiffness [{shown}]"
        if collapse and exc is None:  # the limit analysis's bound certified it
            blocks = self.bound_blocks if self.bound_blocks is not None else None
            moved = ""
            if blocks is not None and len(blocks):
                shown = ", ".join(str(b) for b in blocks[:10]) + (" ..." * (len(blocks) > 10))
                moved = f"; its mechanism moves {len(blocks)} block(s) [{shown}]"
            msg = (
                f"collapse: the load is carried up to λ = {lam:.6g}, and the limit analysis "
                f"(lower-bound LP) finds no equilibrium beyond λ = {hi:.6g}{moved}; the "
                f"collapse load factor lies in [{lam:.6g}, {hi:.6g}]"
            )
        elif collapse:
            msg = (
                f"collapse: the load is carried up to λ = {lam:.6g}, and at λ = {hi:.6g} the "
                f"incremental potential is unbounded below (a mechanism){detail}; the collapse "
                f"load factor lies in [{lam:.6g}, {hi:.6g}]{self.caveat}"
            )
            if self.undecided is not None:
                msg += (
                    f" (the search ended at the step to λ = {self.undecided:.6g}, which "
                    f"failed without deciding)"
                )
        else:
            cut = "" if self.note or ended_by_probe else (
                f", step cut below min_step = {self.min_step:g}")  # fmt: skip
            msg = (
                f"solver failure, not a confirmed collapse: the load could not be carried "
                f"beyond λ = {lam:.6g} (steps to λ = {hi:.6g} failed{cut}; last failure: "
                f"{first}){detail}{self.note}"
            )
            if ended_by_probe:
                msg += (
                    f"; a probe beyond it, to λ = {self.probe_failed_at:.6g}, failed undecided "
                    f"too ({why})"
                )
            msg += self.bound_text
        return ConvergenceError(
            msg + ". The last converged state is in .result",
            result=result,
            collapse=collapse,
            bracket=bracket,
            blocks=blocks,
        )


def goes_on(
    control: _StepControl, associative: bool, lam_n: float, lam: float, certified: bool,
    going_on: bool,
) -> bool:  # fmt: skip
    """Whether the collapse search goes on after the step from ``lam_n`` to ``lam`` failed.

    ``going_on``: the step control's answer (the halved increment is still above
    ``min_step``). A failed probe ends the search; so does, with non-associative
    joints, an undecided step in a narrow certified bracket
    (:meth:`~.step_control._StepControl.undecided_at`); where the increment fell
    below ``min_step`` on an undecided failure a probe beyond it may be due
    (:meth:`~.step_control._StepControl.probe_beyond`).
    """
    if control.probe_failed(lam, certified):
        log.info("the probe to λ = %.6g failed undecided too: the search ends", lam)
        return False
    if not going_on:
        return probe(control, lam_n)
    if not certified and not associative and control.undecided_at(lam_n, lam):
        # Non-associative joints: below a certified collapse an undecided step (the
        # frozen sequence stagnated) ends the search (step_control).
        log.info("step to λ = %.6g undecided below the certified collapse at λ = %.6g: "
                 "the search ends", lam, control.lowest_certified)  # fmt: skip
        return False
    return True


def probe(control: _StepControl, lam_n: float) -> bool:
    """Whether a probe beyond an undecided stop just above ``lam_n`` is due (and say so)."""
    if not control.probe_beyond(lam_n):
        return False
    log.info("step to λ = %.6g failed undecided just above λ = %.6g: probing beyond it, "
             "halfway to the bound", control.probed_past, lam_n)  # fmt: skip
    return True


__all__ = ["_StepControl", "goes_on", "probe"]
