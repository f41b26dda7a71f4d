"""Factor of safety by strength reduction: :func:`factor_of_safety`.

The factor of safety F of 3DEC, UDEC and FLAC (Dawson, Roth & Drescher 1999)
is the largest divisor of the joint strengths for which the model still
stands under its full loads (:mod:`ffdem.laws.reduction`: ``tan φ / F``,
``c / F``, ``σ_t / F``, ``ψ_F = min(ψ, φ_F)``, with tan ψ scaled like tan φ
in trials at F < 1 so that associative joints stay associative). The loads are never ramped
to find it: every trial holds all of them and only the strengths change.

A trial is decided by one of two routes:

- ``"limit"``: the lower-bound program (:mod:`.safety_lp`): the model stands
  when the collapse factor λ of its own loads is at least 1. For associative
  joints this is the exact rigid–plastic answer and is monotone in F;
- ``"incremental"``: the Newton solve of :func:`ffdem.solve` from zero to the
  full loads in ``steps``; the model has collapsed only where that solve
  certifies a collapse (``ConvergenceError.collapse``; the dynamic check of an
  undecided stop is off for these trials). Any other solver
  failure is a trial of its own outcome, ``"failed"``, and never a collapse.

The search (:mod:`.safety_search`) brackets the critical F and shrinks the
bracket to ``tol``. ``method="both"`` runs the LP search, then two
incremental trials just below and just above the LP's F (``check``), and
goes on searching incrementally only where they do not bracket it.
docs/safety.md describes the options and how to read the result.
"""

from __future__ import annotations

import copy
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from ..errors import AccuracyWarning, ConvergenceError, InputError, SolverError
from ..geometry.faces import FloatArray
from ..keywords import check_known
from ..laws.reduction import PARTS, check_dilation, check_parts, has_strength, reduced_groups
from ..model import Model, as_index, law_text
from ..solvers.registry import parse_method
from .common import check_common_args
from .limit_solvers import LimitInfeasibleError
from .options import parse_analysis_options
from .safety_lp import lp_trial
from .safety_search import Search, Trial, search
from .static import solve

__all__ = ["METHODS", "SafetyOptions", "SafetyResult", "factor_of_safety"]

#: Routes of :func:`factor_of_safety`.
METHODS = ("limit", "incremental", "both")
#: Flow rules of the LP trials.
FLOWS = ("auto", "associative")


