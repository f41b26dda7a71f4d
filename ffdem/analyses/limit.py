"""Rigid-block limit analysis: the lower-bound (static) program.

The collapse load factor of an assembly of rigid blocks is the largest λ for
which the contact forces can balance ``F_dead + λ F_live`` on every block
without breaking any joint's strength. The unknowns are point forces at the
vertices of every contact polygon; docs/limit_analysis.md states the
formulation, why vertex forces are exact for polygonal contacts, and how each
joint law is read.

The friction cone ``‖t‖ ≤ μ n + c w`` is imposed either exactly, as a
second-order cone program solved by Clarabel, or through linear programs
(HiGHS): an 8-facet pyramid circumscribing the cone, refined by cutting
planes tangent to the cone where the solution leaves it, until the exact cone
holds to ``cone_tol`` (relative). The multipliers of the equilibrium rows are
the block velocities of the collapse mechanism.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from ..geometry.faces import FloatArray, IntArray
from ..laws import Elastic, MohrCoulomb, NoTension
from ..model import Model
from .limit_bolts import bolt_columns, bolt_forces, extended_strength
from .limit_solvers import (
    SOLVERS,
    LimitInfeasibleError,
    _conic,
    _cutting_planes,
    _pick_solver,
    _Strength,
)
from .result import Result

log = logging.getLogger(__name__)

__all__ = ["FLOWS", "SOLVERS", "LimitInfeasibleError", "LimitResult", "limit_analysis"]

FLOWS = ("associative", "non-associative")


@dataclass
class LimitResult:
    """The answer of :func:`limit_analysis`.

    Attributes
    ----------
    load_factor : float
        Collapse multiplier λ of the live loads (``inf`` when ``unbounded``).
    mechanism : (N, 6) float
        Block velocities ``(vx, vy, vz, ωx, ωy, ωz)`` of the collapse
        mechanism (translation of the centroid, then rotation), scaled so that
        the largest centroid speed is 1 and the live loads do positive work.
        Zero when ``unbounded``.
    vertex_forces : (V, 3) float, N
        Force at each contact-polygon vertex (the rows of
        ``system.contacts.vertex_coords``) in the contact frame: normal
        compression, then the components along ``tangents`` and ``bitangents``.
    contact_forces : (M, 3) float, N
        Resultant force of each contact on its second block ``pairs[c, 1]``,
        global frame (the first block gets the opposite force).
    unbounded : bool
        True when the live loads can grow without bound (no collapse).
    approximate : bool
        True for the non-associative iteration (see :func:`limit_analysis`).
    iterations : int
        Linear programs solved (cutting-plane rounds times flow iterations).
    timings : dict of str to float, s
        ``build``, ``lp`` and ``total``.
    info : dict
        Sizes, the cone route (``cone``) and its largest violation, the flow rule
        and, for the non-associative iteration, ``flow_converged`` (fixed point reached)
        and, where it was not, ``flow_band`` (the range of λ over its last LPs).
    """

    load_factor: float
    mechanism: FloatArray
    vertex_forces: FloatArray
    contact_forces: FloatArray
    unbounded: bool = False
    approximate: bool = False
    iterations: int = 0
    timings: dict[str, float] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)

    def fields(self) -> dict[str, FloatArray]:
        """Per-block arrays for output: ``velocity (N, 3)``, ``angular_velocity (N, 3)``."""
        return {"velocity": self.mechanism[:, :3], "angular_velocity": self.mechanism[:, 3:]}

    def as_result(self, model: Model) -> Result:
        """A :class:`~ffdem.Result` that :func:`ffdem.write_vtu` can write.

        Its ``displacement`` and ``rotation`` are the mechanism velocities (a
        displacement increment of unit scale), the contact stresses are the
        mean tractions of the limit forces (tension positive) and the contact
        state marks where the mechanism opens (2) or slides (1) a joint.
        """
        s = model.system
        c = s.contacts
        n = s.n_blocks
        cid = np.repeat(np.arange(c.n_contacts), np.diff(c.vertex_offsets))
        area = np.where(c.areas > 0, c.areas, 1.0)
        normal = np.bincount(cid, self.vertex_forces[:, 0], c.n_contacts)
        shear = np.stack(
            [np.bincount(cid, self.vertex_forces[:, k], c.n_contacts) for k in (1, 2)], axis=1
        )
        state = np.zeros(c.n_contacts, dtype=np.int64)
        if c.n_contacts and np.any(self.mechanism):
            jump = _vertex_velocity_jump(model, self.mechanism, cid)
            L = s.length_scale
            vn = jump @ np.eye(3)[:, 0]
            vt = np.linalg.norm(jump[:, 1:], axis=1)
            tol = 1e-6 * max(1.0, L)
            opens = np.bincount(cid, (vn > tol).astype(float), c.n_contacts) > 0
            slips = np.bincount(cid, (vt > tol).astype(float), c.n_contacts) > 0
            state[slips] = 1
            state[opens] = 2
        return Result(
            displacement=self.mechanism[:, :3].copy(),
            rotation=self.mechanism[:, 3:].copy(),
            stress=np.zeros((n, 3, 3)),
            contact_normal_stress=-normal / area,
            contact_shear_stress=np.linalg.norm(shear, axis=1) / area,
            contact_state=state,
            load_factor=self.load_factor,
            converged=not self.unbounded,
            iterations=self.iterations,
            timings=dict(self.timings),
            # The bolt forces also at the top, where write_vtu reads a result's bolts.
            info={
                "limit_analysis": dict(self.info),
                **{k: self.info[k] for k in ("bolts",) if k in self.info},
            },  # fmt: skip
        )


def _vertex_velocity_jump(model: Model, v: FloatArray, cid: IntArray) -> FloatArray:
    """Velocity of block b minus block a at every vertex, contact frame (V, 3)."""
    s = model.system
    c = s.contacts
    p = c.vertex_coords
    a, b = c.pairs[cid, 0], c.pairs[cid, 1]

    def vel(j: IntArray) -> FloatArray:
        return v[j, :3] + np.cross(v[j, 3:], p - s.centroids[j])

    d = vel(b) - vel(a)
    frame = np.stack([c.normals[cid], c.tangents[cid], c.bitangents[cid]], axis=1)
    return np.einsum("vkd,vd->vk", frame, d)


def vertex_areas(model: Model) -> FloatArray:
    """Tributary area of each contact-polygon vertex (V,), m².

    A convex polygon is cut into triangles about its centroid, and each
    triangle gives half its area to each of its two polygon vertices (a
    rectangle gives A/4 to every corner). A non-convex one is cut into
    triangles by diagonals between its own vertices (ear clipping), each
    giving a third of its area to each corner. The areas of a polygon sum to
    its area.
    """
    c = model.system.contacts
    w = np.zeros(len(c.vertex_coords))
    counts = np.diff(c.vertex_offsets)
    for nv in np.unique(counts):
        faces = np.flatnonzero(counts == nv)
        idx = c.vertex_offsets[faces][:, None] + np.arange(nv)  # (F, nv)
        d = c.vertex_coords[idx] - c.centroids[faces][:, None, :]
        xy = np.stack(
            [
                np.einsum("fkd,fd->fk", d, c.tangents[faces]),
                np.einsum("fkd,fd->fk", d, c.bitangents[faces]),
            ],
            axis=2,
        )
        nxt = np.roll(xy, -1, axis=1)
        cross = xy[..., 0] * nxt[..., 1] - xy[..., 1] * nxt[..., 0]  # 2 × area (c, v_i, v_i+1)
        e = nxt - xy
        e2 = np.roll(e, -1, axis=1)
        turn = e[..., 0] * e2[..., 1] - e[..., 1] * e2[..., 0]
        convex = np.all(cross > 0, axis=1) & np.all(turn >= 0, axis=1)
        w[idx[convex]] = 0.25 * (cross[convex] + np.roll(cross[convex], 1, axis=1))
        for f in np.flatnonzero(~convex):  # non-convex: ear clipping, thirds of triangles
            for tri in _triangulate(xy[f]):
                i, j, k = tri
                a1, a2 = xy[f, j] - xy[f, i], xy[f, k] - xy[f, i]
                w[idx[f, list(tri)]] += abs(a1[0] * a2[1] - a1[1] * a2[0]) / 6.0
    return w


def _triangulate(xy: FloatArray) -> list[tuple[int, int, int]]:
    """Triangles of a simple counter-clockwise polygon (k, 2) by ear clipping."""
    idx = list(range(len(xy)))

    def cross(o: int, a: int, b: int) -> float:
        return float(
            (xy[a, 0] - xy[o, 0]) * (xy[b, 1] - xy[o, 1])
            - (xy[a, 1] - xy[o, 1]) * (xy[b, 0] - xy[o, 0])
        )

    if all(cross(idx[i - 1], idx[i], idx[(i + 1) % len(idx)]) >= 0 for i in range(len(idx))):
        return [(0, i, i + 1) for i in range(1, len(idx) - 1)]  # convex: a fan
    out: list[tuple[int, int, int]] = []
    while len(idx) > 3:
        for i in range(len(idx)):
            o, a, b = idx[i - 1], idx[i], idx[(i + 1) % len(idx)]
            if cross(o, a, b) <= 0:
                continue  # reflex corner: not an ear
            others = [q for q in idx if q not in (o, a, b)]
            if any(
                cross(o, a, q) >= 0 and cross(a, b, q) >= 0 and cross(b, o, q) >= 0 for q in others
            ):
                continue
            out.append((o, a, b))
            idx.pop(i)
            break
        else:  # degenerate (collinear) remainder: fan it
            break
    out.extend((idx[0], idx[i], idx[i + 1]) for i in range(1, len(idx) - 1))
    return out


def _strengths(model: Model, cid: IntArray, w: FloatArray) -> _Strength:
    nv = len(cid)
    mu = np.zeros(nv)
    mu_dil = np.zeros(nv)
    coh = np.zeros(nv)
    n_min = np.zeros(nv)
    cone = np.zeros(nv, dtype=bool)
    law_of_vertex = model.law_index[cid]
    for li, law in enumerate(model.laws):
        sel = law_of_vertex == li
        if not sel.any():
            continue
        if isinstance(law, Elastic):
            n_min[sel] = -np.inf  # infinite strength: a bond that carries anything
        elif isinstance(law, NoTension):
            n_min[sel] = 0.0  # no tension; shear unbounded (the law has no friction limit)
        elif isinstance(law, MohrCoulomb):
            cone[sel] = True
            mu[sel] = np.tan(np.radians(law.friction_angle))
            mu_dil[sel] = np.tan(np.radians(law.dilation_angle))
            coh[sel] = law.cohesion * w[sel]
            n_min[sel] = -law.tensile_strength * w[sel]
    return _Strength(mu, mu.copy(), coh, n_min, cone, mu_dil)


def _equilibrium(model: Model, cid: IntArray) -> tuple[sp.csr_matrix, IntArray]:
    """Matrix (6N, 3V) of the vertex forces' resultants on the blocks; kept rows."""
    s = model.system
    c = s.contacts
    p = c.vertex_coords
    nv = len(cid)
    frame = np.stack([c.normals[cid], c.tangents[cid], c.bitangents[cid]], axis=1)  # (V,3,3)
    rows, cols, vals = [], [], []
    col = 3 * np.arange(nv)[:, None] + np.arange(3)[None, :]  # (V, 3)
    for side, sign in ((1, 1.0), (0, -1.0)):
        blk = c.pairs[cid, side]
        r = p - s.centroids[blk]
        mom = np.cross(r[:, None, :], frame)  # (V, 3 dirs, 3)
        for d in range(3):
            rows.append(6 * blk[:, None] + d + 0 * col)
            cols.append(col)
            vals.append(sign * frame[:, :, d])
            rows.append(6 * blk[:, None] + 3 + d + 0 * col)
            cols.append(col)
            vals.append(sign * mom[:, :, d])
    A = sp.coo_matrix(
        (
            np.concatenate([v.ravel() for v in vals]),
            (np.concatenate([r.ravel() for r in rows]), np.concatenate([q.ravel() for q in cols])),
        ),
        shape=(6 * s.n_blocks, 3 * nv),
    ).tocsr()
    keep = np.flatnonzero(~model.constrained.ravel())
    return A[keep], keep


