"""The hard set: stable scenes loaded from zero and staged, and certified collapses.

Every scene is a *family* of blocks, joint laws and supports with two loads:
its weight (gravity) and a lateral load (a body force ``k g`` along +x, in
units of the weight). Its collapse factor ``k_c`` (the weight held, the
lateral load growing) comes from a closed form or from the lower-bound LP
:func:`ffdem.limit_analysis`. Each case solves the family in one of four
ways, by :func:`ffdem.validation.scenes.incremental` with default settings:

- **from zero** (stable): weight and ``f k_c`` lateral in *one* load vector,
  ramped from the unstressed state (every c = 0 joint starts at the apex of
  its Mohr–Coulomb cone). With c = 0 every load is proportional, so the LP of
  that vector stands for every multiple (unbounded) and the solve must carry
  it, λ = 1. ``f = 0``: the weight alone;
- **staged** (stable): the weight first (dead), then ``f k_c`` lateral (live)
  to λ = 1; the LP of the live load is ``1 / f`` (``k_A / (f k_c)`` for the ψ = 0
  slope's rows, whose k_c is the non-associative LP's and k_A the associative one);
- **push-over** (collapse): the weight, then the lateral load scaled to
  ``1.25 k_c``, so that the collapse lies inside the ramp; the solve must stop
  with a *certified* collapse (``ConvergenceError.collapse``, its certificate in
  the report's column: a runaway of the dynamic check counts) whose bracket
  contains the LP value within 1e-3 (ψ = φ). For ψ = 0 the reference is the
  collapse bracket measured by dynamic relaxation where there is one (the
  jointed slope and the window wall, see "ψ = 0 references" below), and
  Newton's bracket must overlap it within 1e-3; elsewhere it must lie inside
  the LP bracket ``[non-associative LP, associative LP]`` within 1e-3;
- **step end** (collapse): the same with the live load at ``2 k_c`` in 10
  steps, so that the collapse falls on the end of step 5 (λ = 0.5).

Families (c = 0 and no tension throughout):

1. **Jointed slope**: a 10 m high, 2 m deep prism whose face rises at about
   40° (section (0, 0), (10, 0), (10, 3), (4, 8), (0, 8) m), cut by
   ``ffdem.cut_blocks`` into 92 blocks by three joint sets (dip 80° into the
   slope every 2 m, bedding 10° out of it every 1 m, vertical joints every
   1 m); Mohr–Coulomb φ = 40° (ψ = φ or 0), blocks with centroids below 1 m
   fixed, lateral load towards the face. ``k_c`` by the LP (0.511); with
   ψ = 0 measured by dynamic relaxation in [0.475, 0.4825], and its stable rows
   at ``f k_c`` with k_c the non-associative LP's 0.492 (0.9 of it, 0.443, lies
   below the 0.475 at which the staged slope stood).
2. **Running-bond wall with a window**: ``ffdem.masonry.wall`` of 10 courses
   of four 0.4 × 0.2 × 0.1 m bricks (1.6 × 1.0 m) on a fixed base block,
   φ = 35° (ψ = φ or 0), with a 0.3 × 0.4 m window (x 0.45–0.75 m, z 0.3–0.7 m,
   off the half-brick grid: 48 blocks, slivers 5 cm long beside the window).
   In-plane push-over; ``k_c`` by the LP (0.689; non-associative LP 0.602; with
   ψ = 0 measured by dynamic relaxation in [0.634, 0.636]).
   With a 0.4 m window on the grid (x 0.6–1.0 m) one brick of the course above
   spans the window and rests on nothing, held by the shear of its two head
   joints alone. With ψ = φ slip there dilates against the neighbours and the
   associative LP carries the weight; with ψ = 0 slip makes no normal force,
   and the non-associative LP carries none of it: a collapse at λ = 0.
3. **Column of ten 1 × 1 × 0.1 m slabs on a 10° incline** (gravity tilted by
   β = 10°, the base slab fixed), φ = 30°. Every joint carries the same
   shear-to-normal ratio, and the column is as wide as it is high, so it
   slides before it topples: Coulomb's ``k_c = cos β tan φ − sin β`` (0.395)
   for ψ = φ and ψ = 0 alike (one sliding plane: equilibrium fixes its normal
   force). Under its weight alone it stands by friction (tan β < tan φ).
4. **Slender column**: four 0.3 m cubes (b/H = 1/4) on the 10° incline,
   φ = 40°. It topples about the downhill edge of its base before any joint
   slides: ``k_c = (b/H) cos β − sin β`` (0.0726; sliding would need 0.653).
5. **Semicircular arch of 24 voussoirs** (R = 1 m, depth 0.5 m, abutments
   fixed), φ = 35°, at 1.01 and 0.99 times its minimum thickness ``t_min``
   (the LP bisection of this arch and law, :func:`arch_min_thickness`).
   Above, the thrust line of the self-weight fits and the arch stands for
   every multiple of its weight; below, it carries none of it (LP λ = 0).
   Lateral ``k_c`` of the thick arch by the LP.
6. **The 43-block running-bond wall** ``ffdem.masonry.wall(4, 10)`` (default
   0.24 × 0.115 × 0.07 m bricks, ρ = 2000 kg/m³, kn = 10¹⁰, ks = 4·10⁹ Pa/m,
   φ = 35°, ψ = φ or 0) in an in-plane push-over; ``k_c`` by the LP.
7. **A wall of 0.3 m bricks with a lintel brick on nothing**: 8 courses of five
   0.3 × 0.15 × 0.1 m bricks, φ = 32°, a 0.4 × 0.4 m window (x 0.55–0.95 m)
   wider than a brick, so the lintel brick at x 0.6–0.9 m hangs by its head
   joints. Found by ``experiments/unseen_scenes.py`` (a scene none of Newton's
   rules was tuned on): with ψ = φ the push-over stopped 0.2 % below the LP,
   a solver failure where equilibrium exists, until the probe beyond an
   undecided stop (docs/nonlinear.md, "Bounded effort in failed steps"). With
   ψ = 0 the lintel brick falls under its weight (as the on-grid window of
   family 2).
8. **Family 6's wall pushed out of its plane** (+y): it rocks as one about the
   far edge of its bed joint on the base, ``k_c = b / H`` = 0.115 / 0.28 =
   0.410714 (closed form; the LP gives it to 2e-10), for ψ = φ and ψ = 0.

**ψ = 0 references.** The associative LP bounds every collapse from above, for
any ψ ≤ φ. The non-associative LP (the frozen-normal-bound iteration of
:func:`ffdem.limit_analysis`) is no bound: it is exact where statics fix the
normal forces (one sliding plane, the columns here), elsewhere an estimate
on either side (docs/limit_analysis.md). For the slope and the window wall the
collapse was therefore measured by a method that shares none of Newton's
code: dynamic relaxation (``experiments/psi0_explicit.py``; the explicit
driver's integrator and the same joint law) along the hard set's load path,
the weight relaxed, the lateral load raised in relaxed stages, then held at
trial values. A trial *stood* when it relaxed to equilibrium (or its creep
decayed), and *ran away* when its displacement grew on without decaying. The
slope stood at k = 0.475 and ran away at 0.4825 (at 0.48 it crept on, ever
more slowly, for the 100 s simulated: undecided); the non-associative LP, 0.492,
and its whole band 0.491–0.496 lie above loads that ran away. The wall stood
at 0.634 and ran away at 0.636 (the non-associative LP, 0.602, lies below loads
that stood). These brackets are the rows' references, and Newton's certified
bracket passes when it overlaps one within 1e-3: its lower end is an
equilibrium (the scene stood there), its upper end the frozen-bound problem's
certificate, which is not a proof for the true joints (docs/nonlinear.md). The
LP columns are still shown.

*Deformable* variants make every free block a constant-strain block
(``Model.set_deformable(E=20 GPa, ν=0.25)``); the supports stay rigid. The LP
is that of the rigid blocks: with associative joints the collapse load of
elastic–perfectly plastic joints does not depend on the elastic stiffnesses.

Run ``python -m ffdem.validation.hardset --out DIR`` (``--quick``: a few cases
at coarse size), or the whole report with ``python -m
ffdem.validation.hardcases``, which adds this set as a section.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

import ffdem

from .hardset_scenes import (
    Family,
    jointed_slope,
    lintel_wall,
    near_min_arch,
    out_of_plane_wall,
    slender_column,
    sliding_column,
    wall_4_10,
    window_wall,
)
from .scenes import Scene, _json, _rel, incremental, limit

log = logging.getLogger(__name__)
#: Accuracy of a certified bracket against the LP (relative).
BRACKET_TOL = 1e-3
#: Stable cases carry this fraction of the collapse lateral load.
STABLE_FRACTION = 0.5
#: Push-overs ramp the live load to this multiple of its collapse value.
PUSHOVER = 1.25
#: The reference kind of a ψ = 0 push-over whose collapse was measured (hardset_scenes).
MEASURED = "dynamic relaxation: stood, ran away"


@dataclass(frozen=True)
class Case:
    """One solve of a family.

    ``mode``: ``"zero"`` (weight and ``fraction × k_c`` lateral from zero),
    ``"staged"`` (the weight, then ``fraction × k_c`` lateral), ``"pushover"``
    (the weight, then the lateral load to 1.25 k_c) or ``"step-end"`` (to
    2 k_c in 10 steps: the collapse at λ = 0.5). ``expect`` is ``"stable"``
    (the solve must reach λ = 1) or ``"collapse"`` (a certified collapse at
    the reference); by default stable for the first two modes.
    """

    name: str
    family: Callable[[], Family]
    mode: str
    fraction: float = STABLE_FRACTION
    expect: str = ""
    steps: int = 10

    @property
    def expected(self) -> str:
        return self.expect or ("stable" if self.mode in ("zero", "staged") else "collapse")


def cases(quick: bool = False) -> list[Case]:
    """The hard set (``quick``: three small cases that today's Newton solves)."""
    if quick:
        return [
            Case("slender column, toppling push-over", slender_column, "pushover"),
            Case(
                "3-slab column, sliding push-over, ψ = 0",
                lambda: sliding_column(0.0, 3),
                "pushover",
            ),
            Case("3-slab column, weight from zero", lambda: sliding_column(30.0, 3), "zero", 0.0),
        ]
    slope, slope0 = jointed_slope, lambda: jointed_slope(0.0)
    slope_def = lambda: jointed_slope(40.0, True)  # noqa: E731
    ww, ww0, ww_def = window_wall, lambda: window_wall(0.0), lambda: window_wall(35.0, True)
    grid0 = lambda: window_wall(0.0, window=(0.6, 1.0))  # noqa: E731
    col, col0 = sliding_column, lambda: sliding_column(0.0)
    thin, thin_def = slender_column, lambda: slender_column(True)
    above, below = lambda: near_min_arch(1.01), lambda: near_min_arch(0.99)
    above_def = lambda: near_min_arch(1.01, deformable=True)  # noqa: E731
    return [
        Case("jointed slope, k = ½ k_c, from zero", slope, "zero"),
        Case("jointed slope, k = ½ k_c, staged", slope, "staged"),
        Case("jointed slope, push-over, ψ = φ = 40°", slope, "pushover"),
        Case("jointed slope, push-over, ψ = 0", slope0, "pushover"),
        # Near the ψ = 0 collapse from the apex: Newton alone failed its first step
        # here (docs/nonlinear.md, "Dynamic check of an undecided stop").
        Case("jointed slope, ψ = 0, k = 0.9 k_c, from zero", slope0, "zero", 0.9),
        Case("jointed slope, ψ = 0, k = 0.9 k_c, staged", slope0, "staged", 0.9),
        Case("jointed slope, collapse on a step end (live 2 k_c)", slope, "step-end"),
        Case("jointed slope, deformable, k = ½ k_c, from zero", slope_def, "zero"),
        Case("window wall, weight from zero", ww, "zero", 0.0),
        Case("window wall, k = ½ k_c, from zero", ww, "zero"),
        Case("window wall, k = ½ k_c, staged", ww, "staged"),
        Case("window wall, push-over, ψ = φ = 35°", ww, "pushover"),
        Case("window wall, push-over, ψ = 0", ww0, "pushover"),
        Case(
            "wall with an on-grid 0.4 m window, ψ = 0, weight from zero",
            grid0,
            "zero",
            0.0,
            expect="collapse",
        ),
        Case("window wall, deformable, push-over", ww_def, "pushover"),
        Case("10-slab column on 10°, weight from zero", col, "zero", 0.0),
        Case("10-slab column on 10°, k = ½ k_c, from zero", col, "zero"),
        Case("10-slab column on 10°, k = ½ k_c, staged", col, "staged"),
        Case("10-slab column on 10°, sliding push-over, ψ = φ", col, "pushover"),
        Case("10-slab column on 10°, sliding push-over, ψ = 0", col0, "pushover"),
        Case("10-slab column on 10°, ψ = 0, weight from zero", col0, "zero", 0.0),
        Case("slender column on 10°, weight from zero", thin, "zero", 0.0),
        Case("slender column on 10°, k = ½ k_c, from zero", thin, "zero"),
        Case("slender column on 10°, k = ½ k_c, staged", thin, "staged"),
        Case("slender column on 10°, toppling push-over", thin, "pushover"),
        Case("slender column on 10°, toppling on a step end (live 2 k_c)", thin, "step-end"),
        Case("slender column on 10°, deformable, toppling push-over", thin_def, "pushover"),
        Case("arch 24, 1.01 t_min, weight from zero", above, "zero", 0.0),
        Case("arch 24, 1.01 t_min, k = ½ k_c, from zero", above, "zero"),
        Case("arch 24, 1.01 t_min, k = ½ k_c, staged", above, "staged"),
        Case("arch 24, 1.01 t_min, lateral push-over", above, "pushover"),
        Case("arch 24, 0.99 t_min, weight from zero", below, "zero", 0.0, expect="collapse"),
        Case("arch 24, 1.01 t_min, deformable, weight from zero", above_def, "zero", 0.0),
        Case("wall(4, 10), push-over, ψ = φ = 35°", wall_4_10, "pushover"),
        Case("wall(4, 10), push-over, ψ = 0", lambda: wall_4_10(0.0), "pushover"),
        Case("lintel wall, k = ½ k_c, staged", lintel_wall, "staged"),
        Case("lintel wall, push-over, ψ = φ = 32°", lintel_wall, "pushover"),
        Case("lintel wall, collapse on a step end (live 2 k_c)", lintel_wall, "step-end"),
        Case(
            "lintel wall, ψ = 0, weight from zero",
            lambda: lintel_wall(0.0),
            "zero",
            0.0,
            expect="collapse",
        ),
        Case("wall(4, 10) out of plane, k = ½ k_c, from zero", out_of_plane_wall, "zero"),
        Case("wall(4, 10) out of plane, rocking push-over, ψ = φ", out_of_plane_wall, "pushover"),
        Case(
            "wall(4, 10) out of plane, rocking push-over, ψ = 0",
            lambda: out_of_plane_wall(0.0),
            "pushover",
        ),  # fmt: skip
        Case(
            "wall(4, 10) out of plane, rocking on a step end (live 2 k_c)",
            out_of_plane_wall,
            "step-end",
        ),  # fmt: skip
    ]


class CaseTimeout(BaseException):
    """A case ran past its time limit (a BaseException: no solver may swallow it)."""


@contextmanager
def _time_limit(seconds: float | None) -> Iterator[None]:
    """Raise :class:`CaseTimeout` after ``seconds`` (main thread with SIGALRM only)."""
    usable = hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()
    if not seconds or not usable:
        yield
        return

    def expire(signum: int, frame: Any) -> None:
        raise CaseTimeout

    old = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, float(seconds))
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)


