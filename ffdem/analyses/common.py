"""Steps shared by every solve method: argument checks, supports, and the result.

Direct, AMG, explicit, Newton and PETSc solves all start from the same
:class:`Setup` (the constraint plan, the balanced loads and the prescribed
DOF values) and end in :func:`finish`, which recovers block stresses, contact
tractions and reactions from the point tractions, so every method reports the
same fields computed the same way.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..assembly import face_frame_D
from ..assembly.stress import read_out
from ..errors import InputError
from ..geometry import BlockSystem
from ..geometry.faces import FloatArray, IntArray
from ..laws.constitutive import History, PointLaw, point_laws
from ..model import Model
from .result import Result
from .supports import SupportPlan, plan_supports, project_out_rigid, remove_mean_rigid_motion


def elastic_springs(model: Model) -> FloatArray:
    """(M, 3, 3) global-frame spring matrices ``D`` (Pa/m) of the elastic (initial) laws.

    ``D = k_n n nᵀ + k_s (I − n nᵀ)`` per contact (docs/theory.md §1), from
    :meth:`~ffdem.model.Model.spring_stiffness`; every driver builds K from it.
    """
    kn, ks = model.spring_stiffness()
    return face_frame_D(model.system.contacts.normals, kn, ks)


def point_law(model: Model) -> PointLaw:
    """The model's joint laws expanded to every contact quadrature point."""
    return point_laws(model.laws, model.law_index, model.system)


def check_common_args(steps: Any, tol: Any) -> None:
    """Validate ``steps`` and ``tol`` of :func:`ffdem.solve`."""
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise InputError(f"steps must be a positive integer, got {steps!r}")
    if isinstance(tol, bool) or not isinstance(tol, (int, float, np.floating)):
        raise InputError(f"tol must be a positive number, got {tol!r}")
    if not (np.isfinite(tol) and tol > 0):
        raise InputError(f"tol must be positive, got {tol!r}")


@dataclass(frozen=True)
class Setup:
    """What every solve method needs before it starts.

    Attributes
    ----------
    model : Model
    plan : SupportPlan
        Constrained DOFs, and how a floating model is pinned.
    loads : (N, 6) float, N and N·m
        External loads at λ = 1; projected onto the balanced subspace for a
        floating model.
    prescribed : (N, 6) float
        Prescribed DOF values at λ = 1 (0 on free and fixed DOFs).
    free_mask : (6N,) bool
        DOFs that the solve determines.
    """

    model: Model
    plan: SupportPlan
    loads: FloatArray
    prescribed: FloatArray
    free_mask: np.ndarray

    @property
    def free(self) -> IntArray:
        """Global numbers of the free DOFs, ascending."""
        return np.flatnonzero(self.free_mask)


def prepare(model: Model, equilibrium_tol: float = 1e-6) -> Setup:
    """Check loads and supports of ``model`` and return its :class:`Setup`.

    Raises
    ------
    InputError
        Non-finite loads, or unbalanced loads on a floating model.
    MechanismError
        Unsupported blocks or a rigid mechanism.
    """
    if not np.all(np.isfinite(model.loads)):
        bad = int(np.flatnonzero(~np.isfinite(model.loads).all(axis=1))[0])
        raise InputError(f"the load on block {bad} is not finite: {model.loads[bad]}")
    plan = plan_supports(model, equilibrium_tol)
    system = model.system
    loads = project_out_rigid(system, model.loads) if plan.floating else model.loads.copy()
    prescribed = np.where(model.prescribed, model.prescribed_values, 0.0)
    return Setup(
        model=model,
        plan=plan,
        loads=loads,
        prescribed=prescribed,
        free_mask=~plan.constrained.ravel(),
    )