#: Most friction-cone facets accepted (each facet is a constraint row per vertex;
#: an absurd count would only exhaust memory).
MAX_FACETS = 1024


def _check_int(name: str, value: Any, low: int, high: int) -> None:
    """An integer in [low, high] (numpy integers too), else InputError naming it."""
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if not (ok and low <= value <= high):
        raise InputError(f"{name} must be an integer in [{low}, {high}], got {value!r}")


def limit_analysis(
    model: Model,
    dead: Model | None = None,
    *,
    flow: str = "associative",
    facets: int = 8,
    cone_tol: float = 1e-9,
    max_rounds: int = 60,
    max_flow_iterations: int = 200,
    solver: str = "auto",
) -> LimitResult:
    """Collapse load factor of a rigid-block model by the lower-bound LP.

    Maximise λ over vertex forces ``q`` subject to block equilibrium
    ``A q + λ F_live + F_dead = 0`` (the rows of fixed or prescribed DOFs are
    dropped: those blocks are supports), ``n_k ≥ −T w_k`` and
    ``‖t_k‖ ≤ μ n_k + c w_k`` at every contact-polygon vertex ``k`` with
    tributary area ``w_k`` (see docs/limit_analysis.md).

    Parameters
    ----------
    model : Model
        Its loads are the live loads ``F_live`` (scaled by λ), except its
        water (``set_water``), which is a dead load; its laws give the
        strengths: Mohr–Coulomb (φ, c, tensile strength; peak values),
        NoTension (no tension, unlimited shear) and Elastic (unlimited
        strength: the contact is a rigid bond). Stiffnesses play no part.
    dead : Model, optional
        A model on the same :class:`BlockSystem` whose loads stay fixed.
    flow : {"associative", "non-associative"}
        ``"associative"`` is the exact rigid–plastic answer with dilation equal
        to friction. ``"non-associative"`` is an **approximate** iteration for
        Mohr–Coulomb joints with dilation ψ < φ: each LP uses the cone
        ``‖t‖ ≤ tan ψ n + (tan φ − tan ψ) n̄ + c w`` with ``n̄`` the normal
        force of the previous LP, repeated to a fixed point, starting from the
        normal forces of the associative LP (so dead loads that need friction
        are carried from the first LP). It is a standard heuristic (a sequence
        of associative problems with a frozen friction bound), not a bound
        theorem; the result has ``approximate=True``, and its λ never exceeds
        the associative one (``info["associative_load_factor"]``, an upper
        bound for any ψ ≤ φ; ``info["capped_by_associative"]`` says when the
        iteration overshot it). Where one sliding plane carries the load its
        normal force is fixed by equilibrium and the answer is the associative
        one (Coulomb sliding on an incline: λ = cos β tan φ − sin β).
    facets : int
        Facets of the starting pyramid (≥ 4).
    cone_tol : float
        Largest accepted cone violation, relative to ``μ n + c w`` (or the
        force scale where that is zero).
    max_rounds, max_flow_iterations : int
        Caps on cutting-plane rounds and on non-associative iterations.
    solver : {"auto", "clarabel", "highs"}
        ``"clarabel"`` solves the exact second-order cone program with
        Clarabel (the ``limit`` extra) in one interior-point solve;
        ``"highs"`` solves linear programs with HiGHS (scipy) and refines the
        pyramid by cutting planes. ``"auto"``: Clarabel where it is installed,
        else HiGHS. Where Clarabel gives no definite answer (at a critical
        geometry) the HiGHS route takes over.

    Returns
    -------
    LimitResult

    Raises
    ------
    InputError
        Bad arguments, a ``dead`` model on another block system, or no loads.
    LimitInfeasibleError
        The dead loads alone cannot be carried (a :class:`~ffdem.SolverError`).
    SolverError
        HiGHS failed, or the cutting planes did not reach ``cone_tol``.
    """
    t0 = time.perf_counter()
    if not isinstance(model, Model):
        raise InputError(f"model must be a Model, got {type(model).__name__}")
    if dead is not None:
        if not isinstance(dead, Model):
            raise InputError(f"dead must be a Model, got {type(dead).__name__}")
        if dead.system is not model.system:
            raise InputError("dead must be a Model on the same BlockSystem as model")
    use = _pick_solver(solver)
    if not isinstance(flow, str) or flow not in FLOWS:
        raise InputError(f"unknown flow {flow!r}; use one of {FLOWS}")
    _check_int("facets", facets, 4, MAX_FACETS)
    _check_int("max_rounds", max_rounds, 1, 10**6)
    _check_int("max_flow_iterations", max_flow_iterations, 1, 10**6)
    real = isinstance(cone_tol, (int, float, np.integer, np.floating)) and not isinstance(
        cone_tol, (bool, np.bool_)
    )
    if not (real and 0 < cone_tol < 1e-2):
        raise InputError(f"cone_tol must lie in (0, 1e-2), got {cone_tol!r}")
    prog = _program(model, dead)
    A_eq, b_eq, lower, st, st_s = (
        prog["A_eq"],
        prog["b_eq"],
        prog["lower"],
        prog["st"],
        prog["st_s"],
    )
    upper = prog["upper"]
    build = time.perf_counter() - t0
    approx = flow == "non-associative" and bool(np.any(st.cone & (st.mu_dil < st.mu_full)))
    frozen = np.zeros(len(st_s.mu))  # contact vertices and grouted bolt springs
    directions = [
        (int(k), 2 * np.pi * j / int(facets))
        for k in np.flatnonzero(st_s.cone)  # the grouted bolt springs too
        for j in range(int(facets))
    ]

    def solve_once_bounded(
        frozen: FloatArray, directions: list[Any], upper: FloatArray | None
    ) -> dict[str, Any]:
        conic = (
            _conic(A_eq, b_eq, lower, st_s, frozen, cone_tol, upper) if use == "clarabel" else None
        )
        if conic is not None:
            return conic
        return _cutting_planes(
            A_eq, b_eq, lower, st_s, frozen, directions, max_rounds, cone_tol, upper
        )

    def solve_once(frozen: FloatArray, directions: list[Any]) -> dict[str, Any]:
        return solve_once_bounded(frozen, directions, upper)

    # A dead stage must stand alone, not only propped by the live loads. (Water held
    # without a dead stage is not one: the weight that λ scales holds its uplift down,
    # and safety_lp's _with_water asks for the lower end of λ itself.)
    if dead is not None and np.any(b_eq):
        full = np.full(A_eq.shape[1], np.inf) if upper is None else upper
        _dead_loads_stand(lambda up: solve_once_bounded(frozen, directions, up), full)
    n_lp = 0
    assoc: dict[str, Any] | None = None
    if approx:
        # The fixed point starts from the associative LP's normal forces, not from zero:
        # frozen at zero, joints with ψ = 0 have no friction at all, and dead loads that
        # need friction were reported as "the assembly collapses under its dead loads".
        # The associative λ also bounds the answer: dilation ψ < φ never strengthens.
        assoc = solve_once(frozen, directions)
        n_lp += assoc["rounds"]
        if assoc["unbounded"]:
            # No finite load level to freeze normal forces at: frozen at zero, joints
            # with ψ = 0 would have no friction (a 10-slab column that Newton carries
            # came out at λ = 5e-11). The associative answer, an upper bound, is all
            # there is; the result says the iteration did not run.
            out = _package(model, assoc, prog, True, n_lp, t0, build)
            out.info.update(flow_converged=False, associative_load_factor=np.inf,
                            capped_by_associative=False, flow_skipped=(
                                "the associative load factor is unbounded: the "
                                "frozen-bound iteration needs a finite load level"))  # fmt: skip
            log.warning("limit_analysis(flow='non-associative'): %s; returning the "
                        "associative answer", out.info["flow_skipped"])  # fmt: skip
            return out
        frozen = assoc["x"][0:-1:3].copy()
        directions = assoc["directions"] or directions
        st_s.mu = np.where(st.cone, st.mu_dil, 0.0)
    lam_prev = np.nan
    lams: list[float] = []  # λ of every frozen LP, for the stagnation test
    converged = not approx
    sol: dict[str, Any] = {}
    for _ in range(max_flow_iterations if approx else 1):
        sol = solve_once(frozen, directions)
        n_lp += sol["rounds"]
        if sol["unbounded"] or not approx:
            converged = True
            break
        # Plain fixed-point update (the frozen bound follows the last normal
        # forces); the cuts found so far are kept for the next LP.
        frozen = sol["x"][0:-1:3].copy()
        directions = sol["directions"] or directions
        if abs(sol["lam"] - lam_prev) <= 1e-10 * max(1.0, abs(sol["lam"])):
            converged = True
            break
        lam_prev = sol["lam"]
        lams.append(float(sol["lam"]))
        if _stagnated(lams):
            break
    capped = False
    if (
        assoc is not None
        and not assoc["unbounded"]
        and (sol.get("unbounded") or sol["lam"] > assoc["lam"])
    ):
        sol, capped = assoc, True  # the frozen iteration overshot its upper bound
    out = _package(model, sol, prog, approx, n_lp, t0, build)
    out.info["flow_converged"] = converged
    if approx and not converged and lams:
        # No fixed point: the λ the iteration wandered over at its end (the vertex
        # normal forces of an LP optimum need not be unique, and the frozen bounds
        # can alternate between optima), reported beside the last λ.
        out.info["flow_band"] = (min(lams[-STAGNATION:]), max(lams[-STAGNATION:]))
        log.warning(
            "limit_analysis(flow='non-associative'): no fixed point in %d LPs; λ wandered "
            "over [%.6g, %.6g] in the last %d (result.info['flow_band'])",
            len(lams), *out.info["flow_band"], min(len(lams), STAGNATION),
        )  # fmt: skip
    if assoc is not None:
        out.info["associative_load_factor"] = np.inf if assoc["unbounded"] else float(assoc["lam"])
        out.info["capped_by_associative"] = capped
    return out