@cache
def unit_lp(fam: Family, flow: str = "associative") -> dict[str, Any]:
    """The LP (:func:`ffdem.validation.scenes.limit`) of the weight, then ``k`` lateral:
    its λ is ``k_c`` (cached: the ψ = 0 slope's iteration takes some 20 s)."""
    return limit(fam.scene("staged", 1.0), flow=flow)


def collapse_factor(fam: Family) -> dict[str, Any]:
    """``k_c`` of a family: the closed form, else the LP.

    ``k_c`` is what a stable case scales by (for ψ = 0 the non-associative LP,
    NaN where that refuses the weight), ``k_hi`` what a push-over ramps past
    (the associative LP: an upper bound for every ψ ≤ φ).
    """
    if np.isfinite(fam.closed_form):
        return {"k_c": fam.closed_form, "k_hi": fam.closed_form, "kind": "closed form"}
    a = unit_lp(fam)["load_factor"]
    if not fam.psi_zero:
        return {"k_c": a, "k_hi": a, "kind": "LP"}
    na = unit_lp(fam, "non-associative")
    if na["infeasible"]:  # the iteration refused the dead loads: no lower end to check
        return {"k_c": np.nan, "k_hi": a, "kind": "LP bracket; non-assoc. LP refuses the weight"}
    return {"k_c": na["load_factor"], "k_hi": a, "kind": "LP bracket"}


