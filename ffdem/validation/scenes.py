"""Scenes of the collapse reports and the two ways they are solved.

A :class:`Scene` is a model whose loads are the live loads (scaled by λ), its
dead loads on a twin of the same blocks (or None), and the DOF whose
displacement the push-over curve follows. :func:`incremental` solves it with
``ffdem.solve`` (Newton, default settings): the dead loads first, then
``F_dead + λ s F_live`` from that state; :func:`limit` asks the lower-bound LP
(:func:`ffdem.limit_analysis`) for the collapse multiplier of the live loads.
Shared by :mod:`ffdem.validation.hardcases` (the closed-form and LP cases) and
:mod:`ffdem.validation.hardset` (the hard set of the robust-Newton issue).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

import ffdem
from ffdem.analyses.limit import LimitInfeasibleError, limit_analysis

G = 9.81
RHO = 2500.0


@dataclass
class Scene:
    """A case: live model (supports, laws, live loads) and its dead loads (or None)."""

    live: ffdem.Model
    dead: ffdem.Model | None
    monitor: tuple[int, int]  # (block, DOF column) of the push-over curve


def _twin(m: ffdem.Model, kinds: bool = True) -> ffdem.Model:
    """A model with the same blocks, laws, supports and (``kinds``) block kinds, no loads.

    ``kinds=False`` gives the rigid-block twin (what the LP solves: stiffnesses,
    and so the block kinds, play no part in the collapse load).
    """
    t = ffdem.Model(m.system, m.laws[0])
    t.laws = list(m.laws)
    t.law_index = m.law_index.copy()
    t.fixed = m.fixed.copy()
    t.prescribed = m.prescribed.copy()
    t.prescribed_values = m.prescribed_values.copy()
    if kinds:
        t.kinds = list(m.kinds)
        t.kind_index = m.kind_index.copy()
        t.extra_fixed = {k: v.copy() for k, v in m.extra_fixed.items()}
    return t


def _scene(
    s: ffdem.BlockSystem,
    law: Any,
    fixed: Any,
    live: Callable[[ffdem.Model], None],
    dead: Callable[[ffdem.Model], None] | None,
    monitor: tuple[int, int],
) -> Scene:
    m = ffdem.Model(s, law)
    m.fix(fixed)
    live(m)
    d = None
    if dead is not None:
        d = _twin(m)
        dead(d)
    return Scene(m, d, monitor)


def _run_time(r: Any) -> dict[str, Any]:
    """Solve time of a (possibly failed) Newton result, and the part spent on failed steps.

    ``timings["solve"]`` adds up every step attempt, the failed ones included;
    each converged step's record holds its own ``time``, so the difference is
    the time of the failed attempts (to the microseconds between the two
    clocks). Where the solver reports it itself (``info["failed_step_time"]``,
    ``info["failed_steps"]``) those are taken instead.
    """
    if r is None:
        return {"solve_time": 0.0, "failed_step_time": None, "failed_steps": None}
    solve = float(r.timings.get("solve", 0.0))
    ok = float(sum(h.get("time", 0.0) for h in r.history))
    failed = r.info.get("failed_step_time")
    return {
        "solve_time": solve,
        "failed_step_time": max(solve - ok, 0.0) if failed is None else float(failed),
        # A count (the solver reports each failed step; both stages are added up).
        "failed_steps": _count(r.info.get("failed_steps")),
    }


def _count(steps: Any) -> int | None:
    """How many failed steps a solver's ``info["failed_steps"]`` lists (None: not said)."""
    return len(steps) if isinstance(steps, list) else steps