def finish(
    setup: Setup,
    dofs: FloatArray,
    tau: FloatArray,
    *,
    load_factor: float = 1.0,
    point_state: IntArray | None = None,
    point_history: History | None = None,
    converged: bool = True,
    iterations: int = 1,
    history: list[dict[str, Any]] | None = None,
    timings: dict[str, float] | None = None,
    info: dict[str, Any] | None = None,
    t_start: float | None = None,
    applied_loads: FloatArray | None = None,
    steps: tuple[Result, ...] = (),
    applied_dyads: FloatArray | None = None,
    applied_couples: FloatArray | None = None,
) -> Result:
    """Build the :class:`Result` of a solve from its DOFs and point tractions.

    Parameters
    ----------
    setup : Setup
    dofs : (N, 6) float
        Block DOFs at the end of the solve.
    tau : (Q, 3) float, Pa
        Traction at every contact quadrature point (acting on ``pairs[:, 0]``),
        global frame, consistent with ``dofs``.
    load_factor : float
        λ the state belongs to; loads are scaled by it.
    point_state : (Q,) int, optional
        0 stick, 1 slip, 2 open at every contact quadrature point (nonlinear
        joints); a contact's state is the worst of its points' (default: all 0).
    point_history : History, optional
        Per-point history of this state (nonlinear joints).
    t_start : float, optional
        ``time.perf_counter()`` at the start of the solve, for ``timings["total"]``.
    applied_loads : (N, 6) float, optional
        Loads acting in this state (default ``load_factor`` × the model's).
    steps : tuple of Result, optional
        Results of the converged load steps (``keep_steps=True``).
    applied_dyads, applied_couples : (N, 3, 3) float, N·m, optional
        Load dyads and traction couples acting in this state (default
        ``load_factor`` × the model's); a staged solve passes
        ``D₀ + λ (D − D₀)``, so the stress read-outs match its loads.
    """
    model = setup.model
    system = model.system
    timings = dict(timings or {})
    info = dict(info or {})
    t = time.perf_counter()
    if setup.plan.floating:
        dofs = remove_mean_rigid_motion(system, dofs)
    dyads = load_factor * model.load_dyads if applied_dyads is None else applied_dyads
    couples = load_factor * model.load_couples if applied_couples is None else applied_couples
    # Block and face-traction stresses, mean tractions and block forces in one pass.
    out = read_out(system, tau, dyads, couples)
    stress, recovered, sn, ss = out.stress, out.recovered, out.normal, out.shear
    applied = load_factor * setup.loads if applied_loads is None else applied_loads
    reactions = out.forces - applied
    reactions[~setup.plan.constrained] = 0.0
    timings["post"] = timings.get("post", 0.0) + time.perf_counter() - t
    if t_start is not None:
        timings["total"] = time.perf_counter() - t_start
    info.setdefault("n_dofs", system.n_dofs)
    info.setdefault("n_free", int(setup.free_mask.sum()))
    info.setdefault("floating", setup.plan.floating)
    info["reactions"] = reactions
    contact_state = contact_states(system, point_state)
    return Result(
        displacement=dofs[:, :3].copy(),
        rotation=dofs[:, 3:].copy(),
        stress=stress,
        contact_normal_stress=sn,
        contact_shear_stress=ss,
        contact_state=contact_state,
        load_factor=float(load_factor),
        converged=converged,
        iterations=iterations,
        history=list(history or []),
        timings=timings,
        info=info,
        reactions=reactions,
        applied_loads=applied,
        point_state=None if point_state is None else np.asarray(point_state, dtype=np.int64),
        point_history=point_history,
        steps=tuple(steps),
        recovered_stress=recovered,
        applied_dyads=dyads,
        applied_couples=couples,
        system_digest=system.digest,
    )


def contact_states(system: BlockSystem, point_state: IntArray | None) -> IntArray:
    """(M,) state of every contact: the worst of its points' (OPEN > SLIP > STICK).

    ``point_state`` (Q,) None gives all 0 (stick), as for a linear solve.
    """
    c = system.contacts
    if point_state is None or c.n_contacts == 0:
        return np.zeros(c.n_contacts, dtype=np.int64)
    return np.maximum.reduceat(np.asarray(point_state, dtype=np.int64), c.qp_offsets[:-1])