#: Frozen-bound LPs compared by the stagnation test of the non-associative iteration.
STAGNATION = 20


def _dead_loads_stand(solve: Callable[[FloatArray], Any], upper: FloatArray) -> None:
    """Raise :class:`LimitInfeasibleError` where the dead loads alone cannot be carried.

    The program maximises λ ≥ 0 over the (convex) set of λ with equilibrium, an
    interval ``[λ_min, λ_max]``. Where the live loads prop the assembly up (a
    lateral load pressing a wedge against the plane it would slide off), λ = 0
    lies outside it: the assembly collapses under its dead loads before any
    live load acts, yet the maximum alone would report ``λ_max`` (measured: a
    92-block jointed slope whose back face lets wedges slide out under their
    weight gave a positive λ for a lateral push holding them in). ``solve`` runs
    the program with the upper bounds ``upper`` of the unknowns (λ the last),
    here with λ fixed at 0.
    """
    up = upper.copy()
    up[-1] = 0.0
    try:
        solve(up)
    except LimitInfeasibleError as exc:
        raise LimitInfeasibleError(
            "limit analysis: the dead loads alone cannot be carried (no contact forces "
            "balance them at λ = 0), so the assembly collapses under them before any live "
            "load acts; some live load would prop it up, which the maximum λ alone would "
            "not say"
        ) from exc