def _add_times(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """The run times of two stages (dead, then live) together."""

    def add(x: Any, y: Any) -> Any:
        return None if x is None and y is None else (x or 0) + (y or 0)

    return {k: add(a.get(k), b.get(k)) for k in ("solve_time", "failed_step_time", "failed_steps")}


def incremental(sc: Scene, scale: float, steps: int = 10) -> dict[str, Any]:
    """Dead loads, then ``F_dead + λ scale F_live`` by ``ffdem.solve`` (Newton).

    Returns the λ reached (in units of the live loads: × ``scale``), the
    outcome (``status``, the exception's ``message`` and ``collapse`` flag and
    ``bracket``), the converged steps and Newton iterations, the wall time and
    the solve time with its part on failed steps (:func:`_run_time`, both
    stages), and the push-over curve of the monitored DOF.
    """
    t0 = time.perf_counter()
    b, d = sc.monitor
    curve: list[tuple[float, float]] = []
    out: dict[str, Any] = {"scale": scale}
    initial = None
    iters = 0
    dead_times = _run_time(None)
    if sc.dead is not None:
        try:
            initial = ffdem.solve(sc.dead, steps=4)
            iters += initial.iterations
            dead_times = _run_time(initial)
        except ffdem.SolverError as exc:
            r = exc.result
            out.update(
                load_factor=0.0,
                status=f"dead load not carried: {type(exc).__name__}",
                message=str(exc),
                collapse=getattr(exc, "collapse", None),
                steps=len(r.history) if r is not None else 0,
                iterations=iters + (r.iterations if r is not None else 0),
                time=time.perf_counter() - t0,
                curve=[],
                **_run_time(r),
            )
            return out
    total = _twin(sc.live)
    total.add_loads_from(sc.live, scale)
    if sc.dead is not None:
        total.add_loads_from(sc.dead)

    def record(step: dict[str, Any], dofs: np.ndarray, tau: np.ndarray) -> None:
        curve.append((step["load_factor"] * scale, float(dofs[b, d])))

    message = ""
    try:
        r = ffdem.solve(total, steps=steps, callback=record, initial=initial)
        lam, status, collapse = 1.0, "reached λ = 1", None
    except ffdem.SolverError as exc:
        r = exc.result
        lam = 0.0 if r is None else r.load_factor
        status, collapse = type(exc).__name__, getattr(exc, "collapse", None)
        if r is not None and collapse:  # what certified it: Newton, frozen bounds or the LP
            out["certificate"] = r.info.get("certificate") or "Newton (unbounded potential)"
        if r is not None and "dynamic_check" in r.info:  # the relaxation of an undecided stop
            out["dynamic_check"] = r.info["dynamic_check"]
        message = str(exc)
        br = getattr(exc, "bracket", None)
        if br is not None:  # in the units of the reference, like the load factor
            out["bracket"] = [float(br[0]) * scale, float(br[1]) * scale]
    out.update(
        load_factor=lam * scale,
        status=status,
        message=message,
        collapse=collapse,
        steps=len(r.history) if r is not None else 0,
        iterations=iters + (r.iterations if r is not None else 0),
        time=time.perf_counter() - t0,
        curve=[(0.0, 0.0 if initial is None else float(initial.dofs[b, d])), *curve],
        **_add_times(dead_times, _run_time(r)),
    )
    if r is not None and r.info.get("dynamic_resumes"):  # relaxations the solve went on from
        out["dynamic_resumes"] = r.info["dynamic_resumes"]
    # The live stage's failed steps (λ in the reference's units): where a search spent
    # its failed-step time, and what ended each.
    fails = [] if r is None else r.info.get("failed_steps") or []
    out["failed_log"] = [
        {
            "load_factor": f["load_factor"] * scale,
            "time": f["time"],
            "certified": f["certified"],
            "why": f["why"],
        }  # fmt: skip
        for f in fails
    ]
    return out


def limit(sc: Scene, **kw: Any) -> dict[str, Any]:
    """The LP answer of a scene (on its rigid-block twin where its blocks are deformable)."""
    live, dead = sc.live, sc.dead
    if live.has_deformable:
        live = _twin(sc.live, kinds=False)
        live.add_loads_from(sc.live)
        if sc.dead is not None:
            dead = _twin(sc.dead, kinds=False)
            dead.add_loads_from(sc.dead)
    try:
        r = limit_analysis(live, dead, **kw)
    except LimitInfeasibleError:
        return {"load_factor": 0.0, "unbounded": False, "infeasible": True, "time": 0.0}
    out = {
        "load_factor": r.load_factor,
        "unbounded": r.unbounded,
        "infeasible": False,
        "approximate": r.approximate,
        "lp_solves": r.iterations,
        "cone": r.info["cone"],
        "time": r.timings["total"],
    }
    if "flow_converged" in r.info:
        out["flow_converged"] = bool(r.info["flow_converged"])
    return out


def section_prism(section: Any, width: float) -> tuple[np.ndarray, list[list[int]]]:
    """(vertices, faces) of the prism of the convex x–z ``section`` (n, 2), m, extruded
    over y ∈ [0, ``width``] m: the body :func:`ffdem.cut_blocks` cuts into a slope's blocks.

    Faces are outward, the section counter-clockwise seen from −y.
    """
    sec = np.asarray(section, dtype=float)
    verts = np.array([(x, y, z) for y in (0.0, float(width)) for x, z in sec])
    n = len(sec)
    faces = [list(range(n)), [n + i for i in range(n)][::-1]]
    faces += [[i, n + i, n + (i + 1) % n, (i + 1) % n] for i in range(n)]
    return verts, faces


def _mc(phi: float, c: float = 0.0, psi: float | None = None, t: float = 0.0) -> ffdem.MohrCoulomb:
    return ffdem.MohrCoulomb(
        kn=1e9,
        ks=1e9,
        friction_angle=phi,
        cohesion=c,
        tensile_strength=t,
        dilation_angle=phi if psi is None else psi,
        residual_cohesion=c,
        residual_tensile_strength=t,
    )


NT = ffdem.NoTension(kn=1e9, ks=1e9)


def _rel(x: float, ref: float) -> float:
    """Relative error, 0 when both are infinite (no collapse either way)."""
    if np.isinf(ref) and np.isinf(x):
        return 0.0
    return float(x / ref - 1.0)


def _json(x: Any) -> Any:
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.bool_):
        return bool(x)
    raise TypeError(type(x).__name__)
