"""Exceptions raised by ffdem.

Bad input is an :class:`InputError` (a :class:`ValueError`) whose message names
the offending item. Trouble inside a solver is a :class:`SolverError` (a
:class:`RuntimeError`); where a solve had converged states, ``.result`` keeps
the last of them so that no converged work is lost. An answer that is
returned although it misses the ``tol`` asked for comes with an
:class:`AccuracyWarning` that says what was achieved.
"""

from __future__ import annotations

from typing import Any


class InputError(ValueError):
    """Invalid input: the message names the offending item."""


class SolverError(RuntimeError):
    """A solver could not deliver a trustworthy answer.

    Parameters
    ----------
    message
        What happened.
    result
        The last converged :class:`ffdem.Result`, or ``None`` when there is none.
    """

    def __init__(self, message: str, result: Any = None) -> None:
        super().__init__(message)
        self.result = result


class MechanismError(SolverError):
    """The model (or part of it) can move without deforming any spring.

    ``.blocks`` holds the indices of the blocks involved, where known.
    """

    def __init__(self, message: str, blocks: Any = None, result: Any = None) -> None:
        super().__init__(message, result)
        self.blocks = blocks


class ConvergenceError(SolverError):
    """An iterative or incremental solve stopped before reaching its target.

    Attributes
    ----------
    collapse : bool
        True only when the load factor of ``.result`` is a confirmed collapse:
        the solve found a mechanism (its incremental potential unbounded below
        at the upper end of ``.bracket``, that of the frozen-bound problem, or
        the limit analysis's bound), or, where the search ended undecided,
        dynamic relaxation from the last converged state ran away
        (``.result.info["certificate"]`` says which). False when the solver
        failed there for any other reason: the load factor is then no
        statement about the strength of the model. See ``docs/nonlinear.md``.
    bracket : (float, float) or None
        ``(last converged λ, smallest λ that failed)``, or the relaxation's
        trial λ as the upper end where it ran away; for a collapse, the
        collapse load factor lies in this interval.
    blocks : array of int or None
        Blocks left without stiffness by opening joints, where found.
    """

    def __init__(
        self,
        message: str,
        result: Any = None,
        *,
        collapse: bool = False,
        bracket: tuple[float, float] | None = None,
        blocks: Any = None,
    ) -> None:
        super().__init__(message, result)
        self.collapse = bool(collapse)
        self.bracket = bracket
        self.blocks = blocks


class AccuracyWarning(UserWarning):
    """A solve returned an answer that does not meet the ``tol`` asked for.

    Double precision could not certify ``tol`` on this model (its residual
    floor lies above it, docs/reliability.md); the message names the relative
    residual achieved, the floor, ``tol`` and, where estimated, the relative
    error of the displacements. ``Result.info`` holds the same numbers
    (``residual``, ``residual_floor``, ``tol_met``, ``error_estimate``).
    """