def _reference(case: Case, fam: Family) -> dict[str, Any]:
    """What the solve must give: λ = 1 (stable), or k_c (for ψ = 0 the measured bracket
    where there is one, else the LP bracket)."""
    if case.expected == "stable":
        return {"kind": "stable: λ = 1", "value": 1.0}
    if case.mode == "zero":  # a scene that carries none of its weight (thin arch, ψ = 0 lintel)
        return {"kind": "LP carries none", "value": 0.0}
    if fam.measured is not None and case.mode == "pushover":
        lo, hi = fam.measured
        return {"kind": MEASURED, "value": lo, "hi": hi}
    kc = collapse_factor(fam)
    return {"kind": kc["kind"], "value": kc["k_c"], "hi": kc["k_hi"]}


def _scene_and_scale(case: Case, fam: Family) -> tuple[Scene, float]:
    """The case's scene and the scale of its live load in the ramp."""
    if case.mode in ("zero", "staged"):
        k = case.fraction * collapse_factor(fam)["k_c"] if case.fraction else 0.0
        return fam.scene(case.mode, k), 1.0
    mult = 2.0 if case.mode == "step-end" else PUSHOVER
    k_hi = fam.closed_form if np.isfinite(fam.closed_form) else unit_lp(fam)["load_factor"]
    return fam.scene("staged", 1.0), mult * k_hi