def _stagnated(lams: list[float]) -> bool:
    """True when the last :data:`STAGNATION` λ span no less than the ones before them.

    A plain fixed point that converges shrinks its oscillation; one that
    alternates between LP optima (measured on a 92-block jointed slope with
    ψ = 0: λ between 0.491 and 0.496 for 200 LPs, 24 s) does not, and going on
    only costs LPs.
    """
    if len(lams) < 2 * STAGNATION:
        return False
    recent, before = lams[-STAGNATION:], lams[-2 * STAGNATION : -STAGNATION]
    return bool(max(recent) - min(recent) >= 0.9 * (max(before) - min(before)))


def _program(model: Model, dead: Model | None) -> dict[str, Any]:
    """The scaled equilibrium rows, bounds and strengths of the static program."""
    s = model.system
    c = s.contacts
    cid = np.repeat(np.arange(c.n_contacts), np.diff(c.vertex_offsets)).astype(np.int64)
    w = vertex_areas(model)
    st = _strengths(model, cid, w)
    A, keep = _equilibrium(model, cid)
    bolts = bolt_columns(model)  # bolt forces: further unknowns (limit_bolts.py)
    if bolts is not None:
        A = sp.hstack([A, bolts.A[keep]]).tocsr()
    live, dead_loads = load_split(model, dead)
    f_live = live.ravel()[keep]
    f_dead = dead_loads.ravel()[keep]
    if not np.any(live):
        what = " other than its water (a dead load)" if model.water is not None else ""
        raise InputError(
            f"the model has no loads{what}: limit analysis scales the model's loads by λ"
        )
    # Unknowns in units of F0 and rows scaled to O(1) (moments by the length
    # scale too), so that the solvers' tolerances are relative.
    F0 = float(max(np.abs(live).max(), np.abs(f_dead).max(initial=0.0)))
    row_scale = np.where(keep % 6 < 3, 1.0 / F0, 1.0 / (F0 * s.length_scale))
    A_eq = sp.hstack([F0 * (sp.diags(row_scale) @ A), sp.csr_matrix((row_scale * f_live)[:, None])])
    lower = np.full(A_eq.shape[1], -np.inf)
    lower[0 : 3 * len(cid) : 3] = st.n_min / F0
    lower[-1] = 0.0
    upper = None
    st_s = _Strength(st.mu, st.mu_full, st.coh / F0, st.n_min / F0, st.cone, st.mu_dil)
    if bolts is not None:
        lower[3 * len(cid) : -1] = bolts.lower / F0
        upper = np.full(A_eq.shape[1], np.inf)
        upper[3 * len(cid) : -1] = bolts.upper / F0
        st_s = extended_strength(st_s, bolts, F0)
    return {
        "A_eq": A_eq.tocsr(),
        "b_eq": -row_scale * f_dead,
        "lower": lower,
        "st": st,
        "st_s": st_s,
        "upper": upper,
        "bolts": bolts,
        "cid": cid,
        "keep": keep,
        "F0": F0,
        "row_scale": row_scale,
        "f_live": f_live,
        "live": live,
        "w": w,
    }


