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


class _StepControl:
    """Load-step size control that brackets the collapse load factor.

    A failed step from λ_n to λ is retried with half the increment until the
    increment falls below ``min_step``; an easy step (≤ 4 iterations) lets the
    next one grow by 1.5×, up to ``max_step``. The smallest λ that failed
    after the last converged one is the upper end of the bracket; a failed
    step whose potential was found unbounded below certifies a collapse at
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

    def next(self, lam: float) -> float:
        # Above a certified collapse every λ collapses too: bisect below it
        # (:meth:`bracketed` ends the bisection).
        if lam + self.dlam >= self.lowest_certified:
            self.dlam = (self.lowest_certified - lam) / 2
        self.dlam = min(self.dlam, 1.0 - lam, self.max_step)
        return self.dlam

    def bracketed(self, lam: float) -> bool:
        """True when a certified collapse lies less than ``min_step`` above ``lam``.

        Steps below a certified λ may all converge, each halving the gap; without
        this test the bisection would go on for ever (the increment never fails,
        so ``min_step`` is never reached by :meth:`failed`).
        """
        return bool(self.lowest_certified - lam < self.min_step)

    def converged(self, iterations: int) -> None:
        self.lowest_failed = np.inf  # the bracket is measured from the last converged state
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

    def error(self, lam: float, result: Result) -> ConvergenceError:
        """The exception for a solve stopped at the last converged ``lam``."""
        collapse = bool(np.isfinite(self.lowest_certified))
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
        if collapse:
            msg = (
                f"collapse: the load is carried up to λ = {lam:.6g}, and at λ = {hi:.6g} the "
                f"incremental potential is unbounded below (a mechanism){detail}; the collapse "
                f"load factor lies in [{lam:.6g}, {hi:.6g}]"
            )
        else:
            msg = (
                f"solver failure, not a confirmed collapse: the load could not be carried "
                f"beyond λ = {lam:.6g} (steps to λ = {hi:.6g} failed, step cut below min_step"
                f" = {self.min_step:g}; last failure: {why}){detail}"
            )
        return ConvergenceError(
            msg + ". The last converged state is in .result",
            result=result,
            collapse=collapse,
            bracket=bracket,
            blocks=blocks,
        )


__all__ = ["_StepControl"]