def case_lps(case: Case, fam: Family, sc: Scene) -> tuple[dict[str, Any], dict[str, Any]]:
    """The associative and non-associative LP of a case's scene (a failure is recorded)."""
    if case.mode in ("pushover", "step-end"):  # the scene is the family's unit push-over
        run: Callable[[str], dict[str, Any]] = lambda flow: unit_lp(fam, flow)  # noqa: E731
    else:
        run = lambda flow: limit(sc, flow=flow)  # noqa: E731
    out = []
    for flow in ("associative", "non-associative"):
        try:
            out.append(run(flow))
        except ffdem.SolverError as exc:  # the requirement is that it solves: record it if not
            out.append({"load_factor": np.nan, "error": f"{type(exc).__name__}: {exc}"})
    return out[0], out[1]


def _verdict(
    case: Case,
    fam: Family,
    ref: dict[str, Any],
    lp_a: dict[str, Any],
    lp_n: dict[str, Any],
    inc: dict[str, Any],
) -> dict[str, Any]:
    """certified, bracket ok and ok of one row (see the module docstring)."""
    if case.expected == "stable":
        return {"certified": None, "bracket_ok": None, "ok": inc["status"] == "reached λ = 1"}
    certified = inc.get("collapse") is True
    br = inc.get("bracket")
    if br is None:
        return {"certified": certified, "bracket_ok": False, "ok": False}
    lo, hi = br
    if ref["value"] == 0.0:  # no relative accuracy about zero: λ in units of the weight
        ok = lo <= BRACKET_TOL
    elif ref["kind"] == MEASURED:
        # Newton's lower end is an equilibrium (the scene stood there), its upper end the
        # frozen-bound certificate: consistent with the measured stands / runs-away
        # bracket when some k lies in both, i.e. the two brackets overlap.
        ok = lo <= ref["hi"] * (1 + BRACKET_TOL) and hi >= ref["value"] * (1 - BRACKET_TOL)
    elif fam.psi_zero:
        na, a = lp_n["load_factor"], lp_a["load_factor"]
        # An infeasible non-associative LP has no lower end: not checkable, so not ok.
        ok = not lp_n.get("infeasible") and lo >= na * (1 - BRACKET_TOL)
        ok = ok and hi <= a * (1 + BRACKET_TOL)
    else:
        lam, tol = lp_a["load_factor"], BRACKET_TOL * abs(lp_a["load_factor"])
        ok = lo <= lam + tol and hi >= lam - tol
    return {"certified": certified, "bracket_ok": bool(ok), "ok": bool(certified and ok)}