def load_split(model: Model, dead: Model | None) -> tuple[FloatArray, FloatArray]:
    """Live loads (N, 6) scaled by λ and dead loads (N, 6) held fixed.

    The model's water (``model.water``, folded into ``model.loads`` by
    ``set_water``) is a dead load: the pore pressure is what it is while the
    live loads grow. The ``dead`` model's loads are dead, its water with them.
    """
    live = np.array(model.loads, dtype=np.float64)
    fixed = np.zeros_like(live) if dead is None else np.array(dead.loads, dtype=np.float64)
    if model.water is not None:
        w = model.water.loads
        live -= w
        # What set_water added and this takes away again leaves rounding where
        # the water was the only load; that is no live load.
        live[np.abs(live) <= 64 * np.finfo(float).eps * (np.abs(model.loads) + np.abs(w))] = 0.0
        fixed += w
    return live, fixed


def _package(
    model: Model,
    sol: dict[str, Any],
    prog: dict[str, Any],
    approx: bool,
    n_lp: int,
    t0: float,
    build: float,
) -> LimitResult:
    s = model.system
    c = s.contacts
    cid, keep, F0, row_scale = prog["cid"], prog["keep"], prog["F0"], prog["row_scale"]
    f_live, w = prog["f_live"], prog["w"]
    vf = sol["x"][: 3 * len(cid)].reshape(-1, 3) * F0
    frame = np.stack([c.normals[cid], c.tangents[cid], c.bitangents[cid]], axis=1)
    glob = np.einsum("vk,vkd->vd", vf, frame)
    cf = np.stack([np.bincount(cid, glob[:, d], c.n_contacts) for d in range(3)], axis=1).astype(
        np.float64
    )
    flat = np.zeros(6 * s.n_blocks)
    # d(objective)/d(b_eq): in scaled rows; undo the row scaling to get velocities.
    flat[keep] = sol["duals"] * row_scale
    mech = flat.reshape(-1, 6)
    speed = np.linalg.norm(mech[:, :3], axis=1).max(initial=0.0)
    norm = speed if speed > 0 else np.linalg.norm(mech[:, 3:], axis=1).max(initial=0.0)
    if norm > 0:
        mech /= norm
        if float(prog["live"].ravel() @ mech.ravel()) < 0:
            mech = -mech
    total = time.perf_counter() - t0
    return LimitResult(
        load_factor=float(sol["lam"]),
        mechanism=mech,
        vertex_forces=vf,
        contact_forces=cf,
        unbounded=bool(sol["unbounded"]),
        approximate=approx,
        iterations=n_lp,
        timings={"build": build, "lp": total - build, "total": total},
        info={
            "vertices": len(cid),
            "equilibrium_rows": len(keep),
            "cone_facets": sol["facets"],
            "cone_violation": sol["violation"],
            "cone": sol["cone"],
            "outer_load_factor": sol.get("outer_lam", sol["lam"]),
            "flow": "non-associative (approximate)" if approx else "associative",
            "live_power": float(f_live @ mech.ravel()[keep]) if norm > 0 else 0.0,
            "tributary_area_total": float(w.sum()),
            **(
                {}
                if prog["bolts"] is None
                else {"bolts": bolt_forces(prog["bolts"], sol["x"][3 * len(cid) : -1] * F0)}
            ),
        },
    )
