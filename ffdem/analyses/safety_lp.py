"""One limit-analysis trial of the strength-reduction search (:mod:`.safety`).

A trial asks whether a model with reduced strengths carries its own loads. The
loads are taken as live loads of the lower-bound program
(:func:`~ffdem.analyses.limit.limit_analysis`); the model stands when the
collapse factor λ of those loads is at least 1, and ``g(F) = λ(F) − 1`` is the
function whose root the search finds.

**Associative joints** (ψ_F = φ_F at every Mohr–Coulomb contact): λ is the
exact rigid–plastic collapse factor of the public :func:`limit_analysis`. With
no cohesion and no tensile strength the program is homogeneous in the loads,
so λ is either 0 or unbounded and only its side of 1 is known.

**Non-associative joints** (ψ_F < φ_F somewhere): the associative λ is an
upper bound (dilation below friction never strengthens), so a trial with an
associative λ < 1 has collapsed. Otherwise each LP uses the frozen-bound cone

    ‖t‖ ≤ tan ψ n + (tan φ − tan ψ) n̄ + c w

with ``n̄`` the normal force at every contact vertex **under the model's own
loads** (λ = 1): the normal forces of the last LP divided by its λ, repeated
to a fixed point. This differs from the iteration of ``limit_analysis(flow=
"non-associative")``, which freezes the normal forces of the collapse state,
in two ways that matter here: it is defined when the associative program is
unbounded (a joint with c = 0 whose friction carries every multiple of the
loads; that iteration then starts from zero normal forces, and ψ = 0 joints
have no strength at all), and where equilibrium fixes the normal forces (one
sliding plane; a wedge on two planes, the Hoek–Bray case) its λ is the ratio
of the resisting to the driving force, F_crit / F, in one or two LPs. Both
iterations have the same fixed point where λ = 1, so they give the same
factor of safety; both are a standard heuristic, not a bound theorem
(docs/safety.md).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..errors import SolverError
from ..model import Model
from .limit import LimitResult, _package, _program, limit_analysis, load_split
from .limit_solvers import _cone_rows, _conic, _cutting_planes, _pick_solver, _solve_lp

__all__ = ["LPTrial", "lp_trial", "non_associative"]

#: Relative change of λ between two frozen-bound LPs taken as the fixed point.
FIXED_POINT_TOL = 1e-9
#: λ at or below this is a collapse with no load carried (homogeneous programs).
LAMBDA_ZERO = 1e-6
#: Facets of the starting pyramid (as :func:`limit_analysis`).
FACETS = 8


@dataclass
class LPTrial:
    """The answer of one LP trial.

    Attributes
    ----------
    load_factor : float
        λ of the model's loads with the reduced strengths (``inf``: unbounded).
    result : LimitResult
        The program's forces and mechanism at that λ.
    flow : str
        ``"associative"`` or ``"non-associative (frozen normal forces at λ = 1)"``.
    lp_solves : int
        Cone programs or LPs solved (cutting-plane rounds included).
    converged : bool
        False when the frozen-bound iteration stopped at its cap before its
        fixed point (its last λ is then reported).
    associative_load_factor : float
        λ of the associative program (equal to ``load_factor`` when associative).
    """

    load_factor: float
    result: LimitResult
    flow: str
    lp_solves: int
    converged: bool = True
    associative_load_factor: float = np.nan
    info: dict[str, Any] = field(default_factory=dict)


def non_associative(model: Model) -> bool:
    """True when a Mohr–Coulomb law in use has dilation below friction (ψ < φ)."""
    used = np.unique(model.law_index)
    return any(
        getattr(model.laws[i], "dilation_angle", 0.0)
        < getattr(model.laws[i], "friction_angle", 0.0)
        for i in used
    )


def lp_trial(
    model: Model,
    *,
    flow: str = "auto",
    solver: str = "auto",
    cone_tol: float = 1e-9,
    max_flow_iterations: int = 100,
) -> LPTrial:
    """λ of ``model``'s own loads by the lower-bound program (see the module notes).

    Parameters
    ----------
    model : Model
        Rigid blocks with the reduced laws; its loads are the live loads.
    flow : {"auto", "associative"}
        ``"auto"``: the frozen-bound iteration where ψ < φ; ``"associative"``:
        always the associative program (an upper bound for ψ < φ).
    solver, cone_tol
        As :func:`limit_analysis`.
    max_flow_iterations : int
        Cap on the frozen-bound LPs.

    Raises
    ------
    SolverError
        The cone program or an LP failed (never reported as a collapse).
    """
    assoc = limit_analysis(model, solver=solver, cone_tol=cone_tol)
    lam_a = float(assoc.load_factor)
    if flow == "associative" or not non_associative(model):
        trial = LPTrial(lam_a, assoc, "associative", assoc.iterations, True, lam_a)
    elif not assoc.unbounded and lam_a < 1.0:
        # Collapsed already: dilation below friction never strengthens. The frozen
        # iteration would only refine a value below 1 (and is ill-posed near λ = 0).
        flow_a = "associative (its λ < 1 bounds ψ < φ)"
        trial = LPTrial(lam_a, assoc, flow_a, assoc.iterations, True, lam_a)
    else:
        trial = _frozen(model, assoc, solver, cone_tol, max_flow_iterations)
    if model.water is None or not trial.load_factor >= 1.0:
        return trial
    return _with_water(model, trial, solver, cone_tol)


def _with_water(model: Model, trial: LPTrial, solver: str, cone_tol: float) -> LPTrial:
    """The trial's λ where the held water (a dead load) makes λ = 1 infeasible from below.

    The program scales the loads other than the water by λ. With water held,
    the λ that can be carried form an interval [λ_lo, λ_hi] (the program is
    convex in λ), and more weight can be what holds a block down against its
    uplift: λ_hi ≥ 1 alone does not say that λ = 1 stands (a block on an
    incline with uplift has λ_hi = ∞ once tan φ_F ≥ tan α, whatever the uplift).
    λ_lo comes from a second program, all loads held and the others taken away
    by λ′: λ_lo = 1 − λ′_max. The trial stands when λ_lo ≤ 1 ≤ λ_hi; its margin,
    for the search on F, is 1 / λ_lo where λ_lo > 1 (a collapse).

    Raises
    ------
    LimitInfeasibleError
        No λ ≤ 1 can be carried (a collapse; the caller counts it so).
    """
    live, _ = load_split(model, None)
    down = copy.copy(model)  # shallow: only loads and water are replaced
    down.water, down.loads = None, -live
    held = copy.copy(model)
    held.water, held.loads = None, np.array(model.loads, dtype=float)
    res = limit_analysis(down, held, solver=solver, cone_tol=cone_tol)
    lam_lo = -np.inf if res.unbounded else 1.0 - float(res.load_factor)
    if lam_lo <= 1.0:
        return trial
    return replace(trial, load_factor=1.0 / lam_lo, result=res,
                   lp_solves=trial.lp_solves + res.iterations)  # fmt: skip


def _oscillates(lams: list[float]) -> bool:
    """True when the last three changes of λ alternate in sign (a cycle, not a descent)."""
    d = np.diff(lams[-4:])
    return len(d) == 3 and bool(np.all(d[1:] * d[:-1] < 0))


def _frozen(model: Model, assoc: LimitResult, solver: str, cone_tol: float, cap: int) -> LPTrial:
    """The frozen-bound iteration with the normal forces taken at λ = 1."""
    t0 = time.perf_counter()
    use = _pick_solver(solver)
    prog = _program(model, None)
    A_eq, b_eq, lower, st_s = prog["A_eq"], prog["b_eq"], prog["lower"], prog["st_s"]
    build = time.perf_counter() - t0
    nvar = A_eq.shape[1]
    directions = [
        (int(k), 2 * np.pi * j / FACETS) for k in np.flatnonzero(st_s.cone) for j in range(FACETS)
    ]
    n_lp = assoc.iterations
    if assoc.unbounded:
        # Every multiple of the loads is carried: any admissible field at λ = 1 starts
        # the iteration (one LP over the circumscribed pyramid with λ capped at 1).
        G, h = _cone_rows(directions, st_s, np.zeros(len(prog["cid"])), nvar)
        res = _solve_lp(A_eq, b_eq, lower, G, h, 1.0)
        n_lp += 1
        if res.status != 0 or res.x[-1] <= 0:
            raise SolverError(f"limit analysis: the starting LP at λ = 1 failed ({res.message})")
        frozen = res.x[0:-1:3] / res.x[-1]
    else:
        frozen = assoc.vertex_forces[:, 0] / prog["F0"] / assoc.load_factor
    st_f = replace(st_s, mu=np.where(st_s.cone, st_s.mu_dil, 0.0))
    lams: list[float] = []
    converged, relax = False, 1.0
    sol: dict[str, Any] = {}
    for _ in range(cap):
        conic = _conic(A_eq, b_eq, lower, st_f, frozen, cone_tol) if use == "clarabel" else None
        sol = conic or _cutting_planes(A_eq, b_eq, lower, st_f, frozen, directions, 60, cone_tol)
        n_lp += sol["rounds"]
        directions = sol["directions"] or directions
        lam = float(sol["lam"])
        if sol["unbounded"] or lam <= LAMBDA_ZERO:
            converged = True  # dividing by λ ≈ 0 would blow the frozen bounds up
            break
        if lams and abs(lam - lams[-1]) <= FIXED_POINT_TOL * max(1.0, lam):
            converged = True
            break
        lams.append(lam)
        if relax == 1.0 and _oscillates(lams):
            relax = 0.5  # a 2-cycle of the plain update (measured on jointed slopes): damp it
        frozen = (1.0 - relax) * frozen + relax * sol["x"][0:-1:3] / lam
    out = _package(model, sol, prog, True, n_lp, t0, build)
    lam_f = float(out.load_factor)
    capped = not assoc.unbounded and lam_f > assoc.load_factor
    if capped:  # an iterate above its upper bound: the associative answer stands
        out = assoc
    info = {"frozen_load_factor": lam_f, "capped_by_associative": capped}
    return LPTrial(
        float(out.load_factor),
        out,
        "non-associative (frozen normal forces at λ = 1)",
        n_lp,
        converged,
        float(assoc.load_factor),
        info,
    )