def run_case(case: Case, timeout: float | None = None) -> dict[str, Any]:
    """The LPs (both flow rules) and the incremental solve of one case; its row."""
    t0 = time.perf_counter()
    fam = case.family()
    sc, scale = _scene_and_scale(case, fam)
    ref = _reference(case, fam)
    lp_a, lp_n = case_lps(case, fam, sc)
    t_lp = time.perf_counter() - t0
    try:
        with _time_limit(timeout):
            inc = incremental(sc, scale, case.steps)
    except CaseTimeout:
        inc = {
            "scale": scale,
            "load_factor": np.nan,
            "status": "timed out",
            "message": f"no answer within the case limit of {timeout:g} s",
            "collapse": None,
            "steps": None,
            "iterations": None,
            "time": float(timeout or 0.0),
            "curve": [],
            "solve_time": None,
            "failed_step_time": None,
            "failed_steps": None,
            "failed_log": [],
        }
    target = 0.0 if ref["value"] == 0.0 else ref["value"]
    return {
        "case": case.name,
        "family": fam.name,
        "mode": case.mode,
        "expect": case.expected,
        "psi_zero": fam.psi_zero,
        "deformable": fam.deformable,
        "blocks": int(fam.system.n_blocks),
        "reference": ref,
        "lp_associative": lp_a,
        "lp_non_associative": lp_n,
        "incremental": inc,
        "incremental_error": _rel(inc["load_factor"], target) if target else inc["load_factor"],
        "lp_time": t_lp,
        **_verdict(case, fam, ref, lp_a, lp_n, inc),
    }


