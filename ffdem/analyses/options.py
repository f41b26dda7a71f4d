"""Typed options of the analyses: Newton, and the keywords every solve shares.

:func:`ffdem.solve` takes flat keywords for compatibility. The solver's own
keywords are read by :func:`ffdem.solvers.registry.parse_method`; the rest
land here in :func:`parse_analysis_options`, which fills the frozen
:class:`NewtonOptions` and raises :class:`~ffdem.errors.InputError` for an
unknown keyword, naming it and the closest valid one. Iteration caps are
spelled ``maxiter`` in every options class; the keyword spellings that the
docs promised before (``max_iterations``, ``max_it``, ``max_steps``) remain
as aliases (docs/solving.md lists them).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ..errors import InputError
from ..keywords import check_known

#: Newton tangents (:mod:`ffdem.analyses.newton`).
TANGENTS = ("auto", "full", "modified")
#: Schemes for joints with dilation ψ ≠ φ (:mod:`ffdem.analyses.nonassociative`).
NON_ASSOCIATIVE = ("auto", "frozen", "residual")
#: Starts of a load step (:func:`ffdem.analyses.newton._secant`).
PREDICTORS = ("auto", "secant", "none")
#: Values of ``collapse_bound`` (:class:`NewtonOptions`).
COLLAPSE_BOUNDS = ("auto", "limit", "none")
#: Values of ``dynamic_check`` (:class:`NewtonOptions`).
DYNAMIC_CHECKS = ("auto", "explicit", "none")


def _count(name: str, v: Any) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        raise InputError(f"{name} must be a positive integer, got {v!r}")


def _real(v: Any) -> bool:
    """A real number (numpy scalars too), not a bool, a string or a complex."""
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(
        v, (bool, np.bool_)
    )


def _fraction(name: str, v: Any) -> None:
    if not _real(v) or not (0 < v < 1):
        raise InputError(f"{name} must lie in (0, 1), got {v!r}")


def _positive(name: str, v: Any) -> None:
    """A finite positive real (NaN, inf, strings and bools refused)."""
    if not _real(v) or not (np.isfinite(v) and v > 0):
        raise InputError(f"{name} must be a finite positive number, got {v!r}")


def _path_or_none(name: str, v: Any) -> None:
    if v is not None and not isinstance(v, (str, os.PathLike)):
        raise InputError(f"{name} must be a file path (str or os.PathLike), got {v!r}")


@dataclass(frozen=True)
class NewtonOptions:
    """Options of the incremental Newton solve (:mod:`ffdem.analyses.newton`).

    Attributes
    ----------
    tangent : {"auto", "full", "modified"}
    maxiter : int
        Newton iterations per load step (keyword alias ``max_iterations``).
    energy_tol : float or None
        Energy-ratio tolerance (None: the solve's ``tol``).
    line_search : bool
    min_step, max_step : float
        Bounds on Δλ (``max_step`` None: 1 / steps, so ``steps=N`` gives at least N
        steps; increments below ``min_step`` are an InputError before the solve).
    krylov_tol : float
        Tightest relative tolerance of a Newton linear solve, in (0, 1): each
        solve uses the forcing term (ffdem.solvers.krylov), never below this.
    krylov_maxiter, krylov_restart : int
        GMRES iteration cap and restart length.
    checkpoint, resume : path or None
        ``.npz`` written after every converged step / read to continue from.
    callback : callable or None
        ``callback(record, dofs (N, nd), tau (Q, 3))`` after every converged step;
        ``record`` is that step's history dict (``step``, ``load_factor``, ...).
    initial : Result or None
        The result of an earlier nonlinear solve of the same system (staged
        loading).
    progress : bool or None
        Show a tqdm bar over λ; None (default): when stderr is a terminal
        (quiet in tests, pipes and batch jobs). Every converged step, every
        failed one and the collapse bracket being searched are logged at INFO
        either way (logger ``ffdem.analyses.newton``).
    keep_steps : bool
        Keep the Result of every converged step in ``result.steps`` (default
        False), e.g. for ``ffdem.write_pvd(path, model, result.steps)``.
    non_associative : {"auto", "frozen", "residual"}
        Joints with dilation ψ ≠ φ: ``"auto"`` (default) runs Newton on the true
        law and, for a step where that fails, the sequence of associative
        problems with the normal bound frozen, which solves the step or
        certifies the frozen problem's collapse; ``"frozen"`` solves every step
        by that sequence (:mod:`ffdem.analyses.nonassociative`); ``"residual"``
        runs Newton on the true law with ½‖r‖² as merit only (its iteration never
        certifies a collapse; ``dynamic_check`` may still decide its stop).
    collapse_bound : {"auto", "limit", "none"}
        When a load step first fails, bound the collapse by the limit analysis
        (:mod:`ffdem.analyses.collapse_bound`): no equilibrium exists beyond
        its λ_A for any flow rule, so no step is tried past it and the search
        ends within ``min_step`` below it, a collapse certified by the LP.
        ``"auto"`` (default): for models of up to
        :data:`~ffdem.analyses.collapse_bound.AUTO_MAX_BLOCKS` blocks loaded by
        forces; ``"limit"``: at any size; ``"none"``: never.
    predictor : {"auto", "secant", "none"}
        Start of each load step: ``"secant"`` extrapolates the last two
        converged states to the step's λ (kept only where its merit is lower
        than the plain start's); ``"none"`` starts from the last converged
        state; ``"auto"`` (default) is ``"secant"`` except with
        ``tangent="full"``, which keeps the textbook Newton iteration from the
        converged state (docs/nonlinear.md, "Linear solves inside Newton").
    dynamic_check : {"auto", "explicit", "none"}
        When the search ends on failed steps that nothing certifies, relax the
        last converged state dynamically with the load raised 1 % above it
        (:mod:`ffdem.analyses.dynamic_check`): a runaway ends the solve in a
        collapse indicated by dynamic relaxation; where it comes to rest the
        solve goes on from that state (up to twice). ``"auto"`` (default):
        models of up to :data:`~ffdem.analyses.dynamic_check.AUTO_MAX_BLOCKS` blocks;
        ``"explicit"``: at any size; ``"none"``: never.
    """

    tangent: str = "auto"
    maxiter: int = 30
    energy_tol: float | None = None
    line_search: bool = True
    min_step: float = 1e-4
    max_step: float | None = None
    krylov_tol: float = 1e-10
    krylov_maxiter: int = 200
    krylov_restart: int = 50
    checkpoint: Any = None
    resume: Any = None
    callback: Callable[..., Any] | None = None
    initial: Any = None
    progress: bool | None = None
    keep_steps: bool = False
    non_associative: str = "auto"
    predictor: str = "auto"
    collapse_bound: str = "auto"
    dynamic_check: str = "auto"

    def __post_init__(self) -> None:
        if not isinstance(self.tangent, str) or self.tangent not in TANGENTS:
            raise InputError(f"unknown tangent {self.tangent!r}; use one of {TANGENTS}")
        if not isinstance(self.non_associative, str) or self.non_associative not in (
            NON_ASSOCIATIVE
        ):
            raise InputError(
                f"unknown non_associative {self.non_associative!r}; use one of {NON_ASSOCIATIVE}"
            )
        if not isinstance(self.collapse_bound, str) or self.collapse_bound not in (COLLAPSE_BOUNDS):
            raise InputError(
                f"unknown collapse_bound {self.collapse_bound!r}; use one of {COLLAPSE_BOUNDS}"
            )
        if not isinstance(self.dynamic_check, str) or self.dynamic_check not in DYNAMIC_CHECKS:
            raise InputError(
                f"unknown dynamic_check {self.dynamic_check!r}; use one of {DYNAMIC_CHECKS}"
            )
        if not isinstance(self.predictor, str) or self.predictor not in PREDICTORS:
            raise InputError(f"unknown predictor {self.predictor!r}; use one of {PREDICTORS}")
        _count("max_iterations (maxiter)", self.maxiter)
        _count("krylov_maxiter", self.krylov_maxiter)
        _count("krylov_restart", self.krylov_restart)
        if self.callback is not None and not callable(self.callback):
            raise InputError("callback must be callable as callback(record, dofs, tau)")
        _fraction("min_step", self.min_step)
        _fraction("krylov_tol", self.krylov_tol)
        if self.energy_tol is not None:
            _positive("energy_tol", self.energy_tol)
        if self.max_step is not None:
            # max_step ≤ 0 or NaN never advances λ (the step loop would not end).
            _positive("max_step", self.max_step)
            if self.max_step < self.min_step:
                raise InputError(
                    f"max_step = {self.max_step!r} is below min_step = {self.min_step!r}; "
                    "every step would be cut below min_step"
                )
        if not isinstance(self.line_search, (bool, np.bool_)):
            raise InputError(f"line_search must be True or False, got {self.line_search!r}")
        _path_or_none("checkpoint", self.checkpoint)
        _path_or_none("resume", self.resume)
        if self.progress is not None and not isinstance(self.progress, (bool, np.bool_)):
            raise InputError(f"progress must be True, False or None, got {self.progress!r}")
        for name in ("keep_steps",):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise InputError(f"{name} must be True or False, got {getattr(self, name)!r}")

    @property
    def secant(self) -> bool:
        """Whether load steps start from the secant prediction (``predictor``)."""
        if self.predictor == "auto":
            return self.tangent != "full"
        return self.predictor == "secant"

    @classmethod
    def from_keywords(cls, keywords: Mapping[str, Any]) -> NewtonOptions:
        """From :func:`ffdem.solve` keywords (aliases resolved; names checked)."""
        check_known(keywords, NEWTON_KEYWORDS, "Newton options")
        return cls(**{NEWTON_KEYWORDS[k]: v for k, v in keywords.items()})


#: Keyword of :func:`ffdem.solve` → :class:`NewtonOptions` field.
NEWTON_KEYWORDS: dict[str, str] = {
    **{f.name: f.name for f in fields(NewtonOptions)},
    "max_iterations": "maxiter",  # alias: the spelling docs/nonlinear.md promised first
}
#: Keywords every non-explicit solve takes besides the solver's and Newton's.
COMMON_KEYWORDS = ("equilibrium_tol",)
#: The named parameters of :func:`ffdem.solve` itself: never left for this
#: check, but listed and suggested by it (``mehtod=`` → ``method``).
SOLVE_PARAMETERS = ("method", "steps", "tol")


@dataclass(frozen=True)
class AnalysisOptions:
    """What :func:`parse_analysis_options` read.

    Attributes
    ----------
    equilibrium_tol : float
        Relative imbalance accepted on a floating model.
    newton : NewtonOptions
        Used by nonlinear models (checked, then ignored, for elastic ones).
    newton_given : tuple of str
        Newton keywords that were passed (logged as ignored on elastic models).
    """

    equilibrium_tol: float = 1e-6
    newton: NewtonOptions = NewtonOptions()
    newton_given: tuple[str, ...] = ()


def parse_analysis_options(
    keywords: Mapping[str, Any], solver_keywords: frozenset[str] | set[str] = frozenset()
) -> AnalysisOptions:
    """Newton options and ``equilibrium_tol`` from the keywords the solver left.

    Raises
    ------
    InputError
        An unknown keyword (the message names it and the closest valid one,
        among ``solver_keywords`` and :data:`SOLVE_PARAMETERS` too) or a bad value.
    """
    valid = set(NEWTON_KEYWORDS) | set(COMMON_KEYWORDS) | set(solver_keywords)
    check_known(keywords, valid, "solve options", also=SOLVE_PARAMETERS)
    newton_kw = {k: v for k, v in keywords.items() if k in NEWTON_KEYWORDS}
    eq = keywords.get("equilibrium_tol", 1e-6)
    _positive("equilibrium_tol", eq)
    return AnalysisOptions(
        equilibrium_tol=float(eq),
        newton=NewtonOptions.from_keywords(newton_kw),
        newton_given=tuple(sorted(newton_kw)),
    )
