"""The search on F of :func:`ffdem.factor_of_safety`: a bracket, then a safeguarded secant.

Each trial at a factor F says whether the model with its strengths divided by
F stands under its loads (``"stable"``), has collapsed (``"collapse"``), or
could not be decided (``"failed"``: a solver failure, never counted as a
collapse). Standing is monotone in F (weaker joints never carry more), so the
critical F lies between the largest stable and the smallest collapsed trial.

Where a trial also gives the collapse factor λ of the loads (the LP always; a
collapsed incremental trial its collapse load factor), ``h(F) = 1/λ(F) − 1``
changes sign at the answer, and it is interpolated linearly in F: with every
strength divided by F, 1/λ is exactly linear in F for cohesion alone, for a
block sliding on one plane and for a wedge on two (the limit-equilibrium
ratio ``1/λ = (F · driving − friction) / cohesion``), so one secant step is
exact there. The step is the Illinois variant of regula falsi (the weight of
an end kept twice in a row is halved), kept a little inside the bracket so
that each trial shrinks it (an estimate just outside is moved in), and replaced
by bisection whenever three steps have not halved the bracket, the estimate
falls far outside it, or the values are
missing (λ = 0: a homogeneous program of joints without cohesion; a stable
incremental trial, which only says that λ ≥ 1).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["F_MAX", "F_MIN", "OUTCOMES", "Search", "Trial", "search"]

#: Outcomes of a trial.
OUTCOMES = ("stable", "collapse", "failed")
#: Range of F searched: a model that stands at F_MAX has no finite factor here
#: (it needs little or no joint strength); one that collapses at F_MIN needs
#: more than a hundred times its strengths.
F_MIN, F_MAX = 1e-2, 1e2
#: Largest jump of one bracketing step, as a ratio of F.
GROW = 10.0
#: λ at or below this carries no usable value for the secant (1/λ is huge and
#: set by the first load step of a homogeneous problem, not by the strengths).
LAMBDA_INFO = 1e-3
#: Consecutive failed trials after which the search stops.
MAX_FAILURES = 3


@dataclass(frozen=True)
class Trial:
    """One trial of the search.

    Attributes
    ----------
    factor : float
        The strength reduction factor F tried.
    route : {"limit", "incremental"}
    outcome : {"stable", "collapse", "failed"}
    load_factor : float
        ``"limit"``: the LP's collapse factor λ of the model's loads with the
        reduced strengths (``inf`` when unbounded). ``"incremental"``: 1 when
        the solve reached the full loads, the collapse load factor (middle of
        the solve's bracket) for a collapse, the last converged λ for a failure.
    seconds : float
        Wall time of the trial.
    note : str
        The flow rule of an LP trial, or the solver's message.
    """

    factor: float
    route: str
    outcome: str
    load_factor: float
    seconds: float = 0.0
    note: str = ""

    @property
    def h(self) -> float | None:
        """``1/λ − 1`` (−1 for an unbounded λ) where λ is informative, else None."""
        lam = self.load_factor
        if self.outcome == "failed" or not lam > LAMBDA_INFO:
            return None
        if self.route == "incremental" and self.outcome == "stable":
            return None  # only λ ≥ 1 is known
        return 1.0 / lam - 1.0


@dataclass
class Search:
    """Where a search ended: its bracket, every trial, and why it stopped.

    ``lo`` is the stable trial of largest F, ``hi`` the collapsed trial of
    smallest F (None where none was found); ``lo_extra`` and ``hi_extra`` are
    what ``run`` returned beside those trials (the LP's mechanism).
    """

    trials: list[Trial] = field(default_factory=list)
    lo: Trial | None = None
    hi: Trial | None = None
    lo_extra: Any = None
    hi_extra: Any = None
    reason: str = ""
    tol_met: bool = False

    def add(self, t: Trial, extra: Any) -> None:
        self.trials.append(t)
        if t.outcome == "stable" and (self.lo is None or t.factor > self.lo.factor):
            self.lo, self.lo_extra = t, extra
        elif t.outcome == "collapse" and (self.hi is None or t.factor < self.hi.factor):
            self.hi, self.hi_extra = t, extra

    def width_met(self, tol: float) -> bool:
        return (
            self.lo is not None
            and self.hi is not None
            and self.hi.factor - self.lo.factor <= tol * self.hi.factor
        )


Run = Callable[[float], tuple[Trial, Any]]


def search(
    run: Run,
    start: float,
    tol: float,
    max_trials: int,
    seeds: list[tuple[Trial, Any]] = (),  # type: ignore[assignment]
) -> Search:
    """Bracket the critical F from ``start`` (or from ``seeds``), then shrink the bracket.

    Parameters
    ----------
    run : callable ``F -> (Trial, extra)``
    start : float
        First F tried when no seed decided anything.
    tol : float
        Stop when ``F_collapse − F_stable ≤ tol · F_collapse``.
    max_trials : int
        Cap on the trials run here (the seeds not counted).
    seeds : list of (Trial, extra)
        Trials already run (the incremental check of ``method="both"``).

    Returns
    -------
    Search
        ``reason`` is ``"tol met"``, ``"max trials"``, ``"no collapse up to F = …"``,
        ``"collapse down to F = …"`` or ``"solver failures"``.
    """
    s = Search()
    for t, extra in seeds:
        s.add(t, extra)
    budget = max_trials + len(s.trials)
    if s.lo is None and s.hi is None:
        if seeds:
            s.reason = "solver failures"
            return s
        s.add(*run(start))
    if not _bracket(s, run, tol, budget):
        return s
    _refine(s, run, tol, budget)
    return s


def _bracket(s: Search, run: Run, tol: float, budget: int) -> bool:
    """Step up or down from the decided trials until a stable and a collapsed one exist."""
    failures = 0
    while s.lo is None or s.hi is None:
        if len(s.trials) >= budget:
            s.reason = "max trials"
            return False
        last = s.trials[-1]
        base = s.lo if s.lo is not None else s.hi
        if last.outcome == "failed":
            failures += 1
            if base is None or failures >= MAX_FAILURES:
                s.reason = "solver failures"
                return False
            f = math.sqrt(base.factor * last.factor)  # halfway (in log F) back to the decided side
        elif s.hi is None:  # every decided trial stood: weaken further
            assert s.lo is not None
            if s.lo.factor >= F_MAX:
                s.reason = f"no collapse up to F = {F_MAX:g}"
                return False
            failures, f = 0, min(_step_up(s.lo, tol), F_MAX)
        else:  # every decided trial collapsed: strengthen
            if s.hi.factor <= F_MIN:
                s.reason = f"collapse down to F = {F_MIN:g}"
                return False
            failures, f = 0, max(_step_down(s.hi, tol), F_MIN)
        s.add(*run(f))
    return True


def _step_up(lo: Trial, tol: float) -> float:
    """Next F above a stable trial: 1/λ ∝ F (just past its root), else twice F."""
    h = lo.h
    if h is None or h <= -1.0:
        return 2.0 * lo.factor
    guess = lo.factor / (1.0 + h) * (1.0 + 0.5 * tol)
    return min(max(guess, lo.factor * (1.0 + tol)), GROW * lo.factor)


def _step_down(hi: Trial, tol: float) -> float:
    """Next F below a collapsed trial: 1/λ ∝ F (just short of its root), else half F."""
    h = hi.h
    if h is None:
        return 0.5 * hi.factor
    guess = hi.factor / (1.0 + h) * (1.0 - 0.5 * tol)
    return max(min(guess, hi.factor * (1.0 - tol)), hi.factor / GROW)


def _refine(s: Search, run: Run, tol: float, budget: int) -> None:
    """Shrink the bracket to ``tol`` by the Illinois secant of h(F), or by bisection."""
    weight = {"lo": 1.0, "hi": 1.0}
    kept: list[str] = []
    widths: list[float] = []
    failures = 0
    failed_at: float | None = None
    last_kind = ""
    while True:
        assert s.lo is not None and s.hi is not None
        lo, hi = s.lo.factor, s.hi.factor
        if s.width_met(tol):
            s.reason, s.tol_met = "tol met", True
            return
        if len(s.trials) >= budget:
            s.reason = "max trials"
            return
        widths.append(hi - lo)
        slow = len(widths) >= 4 and widths[-1] > 0.5 * widths[-4]
        est, kind = (None, "") if (slow or failed_at is not None) else _estimate(s, weight)
        if kind == "one-sided" and last_kind == "one-sided":
            est = None  # λ ∝ 1/F from one end is rough (friction): never twice in a row
        margin = 0.0 if kind == "one-sided" else 0.1 * (hi - lo)
        if failed_at is not None:  # moved off the failed point just below
            f = failed_at
        elif est is None or not lo - margin < est < hi + margin:
            f = 0.5 * (lo + hi)  # no estimate, or one outside the bracket
            widths.clear()
            kind = "bisection"
        else:
            d = min(0.25 * (hi - lo), 0.4 * tol * hi)
            f = min(max(est, lo + d), hi - d)
        f = _away_from_failures(
            f, [t.factor for t in s.trials if t.outcome == "failed"], lo, hi, tol
        )
        last_kind = kind
        t, extra = run(f)
        s.add(t, extra)
        if t.outcome == "failed":
            failures += 1
            failed_at = f
            if failures >= MAX_FAILURES:
                s.reason = "solver failures"
                return
            continue
        failures, failed_at = 0, None
        side = "hi" if t.outcome == "stable" else "lo"  # the end that was kept
        kept.append(side)
        if len(kept) >= 2 and kept[-1] == kept[-2]:
            weight[side] *= 0.5
        else:
            weight = {"lo": 1.0, "hi": 1.0}


def _away_from_failures(f: float, failed: list[float], lo: float, hi: float, tol: float) -> float:
    """``f``, or, where a trial failed within ``tol / 4`` of it, the middle of the largest gap
    between the bracket's ends and the failed trials inside it (none is tried twice)."""
    inside = sorted(p for p in failed if lo < p < hi)
    if not any(abs(p - f) <= 0.25 * tol * hi for p in inside):
        return f
    ends = [lo, *inside, hi]
    k = int(np.argmax(np.diff(ends)))
    return 0.5 * (ends[k] + ends[k + 1])


def _estimate(s: Search, weight: dict[str, float]) -> tuple[float | None, str]:
    """Root of h and how it was found: regula falsi between the ends (``"two-sided"``),
    else the secant of the two informative trials nearest the bracket (``"secant"``),
    else 1/λ ∝ F from one end (``"one-sided"``)."""
    assert s.lo is not None and s.hi is not None
    hl, hh = s.lo.h, s.hi.h
    if hl is not None and hh is not None:
        hl, hh = hl * weight["lo"], hh * weight["hi"]
        if not hl <= 0 < hh:
            return None, ""
        return s.lo.factor + (s.hi.factor - s.lo.factor) * (-hl) / (hh - hl), "two-sided"
    mid = 0.5 * (s.lo.factor + s.hi.factor)
    known = sorted((t for t in s.trials if t.h is not None), key=lambda t: abs(t.factor - mid))
    if len(known) >= 2 and known[0].factor != known[1].factor:
        a, b = known[0], known[1]
        ha, hb = a.h, b.h
        assert ha is not None and hb is not None
        if ha != hb:
            return a.factor - ha * (b.factor - a.factor) / (hb - ha), "secant"
    if hh is not None:
        return s.hi.factor / (1.0 + hh), "one-sided"
    if hl is not None and hl > -1.0:
        return s.lo.factor / (1.0 + hl), "one-sided"
    return None, ""