def run_set(
    quick: bool = False, timeout: float | None = 600.0, only: str | None = None
) -> dict[str, Any]:
    """Run every case (or the quick ones, or those whose name contains ``only``); the rows
    and the wall time."""
    t0 = time.perf_counter()
    rows = []
    for case in cases(quick):
        if only is not None and only not in case.name:
            continue
        log.info("hard set: %s", case.name)
        rows.append(run_case(case, timeout))
        r = rows[-1]
        log.info("  %s, %.1f s", r["incremental"]["status"], r["incremental"]["time"])
    return {"rows": rows, "quick": quick, "timeout": timeout, "wall_time": time.perf_counter() - t0}


def _num(x: Any) -> str:
    if x is None:
        return "—"
    x = float(x)
    return "∞" if x == np.inf else ("nan" if np.isnan(x) else f"{x:.6g}")


def _lp_cell(lp: dict[str, Any]) -> str:
    if "error" in lp:
        return f"fails ({lp['error'][:60]})"
    if lp.get("infeasible"):
        return "infeasible (LimitInfeasibleError)"
    cell = _num(lp["load_factor"])
    if lp.get("flow_converged") is False:
        cell += " (fixed point not reached)"
    return cell


def _ref_cell(ref: dict[str, Any]) -> str:
    hi = ref.get("hi", ref["value"])
    if hi == ref["value"]:
        return f"{_num(ref['value'])} ({ref['kind']})"
    return f"[{_num(ref['value'])}, {_num(hi)}] ({ref['kind']})"


def _width(br: list[float]) -> str:
    """The bracket's relative width, where it is wider than the tolerance."""
    lo, hi = br
    w = (hi - lo) / hi if lo > 0 else 0.0  # about λ = 0 no relative width
    return f" (width {100 * w:.2g} %)" if w > BRACKET_TOL else ""


def _yes(x: Any) -> str:
    return "—" if x is None else ("yes" if x else "**no**")


