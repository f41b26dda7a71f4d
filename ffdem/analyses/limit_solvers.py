"""The two routes of the limit-analysis program: an exact cone (Clarabel) or LPs (HiGHS).

Both take the scaled program of :mod:`ffdem.analyses.limit` (equilibrium rows
``A_eq x = b_eq``, lower bounds, the per-vertex strengths) and return the same
dictionary: ``lam``, ``x``, ``duals`` of the equilibrium rows, ``unbounded``,
the number of solves (``rounds``), the cone route and its largest violation.
docs/limit_analysis.md describes the cutting planes and the inner-pyramid
certificate.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from ..errors import InputError, SolverError
from ..geometry.faces import FloatArray, IntArray

SOLVERS = ("auto", "clarabel", "highs")
_LP_TOL = 1e-9  # absolute, in the scaled unknowns (10 × the HiGHS tolerances set below)


class LimitInfeasibleError(SolverError):
    """No contact forces carry the dead loads alone: the assembly collapses under them."""


@dataclass
class _Strength:
    """Per-vertex strength data: friction, cohesion force, tension bound, cone flag."""

    mu: FloatArray  # tan φ (or tan ψ in the non-associative iteration)
    mu_full: FloatArray  # tan φ
    coh: FloatArray  # c w_k, N
    n_min: FloatArray  # lower bound of the compressive normal force, N (may be -inf)
    cone: np.ndarray  # bool: shear bounded (Mohr–Coulomb)
    mu_dil: FloatArray  # tan ψ


def _cone_rows(
    directions: list[tuple[int, float]],
    st: _Strength,
    frozen: FloatArray,
    nvar: int,
    inner: bool = False,
) -> tuple[sp.csr_matrix, FloatArray]:
    """Pyramid facets of the friction cones as rows ``G q ≤ h``.

    Outer (default): one facet tangent to the cone per direction θ,
    ``cos θ s + sin θ t − μ n ≤ c w + (μ_full − μ) n̄``. Inner: the chords
    between the tangent points of neighbouring directions (mid-angle θ_m,
    half-gap α), ``cos θ_m s + sin θ_m t ≤ cos α (μ n + c w + …)``; every point
    of the inner pyramid lies inside the exact cone.
    """
    k = np.array([d[0] for d in directions], dtype=np.int64)
    th = np.array([d[1] for d in directions])
    fac = np.ones(len(k))
    if inner:
        order = np.lexsort((np.mod(th, 2 * np.pi), k))
        k, th = k[order], np.mod(th[order], 2 * np.pi)
        nxt = np.arange(1, len(k) + 1)
        last = np.r_[k[1:] != k[:-1], True]  # last direction of each vertex wraps round
        first = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
        nxt[last] = first
        gap = np.mod(th[nxt] - th, 2 * np.pi)
        gap[gap == 0] = 2 * np.pi  # a vertex with one direction (cannot happen: ≥ 4 facets)
        keep = gap > 1e-14
        k, th, gap = k[keep], (th + gap / 2)[keep], gap[keep]
        fac = np.cos(gap / 2)
    m = len(k)
    r = np.repeat(np.arange(m), 3)
    cols = (3 * k[:, None] + np.arange(3)).ravel()
    vals = np.stack([-fac * st.mu[k], np.cos(th), np.sin(th)], axis=1).ravel()
    G = sp.csr_matrix((vals, (r, cols)), shape=(m, nvar))
    h = st.coh[k] + (st.mu_full[k] - st.mu[k]) * frozen[k]
    return G, fac * np.maximum(h, 0.0)


def _solve_lp(
    A_eq: Any,
    b_eq: FloatArray,
    lower: FloatArray,
    G: Any,
    h: FloatArray,
    cap: float | None,
    upper_bounds: FloatArray | None = None,
) -> Any:
    nvar = A_eq.shape[1]
    cost = np.zeros(nvar)
    cost[-1] = -1.0
    upper = np.full(nvar, np.inf) if upper_bounds is None else np.array(upper_bounds, dtype=float)
    if cap is not None:
        upper[-1] = cap
    kw: dict[str, Any] = {
        "A_ub": G if G.shape[0] else None,
        "b_ub": h if G.shape[0] else None,
        "A_eq": A_eq,
        "b_eq": b_eq,
        "bounds": np.stack([lower, upper], axis=1),
    }
    tight = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}
    res = linprog(cost, method="highs", options=tight, **kw)
    # Near a critical geometry (an arch at its minimum thickness) the simplex can
    # report numerical trouble (status 4): retry with HiGHS's own tolerances,
    # then with its interior-point method.
    retries: tuple[tuple[str, dict[str, Any]], ...] = (("highs", {}), ("highs-ipm", {}))
    for method, opts in retries:
        if res.status != 4:
            break
        res = linprog(cost, method=method, options=opts, **kw)
    return res


def _cutting_planes(
    A_eq: Any,
    b_eq: FloatArray,
    lower: FloatArray,
    st: _Strength,
    frozen: FloatArray,
    directions: list[tuple[int, float]],
    max_rounds: int,
    tol: float,
    upper: FloatArray | None = None,
) -> dict[str, Any]:
    """Solve the LP, adding cone facets tangent at the violating vertices.

    ``upper``: upper bounds of the unknowns (None: none; the bolts' compression).

    Stops when the exact cone holds to ``tol`` everywhere. Where the optimum
    is degenerate (shear forces that λ does not depend on hop between pyramid
    corners), λ stops changing while corners still poke out of the cone; then
    the LP over the *inner* pyramid (chords of the same directions) gives a
    field inside the exact cone, accepted when its λ is within ``tol`` of the
    outer one.
    """
    nvar = A_eq.shape[1]
    cap: float | None = None
    lam_hist: list[float] = []
    base = {"rounds": 0, "x": np.zeros(nvar), "duals": np.zeros(A_eq.shape[0])}
    for rnd in range(1, max_rounds + 1):
        rows = _rows_or_empty(directions, st, frozen, nvar)
        res = _solve_lp(A_eq, b_eq, lower, *rows, cap, upper)
        if res.status == 2:
            raise LimitInfeasibleError(
                "limit analysis: no contact forces carry the dead loads alone (the LP is "
                "infeasible at λ = 0): the assembly collapses under its dead loads"
            )
        if res.status == 3:
            if cap is None and directions:
                # The circumscribed pyramid is unbounded; the exact cone may not be.
                cap = 1e6
                continue
            return {
                **base,
                "unbounded": True,
                "rounds": rnd,
                "lam": np.inf,
                "violation": 0.0,
                "facets": len(directions),
                "directions": directions,
                "cone": "none",
            }
        if res.status != 0:
            raise SolverError(f"limit analysis: HiGHS failed ({res.message})")
        x, lam = res.x, float(res.x[-1])
        if cap is not None and lam >= 0.999 * cap:
            return {
                **base,
                "unbounded": True,
                "rounds": rnd,
                "lam": np.inf,
                "violation": 0.0,
                "facets": len(directions),
                "directions": directions,
                "cone": "none",
            }
        k, ts, tt, viol, bad = _violations(x, st, frozen, tol)
        done = {
            "unbounded": False,
            "rounds": rnd,
            "x": x,
            "lam": lam,
            "duals": np.asarray(res.eqlin.marginals),
            "facets": len(directions),
            "directions": directions,
            "violation": float(viol.max(initial=0.0)),
            "cone": "outer pyramid, cut to the exact cone",
        }
        if not bad.any():
            return done
        lam_hist.append(lam)
        stalled = len(lam_hist) >= 3 and abs(lam_hist[-1] - lam_hist[-3]) <= 1e-12 * max(1, lam)
        if stalled or rnd == max_rounds:
            inner = _solve_lp(
                A_eq, b_eq, lower, *_rows_or_empty(directions, st, frozen, nvar, True), cap, upper
            )
            if inner.status == 0 and inner.x[-1] >= lam - tol * max(1.0, abs(lam)):
                _, _, _, v_in, _ = _violations(inner.x, st, frozen, tol)
                # Forces from the inner LP (admissible); the mechanism stays the
                # outer LP's multipliers, whose tangent facets give the flow
                # direction (at inner-pyramid corners the multipliers are not unique).
                return {
                    **done,
                    "x": inner.x,
                    "lam": float(inner.x[-1]),
                    "violation": float(v_in.max(initial=0.0)),
                    "outer_lam": lam,
                    "cone": "inner pyramid (inside the exact cone), outer λ within tol",
                }
        directions = directions + [
            (int(kk), float(np.arctan2(b, a)))
            for kk, a, b in zip(k[bad], ts[bad], tt[bad], strict=True)
        ]
    raise SolverError(
        f"limit analysis: the friction cone still fails by more than {tol:g} after "
        f"{max_rounds} cutting-plane rounds"
    )


def _solve_socp(
    A_eq: Any,
    b_eq: FloatArray,
    lower: FloatArray,
    st: _Strength,
    frozen: FloatArray,
    upper: FloatArray | None = None,
) -> dict[str, Any]:
    """The exact-cone problem as one second-order cone program (Clarabel)."""
    import clarabel

    nvar = A_eq.shape[1]
    cost = np.zeros(nvar)
    cost[-1] = -1.0
    lb = np.flatnonzero(np.isfinite(lower))
    ub = np.zeros(0, dtype=np.int64) if upper is None else np.flatnonzero(np.isfinite(upper))
    k = np.flatnonzero(st.cone)
    h = np.maximum(st.coh[k] + (st.mu_full[k] - st.mu[k]) * frozen[k], 0.0)
    # Rows of each cone k: −(μ n, s, t) + slack = (h, 0, 0), slack in the 3-D Lorentz cone.
    r = np.arange(3 * len(k))
    cols = (3 * k[:, None] + np.arange(3)).ravel()
    vals = np.stack([-st.mu[k], -np.ones(len(k)), -np.ones(len(k))], axis=1).ravel()
    A_soc = sp.csr_matrix((vals, (r, cols)), shape=(3 * len(k), nvar))
    b_soc = np.zeros(3 * len(k))
    b_soc[0::3] = h
    A_lb = sp.csr_matrix((-np.ones(len(lb)), (np.arange(len(lb)), lb)), shape=(len(lb), nvar))
    A_ub = sp.csr_matrix((np.ones(len(ub)), (np.arange(len(ub)), ub)), shape=(len(ub), nvar))
    A = sp.vstack([A_eq, A_lb, A_ub, A_soc]).tocsc()
    b_ub = np.zeros(0) if upper is None else upper[ub]
    b = np.concatenate([b_eq, -lower[lb], b_ub, b_soc])
    cones = [clarabel.ZeroConeT(A_eq.shape[0]), clarabel.NonnegativeConeT(len(lb) + len(ub))]
    cones += [clarabel.SecondOrderConeT(3) for _ in range(len(k))]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = 1e-10
    settings.tol_feas = 1e-10
    settings.max_iter = 200
    solver = clarabel.DefaultSolver(sp.csc_matrix((nvar, nvar)), cost, A, b, cones, settings)
    sol = solver.solve()
    status = str(sol.status)
    return {"status": status, "x": np.asarray(sol.x), "z": np.asarray(sol.z), "m": A_eq.shape[0]}


def _conic(
    A_eq: Any,
    b_eq: FloatArray,
    lower: FloatArray,
    st: _Strength,
    frozen: FloatArray,
    tol: float,
    upper: FloatArray | None = None,
) -> dict[str, Any] | None:
    """Exact-cone answer in the format of :func:`_cutting_planes`; None if not definite."""
    o = _solve_socp(A_eq, b_eq, lower, st, frozen, upper)
    status = o["status"]
    nvar = A_eq.shape[1]
    if status in ("PrimalInfeasible", "AlmostPrimalInfeasible"):
        raise LimitInfeasibleError(
            "limit analysis: no contact forces carry the dead loads alone (the cone "
            "program is infeasible at λ = 0): the assembly collapses under its dead loads"
        )
    if status in ("DualInfeasible", "AlmostDualInfeasible"):
        return {
            "unbounded": True,
            "rounds": 1,
            "x": np.zeros(nvar),
            "lam": np.inf,
            "duals": np.zeros(A_eq.shape[0]),
            "violation": 0.0,
            "facets": 0,
            "directions": [],
            "cone": "exact second-order cone (Clarabel)",
        }
    if status != "Solved":
        return None  # e.g. AlmostSolved or stalled at a critical geometry: use HiGHS
    x = o["x"]
    _, _, _, viol, _ = _violations(x, st, frozen, tol)
    return {
        "unbounded": False,
        "rounds": 1,
        "x": x,
        "lam": float(x[-1]),
        "duals": -o["z"][: o["m"]],
        "violation": float(viol.max(initial=0.0)),
        "facets": 0,
        "directions": [],
        "cone": "exact second-order cone (Clarabel)",
    }


def _pick_solver(solver: str) -> str:
    if not isinstance(solver, str) or solver not in SOLVERS:
        raise InputError(f"unknown solver {solver!r}; use one of {SOLVERS}")
    if solver == "highs":
        return solver
    try:
        import clarabel  # noqa: F401
    except ImportError as exc:
        if solver == "clarabel":
            raise InputError(
                "solver='clarabel' needs the clarabel package (pip install 'ffdem[limit]')"
            ) from exc
        return "highs"
    return "clarabel"


def _rows_or_empty(
    directions: list[tuple[int, float]],
    st: _Strength,
    frozen: FloatArray,
    nvar: int,
    inner: bool = False,
) -> tuple[Any, FloatArray]:
    if directions:
        return _cone_rows(directions, st, frozen, nvar, inner)
    return sp.csr_matrix((0, nvar)), np.zeros(0)


def _violations(
    x: FloatArray, st: _Strength, frozen: FloatArray, tol: float
) -> tuple[IntArray, FloatArray, FloatArray, FloatArray, np.ndarray]:
    """Cone vertices, their shear components, relative violation and the bad mask."""
    k = np.flatnonzero(st.cone)
    n, ts, tt = x[3 * k], x[3 * k + 1], x[3 * k + 2]
    bound = st.mu[k] * n + np.maximum(st.coh[k] + (st.mu_full[k] - st.mu[k]) * frozen[k], 0)
    tnorm = np.hypot(ts, tt)
    scale = np.maximum(np.abs(bound), 1e-12 * max(1.0, float(np.abs(x[:-1]).max(initial=0))))
    viol = (tnorm - bound) / scale
    # Relative to the local bound, or below what HiGHS itself resolves (its
    # feasibility tolerance on the O(1)-scaled unknowns).
    bad = (viol > tol) & (tnorm - bound > _LP_TOL)
    return k, ts, tt, viol, bad