def _real(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(
        v, (bool, np.bool_)
    )


@dataclass(frozen=True)
class SafetyOptions:
    """Options of :func:`factor_of_safety` (every keyword after ``method``).

    Attributes
    ----------
    tol : float
        Relative width of the final bracket, ``(F_collapse − F_stable) /
        F_collapse ≤ tol``, in (0, 0.1]; the factor is the bracket's middle,
        so it is within ``tol / 2`` of the critical F of the route.
    reduce : tuple of str
        Strengths divided by F, from ``("friction", "cohesion", "tension")``
        (default all three; residual strengths follow their peak ones).
    contacts : mask (M,) or int indices, or None
        Contacts whose strengths are reduced (default: all).
    joint_sets : int or sequence of int, or None
        Reduce only the contacts of these joint sets
        (``system.contact_data["joint_set"]`` of :func:`ffdem.cut_blocks`);
        exclusive with ``contacts``.
    start : float
        First F tried (default 1).
    max_trials : int
        Cap on the trials of each route's search (default 40).
    steps : int
        Load steps of each incremental trial (default 10).
    flow : {"auto", "associative"}
        LP trials: ``"auto"`` uses the frozen-normal-force iteration where
        ψ_F < φ_F (approximate, :mod:`ffdem.analyses.safety_lp`);
        ``"associative"`` always the associative program, an upper bound of F
        for ψ < φ.
    solver : {"auto", "clarabel", "highs"}
        Cone solver of the LP trials (:func:`ffdem.limit_analysis`).
    check : float
        ``method="both"``: the incremental trials at ``F_LP (1 ∓ check)``
        (default 0.005).
    dilation : {"auto", "cap"}
        ψ_F of a trial (:mod:`ffdem.laws.reduction`): ``"auto"`` caps ψ at φ_F
        for F ≥ 1 and scales tan ψ with tan φ below 1, so that an associative
        joint stays associative at every F; ``"cap"``: ψ_F = min(ψ, φ_F) at
        every F (3DEC's rule, which makes an associative joint non-associative
        in a trial at F < 1).
    solve_options : dict
        Keywords of :func:`ffdem.solve` for the incremental trials (``method``,
        ``tol``, Newton options; not ``steps``).
    """

    tol: float = 1e-3
    reduce: tuple[str, ...] = PARTS
    contacts: Any = None
    joint_sets: Any = None
    start: float = 1.0
    max_trials: int = 40
    steps: int = 10
    flow: str = "auto"
    solver: str = "auto"
    check: float = 0.005
    dilation: str = "auto"
    solve_options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (_real(self.tol) and 0 < self.tol <= 0.1):
            raise InputError(f"tol must be a number in (0, 0.1], got {self.tol!r}")
        object.__setattr__(self, "reduce", check_parts(self.reduce))
        check_dilation(self.dilation)
        if not (_real(self.start) and np.isfinite(self.start) and self.start > 0):
            raise InputError(f"start must be a finite number > 0, got {self.start!r}")
        for name in ("max_trials", "steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"{name} must be a positive integer, got {v!r}")
        if not isinstance(self.flow, str) or self.flow not in FLOWS:
            raise InputError(f"unknown flow {self.flow!r}; use one of {FLOWS}")
        if not (_real(self.check) and 0 < self.check < 0.5):
            raise InputError(f"check must be a number in (0, 0.5), got {self.check!r}")
        if not isinstance(self.solve_options, dict):
            raise InputError(f"solve_options must be a dict, got {self.solve_options!r}")
        if self.contacts is not None and self.joint_sets is not None:
            raise InputError("give contacts or joint_sets, not both")

    @classmethod
    def from_keywords(cls, keywords: dict[str, Any]) -> SafetyOptions:
        """From the keywords of :func:`factor_of_safety` (unknown names refused)."""
        check_known(keywords, [f.name for f in fields(cls)], "factor_of_safety options")
        return cls(**keywords)


@dataclass(frozen=True, eq=False)
class SafetyResult:
    """The answer of :func:`factor_of_safety`.

    Attributes
    ----------
    factor : float
        The factor of safety F (middle of ``bracket``); ``inf`` when the model
        still stands at F = 100, 0 when it collapses at F = 0.01.
    bracket : (float, float)
        ``(F_stable, F_collapsed)``: the largest F at which a trial stood and
        the smallest at which one collapsed (``inf`` / 0 where none).
    mechanism : (N, 6) float
        Block velocities ``(v, ω)`` of the LP's collapse mechanism at the
        collapsed end of the bracket (largest centroid speed 1); zeros where the
        LP gave none.
    certified : bool
        True when both ends of ``bracket`` were decided: a stable trial and a
        collapsed one (an LP with λ < 1, or an incremental collapse certificate).
    trials : tuple of Trial
        Every trial in order: ``factor``, ``route``, ``outcome``
        (``"stable"``, ``"collapse"``, ``"failed"``), ``load_factor``, ``seconds``.
    timings : dict of str to float, s
        ``limit``, ``incremental`` (sums over their trials) and ``total``.
    method : str
        The route asked for.
    info : dict
        ``reduced`` (strengths), ``contacts_reduced`` (count), ``flow`` (the
        LP's rule), ``lp_solves``, ``tol_met``, ``reason`` (why each search
        stopped), ``mechanism_factor`` (the F of the LP that gave
        ``mechanism``), for ``"both"`` ``limit_factor``, ``limit_bracket``
        (the LP search's) and ``agree``, and for ``"incremental"``
        ``mechanism`` (that LP's λ).
    """

    factor: float
    bracket: tuple[float, float]
    mechanism: FloatArray
    certified: bool
    trials: tuple[Trial, ...]
    timings: dict[str, float]
    method: str
    info: dict[str, Any] = field(default_factory=dict)

    def __repr__(self) -> str:
        lo, hi = self.bracket
        counts = {o: sum(t.outcome == o for t in self.trials) for o in ("stable", "collapse")}
        failed = sum(t.outcome == "failed" for t in self.trials)
        n = int(self.info.get("contacts_reduced", 0))
        lines = [
            f"<SafetyResult: F = {self.factor:.5g} ({self.method}), bracket [{lo:.5g}, {hi:.5g}], "
            + ("certified" if self.certified else "NOT certified"),
            f"  {len(self.trials)} trials: {counts['stable']} stable, {counts['collapse']} "
            f"collapsed, {failed} failed; {self.timings.get('total', 0.0):.3g} s",
            f"  reduced: {', '.join(self.info.get('reduced', ()))} on {n} contact"
            + ("" if n == 1 else "s"),
        ]
        if "flow" in self.info:
            lines.append(f"  LP flow: {self.info['flow']}")
        if "limit_factor" in self.info:
            lines.append(
                f"  LP F = {self.info['limit_factor']:.5g}; incremental check "
                + ("agrees" if self.info.get("agree") else "does NOT agree")
            )
        if not self.info.get("tol_met", True):
            lines.append(f"  tol not met: {self.info.get('reason')}")
        return "\n".join(lines) + ">"


def _selection(model: Model, opts: SafetyOptions) -> np.ndarray:
    """(M,) bool: the contacts to reduce; checked to hold a law with strength."""
    c = model.system.contacts
    m = c.n_contacts
    if opts.joint_sets is not None:
        tags = model.system.contact_data.get("joint_set")
        if tags is None:
            raise InputError(
                "joint_sets: the block system has no contact_data['joint_set'] (it was not "
                "made by ffdem.cut_blocks); select the contacts with contacts= instead"
            )
        sets = np.atleast_1d(np.asarray(opts.joint_sets))
        if sets.size == 0 or sets.ndim != 1 or not np.issubdtype(sets.dtype, np.integer):
            raise InputError(f"joint_sets must be set numbers (ints), got {opts.joint_sets!r}")
        empty = [int(k) for k in sets if not np.any(tags == k)]
        if empty:
            raise InputError(f"joint set {empty[0]} has no contacts (sets present: "
                             f"{sorted(int(k) for k in np.unique(tags))})")  # fmt: skip
        sel = np.isin(tags, sets)
    elif opts.contacts is not None:
        sel = np.zeros(m, dtype=bool)
        sel[as_index(opts.contacts, m, "contact")] = True
    else:
        sel = np.ones(m, dtype=bool)
    if not sel.any():
        raise InputError("the selection of contacts to reduce is empty")
    used = np.unique(model.law_index[sel])
    if not any(has_strength(model.laws[i], opts.reduce) for i in used):
        laws = ", ".join(law_text(model.laws[i]) for i in used)
        raise InputError(
            f"nothing to reduce: the selected contacts have no {'/'.join(opts.reduce)} "
            f"strength (their laws: {laws})"
        )
    return sel


def _check_solve_options(opts: SafetyOptions) -> None:
    """The incremental trials' solve keywords, checked as ffdem.solve will."""
    kw = dict(opts.solve_options)
    if "steps" in kw:
        raise InputError("solve_options: give the load steps as steps=, not in solve_options")
    staged = sorted({"initial", "checkpoint", "resume"} & set(kw))
    if staged:
        raise InputError(
            f"solve_options: {staged} do not apply: every trial is its own solve from zero"
        )
    method, tol = kw.pop("method", "auto"), kw.pop("tol", 1e-8)
    spec, rest = parse_method(method, kw)
    check_common_args(opts.steps, tol)
    if spec.relaxation:
        raise InputError("solve_options: method='explicit' certifies no collapse; use Newton")
    parse_analysis_options(rest, spec.keywords)


class _Reducer:
    """Reduced copies of a model: its own private copy, laws replaced per trial."""

    def __init__(
        self, model: Model, selected: np.ndarray, parts: tuple[str, ...], dilation: str = "auto"
    ) -> None:
        # One deep copy (the block system shared, never copied): the user's model
        # is never touched, whatever a solve does with the arrays of a trial model.
        self.base = copy.deepcopy(model, {id(model.system): model.system})
        self.selected = selected
        self.parts = parts
        self.dilation = dilation

    def at(self, factor: float) -> Model:
        m = copy.copy(self.base)
        m.laws = list(self.base.laws)
        m.law_index = self.base.law_index.copy()
        for idx, law in reduced_groups(
            m.laws, m.law_index, self.selected, factor, self.parts, self.dilation
        ):
            m.set_law(idx, law)
        return m


def _lp_runner(red: _Reducer, opts: SafetyOptions, stats: dict[str, Any]) -> Callable[..., Any]:
    def run(f: float) -> tuple[Trial, Any]:
        t0 = time.perf_counter()
        try:
            t = lp_trial(red.at(f), flow=opts.flow, solver=opts.solver)
        except LimitInfeasibleError as exc:
            # No equilibrium at any λ: the loads held at λ = 1 (water, a dead load,
            # included) cannot be carried with these strengths, a collapse.
            dt = time.perf_counter() - t0
            return Trial(f, "limit", "collapse", 0.0, dt, f"infeasible: {exc}"), None
        except SolverError as exc:  # an LP that failed decides nothing
            dt = time.perf_counter() - t0
            return Trial(f, "limit", "failed", np.nan, dt, f"{type(exc).__name__}: {exc}"), None
        dt = time.perf_counter() - t0
        stats["lp_solves"] += t.lp_solves
        stats["flows"].add(t.flow)
        stats["converged"] &= t.converged
        outcome = "stable" if t.load_factor >= 1.0 else "collapse"
        return Trial(f, "limit", outcome, t.load_factor, dt, t.flow), t.result.mechanism

    return run


def _incremental_runner(red: _Reducer, opts: SafetyOptions) -> Callable[..., Any]:
    # Newton's own certificate only: with the default collapse_bound the limit
    # analysis would certify every collapsed trial, and the incremental route
    # would repeat the LP's answer instead of checking it.
    # Nor the dynamic check of an undecided stop (a dynamic criterion, not a
    # certificate): such a trial stays "failed".
    kw = {"collapse_bound": "none", "dynamic_check": "none", **opts.solve_options}

    def run(f: float) -> tuple[Trial, Any]:
        t0 = time.perf_counter()
        try:
            solve(red.at(f), steps=opts.steps, **kw)
            return Trial(f, "incremental", "stable", 1.0, time.perf_counter() - t0), None
        except ConvergenceError as exc:
            dt = time.perf_counter() - t0
            br, r = exc.bracket, exc.result
            last = np.nan if r is None else float(r.load_factor)
            if exc.collapse:  # certified: the only way a trial collapses
                lam = last if br is None else 0.5 * (br[0] + br[1])
                return Trial(f, "incremental", "collapse", lam, dt, str(exc)), None
            return Trial(f, "incremental", "failed", last, dt, str(exc)), None
        except (SolverError, InputError) as exc:
            # A mechanism, a failed linear solve, or an in-situ stress that the reduced
            # joints cannot hold at the start (the solve refuses it): no statement.
            dt = time.perf_counter() - t0
            return Trial(
                f, "incremental", "failed", np.nan, dt, f"{type(exc).__name__}: {exc}"
            ), None

    return run


def factor_of_safety(model: Model, method: str = "limit", **options: Any) -> SafetyResult:
    """The factor of safety of a model by strength reduction.

    Parameters
    ----------
    model : Model
        Its loads are all held; its Mohr–Coulomb joints are weakened. It is not
        changed (every trial solves a reduced copy).
    method : {"limit", "incremental", "both"}
        ``"limit"``: each trial is the lower-bound program (rigid blocks);
        ``"incremental"``: each trial a Newton solve from zero to the full
        loads; ``"both"``: the LP search, then the incremental check at
        ``F_LP (1 ∓ check)``.
    **options
        :class:`SafetyOptions`: ``tol``, ``reduce``, ``contacts``,
        ``joint_sets``, ``start``, ``max_trials``, ``steps``, ``flow``,
        ``solver``, ``check``, ``solve_options``.

    Returns
    -------
    SafetyResult

    Raises
    ------
    InputError
        Bad arguments, an unknown keyword, a model without loads, an empty
        selection or one with no strength to reduce (every law Elastic or
        NoTension, or zero values of the strengths named in ``reduce``),
        deformable blocks for the LP.
    ConvergenceError
        Solver failures left no stable or no collapsed trial (``collapse`` is
        False: nothing was certified).

    Warns
    -----
    AccuracyWarning
        The search stopped (``max_trials`` or solver failures) before the
        bracket met ``tol``; ``info["reason"]`` says why.
    UserWarning
        ``method="both"``: the incremental trials do not bracket the LP's F.
    """
    t0 = time.perf_counter()
    if not isinstance(model, Model):
        raise InputError(f"model must be a Model, got {type(model).__name__}")
    if not isinstance(method, str) or method not in METHODS:
        raise InputError(f"unknown method {method!r}; use one of {METHODS}")
    opts = SafetyOptions.from_keywords(options)
    if not np.any(model.loads):
        raise InputError("the model has no loads: the factor of safety holds the model's loads")
    if method != "incremental" and model.has_deformable:
        raise InputError(
            f"method={method!r}: the limit analysis is for rigid blocks; this model has "
            "deformable blocks (use method='incremental')"
        )
    if method != "limit":
        _check_solve_options(opts)
    selected = _selection(model, opts)
    red = _Reducer(model, selected, opts.reduce, opts.dilation)
    stats: dict[str, Any] = {"lp_solves": 0, "flows": set(), "converged": True}
    info: dict[str, Any] = {"reduced": opts.reduce, "contacts_reduced": int(selected.sum())}
    timings = {"limit": 0.0, "incremental": 0.0}
    factor: float | None = None
    checked = True
    if method == "incremental":
        s = search(_incremental_runner(red, opts), opts.start, opts.tol, opts.max_trials)
        final = _finish_search(s, "incremental", info)
        mech = _lp_mechanism(red, opts, s, stats)
        if mech is not None and s.hi is not None:
            info["mechanism_factor"] = s.hi.factor
    else:
        s = search(_lp_runner(red, opts, stats), opts.start, opts.tol, opts.max_trials)
        final = _finish_search(s, "limit", info)
        mech = s.hi_extra
        if s.hi is not None:
            info["mechanism_factor"] = s.hi.factor
        if method == "both":
            final, factor, checked = _check(red, opts, s, info)
    trials = tuple(final.trials)
    for t in trials:
        timings[t.route] += t.seconds
    timings["total"] = time.perf_counter() - t0
    if stats["flows"]:
        info["flow"] = "; ".join(sorted(stats["flows"]))
        info["flow_converged"] = stats["converged"]
    info["lp_solves"] = stats["lp_solves"]
    if "mechanism" in stats:
        info["mechanism"] = stats["mechanism"]
    n = model.system.n_blocks
    lo = final.lo.factor if final.lo is not None else 0.0
    hi = final.hi.factor if final.hi is not None else np.inf
    if factor is None:
        factor = 0.5 * (lo + hi) if np.isfinite(hi) and lo > 0 else (np.inf if lo > 0 else 0.0)
    return SafetyResult(
        factor=float(factor),
        bracket=(float(lo), float(hi)),
        mechanism=np.zeros((n, 6)) if mech is None else np.array(mech),
        certified=checked and final.lo is not None and final.hi is not None,
        trials=trials,
        timings=timings,
        method=method,
        info=info,
    )


def _finish_search(s: Search, route: str, info: dict[str, Any], stacklevel: int = 3) -> Search:
    """Raise where failures left no bracket; warn where the bracket misses tol."""
    info.setdefault("reason", {})[route] = s.reason
    info["tol_met"] = s.tol_met
    if s.reason == "solver failures" and (s.lo is None or s.hi is None):
        listing = "; ".join(f"F = {t.factor:.5g}: {t.outcome}" for t in s.trials)
        raise ConvergenceError(
            f"factor_of_safety ({route}): solver failures left no "
            f"{'stable' if s.lo is None else 'collapsed'} trial, so F is not bracketed "
            f"(trials: {listing}); see each trial's note",
            collapse=False,
        )
    if s.lo is not None and s.hi is not None and not s.tol_met:
        warnings.warn(
            f"factor_of_safety ({route}): the search stopped ({s.reason}) with the bracket "
            f"[{s.lo.factor:.6g}, {s.hi.factor:.6g}], wider than tol",
            AccuracyWarning,
            stacklevel=stacklevel,
        )
    return s


def _lp_mechanism(red: _Reducer, opts: SafetyOptions, s: Search, stats: dict[str, Any]) -> Any:
    """The LP's mechanism at the incremental route's collapsed end (one LP), if rigid."""
    if s.hi is None or red.base.has_deformable:
        return None
    try:
        t = lp_trial(red.at(s.hi.factor), flow=opts.flow, solver=opts.solver)
    except SolverError:
        return None
    stats["lp_solves"] += t.lp_solves
    stats["mechanism"] = f"one LP at F = {s.hi.factor:.6g} (λ = {t.load_factor:.4g})"
    return t.result.mechanism


def _check(
    red: _Reducer, opts: SafetyOptions, lp: Search, info: dict[str, Any]
) -> tuple[Search, float | None, bool]:
    """``method="both"``: incremental trials bracketing the LP's F, searched on where not.

    Returns the search whose bracket is reported, the factor where it is the
    LP's, and False where solver failures left the LP's F unchecked.
    """
    if lp.lo is None or lp.hi is None:
        return lp, None, True  # no finite LP factor to check
    f_lp = 0.5 * (lp.lo.factor + lp.hi.factor)
    info["limit_factor"] = f_lp
    info["limit_bracket"] = (lp.lo.factor, lp.hi.factor)
    run = _incremental_runner(red, opts)
    seeds = [run(f_lp * (1.0 - opts.check)), run(f_lp * (1.0 + opts.check))]
    (below, _), (above, _) = seeds
    if below.outcome == "stable" and above.outcome == "collapse":
        info["agree"] = True
        out = Search(trials=lp.trials + [below, above], lo=below, hi=above, reason="tol met")
        out.tol_met = True
        return out, f_lp, True
    inc = search(run, f_lp, opts.tol, opts.max_trials, seeds=seeds)
    info.setdefault("reason", {})["incremental"] = inc.reason
    if inc.lo is None or inc.hi is None:  # failures: the LP's answer, unchecked
        info["agree"] = None
        warnings.warn(
            f"factor_of_safety: the incremental check of the LP's F = {f_lp:.6g} was not "
            f"decided ({inc.reason}); the answer is the LP's and is not certified",
            UserWarning,
            stacklevel=3,
        )
        lp.trials = lp.trials + inc.trials
        return lp, f_lp, False
    agree = inc.lo.factor <= f_lp <= inc.hi.factor
    info["agree"] = agree
    if not agree:
        warnings.warn(
            f"factor_of_safety: the incremental route brackets F in [{inc.lo.factor:.6g}, "
            f"{inc.hi.factor:.6g}], not the LP's F = {f_lp:.6g} within ±{opts.check:g}",
            UserWarning,
            stacklevel=3,
        )
    _finish_search(inc, "incremental", info, stacklevel=4)
    inc.trials = lp.trials + inc.trials
    return inc, None, True