def section_markdown(metrics: dict[str, Any], title: str = "##") -> list[str]:
    """The hard set's section of a report: the table, then every failure's message."""
    rows = metrics["rows"]
    n_ok = sum(bool(r["ok"]) for r in rows)
    lines = [
        f"{title} Hard set: stable scenes from zero and staged, certified collapses",
        "",
        "Generated by `python -m ffdem.validation.hardset` (or as part of `python -m "
        "ffdem.validation.hardcases`); the physics of every scene is in that module's "
        "docstring. *Stable* rows must reach λ = 1 with default settings; *collapse* rows "
        "must stop with a certified collapse whose bracket holds the associative LP λ "
        f"within {BRACKET_TOL:g} (ψ = φ). For ψ = 0 the non-associative LP is no bound; "
        "where the collapse was measured by dynamic relaxation (the jointed slope and the "
        "window wall: the load at which the scene stood and the one at which it ran away, "
        "`experiments/psi0_explicit.py`) Newton's bracket must overlap that bracket within "
        f"{BRACKET_TOL:g}, elsewhere lie inside [non-associative LP, associative LP] within "
        f"{BRACKET_TOL:g}. λ in units of the lateral load (k, × g) for "
        "push-overs and step ends, of the case's own load vector for stable rows. "
        "*Failed-step time*: the solver's `info['failed_step_time']` (both stages), and its "
        "share of the solve time. *Certificate*: what proved the collapse (the limit "
        "analysis's bound, Newton's unbounded potential, the frozen-normal-bound problem "
        "for ψ = 0, or dynamic relaxation from Newton's last converged state where the "
        "search ended undecided, docs/nonlinear.md). "
        f"{n_ok} of {len(rows)} rows pass; wall time {metrics['wall_time']:.1f} s.",
        "",
        "| case | expect | reference | LP assoc. | LP non-assoc. | incremental λ | outcome "
        "| certified | certificate | bracket | bracket ok | steps | iterations | time (s) "
        "| failed-step time (s) | failed share | pass |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        inc, ref = r["incremental"], r["reference"]
        br = inc.get("bracket")
        bracket = "—" if br is None else f"[{br[0]:.6g}, {br[1]:.6g}]{_width(br)}"
        t = inc.get("time")
        ft, st = inc.get("failed_step_time"), inc.get("solve_time")
        share = "—" if ft is None or not st else f"{100 * ft / st:.0f} %"
        lines.append(
            f"| {r['case']} | {r['expect']} | {_ref_cell(ref)} | "
            f"{_lp_cell(r['lp_associative'])} | {_lp_cell(r['lp_non_associative'])} | "
            f"{_num(inc['load_factor'])} | {inc['status']} | {_yes(r['certified'])} | "
            f"{inc.get('certificate') or '—'} | "
            f"{bracket} | {_yes(r['bracket_ok'])} | {_num(inc.get('steps'))} | "
            f"{_num(inc.get('iterations'))} | {'—' if t is None else f'{t:.2f}'} | "
            f"{_num(ft)} | {share} | {'yes' if r['ok'] else '**no**'} |"
        )
    failed = [r for r in rows if not r["ok"]]
    if failed:
        lines += ["", "Rows that do not pass, with the solver's message:", ""]
        for r in failed:
            msg = r["incremental"].get("message") or r["incremental"]["status"]
            lines.append(f"- **{r['case']}**: {msg}")
    lines.append("")
    return lines


def main(argv: list[str] | None = None) -> int:
    """Run the hard set and write ``report.md`` and ``metrics.json`` to ``--out``."""
    p = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("validation/report/hardset"))
    p.add_argument("--quick", action="store_true", help="three small cases only")
    p.add_argument(
        "--case-timeout",
        type=float,
        default=600.0,
        help="seconds per incremental solve (0: no limit)",
    )
    p.add_argument("--only", help="run only the cases whose name contains this text")
    p.add_argument(
        "--log",
        action="store_true",
        help="keep the solver's step log, with milliseconds since the start (where a "
        "collapse search spends its time)",
    )
    args = p.parse_args(argv)
    fmt = "%(relativeCreated)8.0f ms %(message)s" if args.log else "%(message)s"
    logging.basicConfig(level=logging.INFO, format=fmt)
    args.out.mkdir(parents=True, exist_ok=True)
    # The step and solver-choice logs would drown the case list; quiet them for this run.
    names = () if args.log else ("ffdem.analyses", "ffdem.solvers")
    quiet = [logging.getLogger(n) for n in names]
    levels = [q.level for q in quiet]
    for q in quiet:
        q.setLevel(logging.WARNING)
    try:
        metrics = run_set(args.quick, args.case_timeout or None, args.only)
    finally:
        for q, level in zip(quiet, levels, strict=True):
            q.setLevel(level)
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=2, default=_json))
    text = "\n".join(["# Hard set", "", *section_markdown(metrics)[2:]])
    (args.out / "report.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
