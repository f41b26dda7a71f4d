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

import numpy as np

from ..errors import ConvergenceError
from .corrector import _StepFailed
from .result import Result

#: A Newton stop on a failure this close (relative) below the limit analysis's
#: bound still ends in a certified collapse: [λ, λ_A] is a proven bracket either
#: way (equilibrium at λ, none beyond λ_A), and this narrow it says what a search
#: to min_step would (measured on a 92-block jointed slope: Newton's last steps
#: failed 1.2e-4 below λ_A, a solver failure before this rule).
LP_RTOL = 1e-3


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
        #: λ of the undecided step (failed, not certified) that ended a search inside
        #: a certified bracket (:meth:`undecided_at`), or None.
        self.undecided: float | None = None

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

    def bracketed(self, lam: float) -> bool:
        """True when a certified collapse lies less than ``min_step`` above ``lam``.

        Steps below a certified λ may all converge, each halving the gap; without
        this test the bisection would go on for ever (the increment never fails,
        so ``min_step`` is never reached by :meth:`failed`).
        """
        return bool(self.lowest_certified - lam < self.min_step)

    def converged(self, iterations: int) -> None:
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

    def undecided_at(self, lam: float) -> bool:
        """End the search at a step to ``lam`` that failed without a certificate, below a
        collapse that a failed step certified; False (go on) where there is none.

        Such a step says nothing of the collapse, and the bisection below it can
        only raise the bracket's lower end: on the hard set's jointed slope (ψ = 0)
        four undecided steps and one converged one raised it by 3 % of the
        bracket's width, at the cost of more time than the whole converged path.
        """
        if self.last_certified is None or not lam < self.lowest_certified:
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
        hi = self.lowest_certified if collapse else self.lowest_failed
        bracket = (lam, float(hi))
        exc = self.last_certified if collapse else self.last
        why = str(exc) if exc is not None else "no progress"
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
                f"load factor lies in [{lam:.6g}, {hi:.6g}]"
            )
            if self.undecided is not None:
                msg += (
                    f" (the search ended at the step to λ = {self.undecided:.6g}, which "
                    f"failed without deciding)"
                )
        else:
            cut = "" if self.note else f", step cut below min_step = {self.min_step:g}"
            msg = (
                f"solver failure, not a confirmed collapse: the load could not be carried "
                f"beyond λ = {lam:.6g} (steps to λ = {hi:.6g} failed{cut}; last failure: "
                f"{why}){detail}{self.note}"
            )
            if np.isfinite(self.bound):
                msg += f"; the limit analysis bounds the collapse load factor by {self.bound:.6g}"
        return ConvergenceError(
            msg + ". The last converged state is in .result",
            result=result,
            collapse=collapse,
            bracket=bracket,
            blocks=blocks,
        )


__all__ = ["_StepControl"]
