"""Construction stages: carry an earlier state onto an excavated model (docs/stages.md).

``stage = model.excavate(blocks)`` is ``model`` without those blocks
(:meth:`ffdem.Model.excavate`, :func:`ffdem.geometry.subset.subset_system`).
``ffdem.solve(stage, initial=earlier)``, ``earlier`` a Result on ``model``'s
blocks, starts from that state:

- every remaining block keeps its DOFs and every remaining contact point its
  traction and history (:func:`stage_start`);
- the tractions that the removed blocks exerted on the remaining ones in that
  state become loads (forces, moments, load dyads and traction couples), so
  the start is in equilibrium: ``F₀ = (the earlier loads of the remaining
  blocks) + (those released forces)``;
- the solve ramps ``F(λ) = F₀ + λ (F − F₀)`` to the stage's own loads ``F``,
  which releases the excavated blocks' tractions over the load steps (a
  nonlinear solve follows the path), as a staged solve of one block system
  does (:mod:`.newton`).

An elastic stage is one linear solve of the increment, ``K Δq = F − F₀``
(:meth:`StageStart.increment`), added to the earlier state
(:meth:`StageStart.add_to`): the superposition of the earlier state and the
remaining model's response to the released tractions.

This module also holds the start of a Newton solve of a model with an
in-situ stress (:func:`with_insitu`): the in-situ tractions τ₀ become the
eigen-displacement ``g₀ = −τ₀ / k`` of the joints' history
(:func:`ffdem.laws.insitu.carrying_history`), so that the Mohr–Coulomb and
no-tension return mappings see the total traction.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..assembly.insitu import initial_forces
from ..errors import InputError
from ..geometry.faces import FloatArray
from ..geometry.subset import severed_loads
from ..kinds import DofLayout
from ..laws.constitutive import OPEN, History, face_rotations, to_local
from ..laws.insitu import carrying_history, check_held, insitu_history
from ..model import Model
from .common import Setup, elastic_springs, point_law
from .dofs import EngineDofs, initial_dofs
from .result import Result
from .step import _State


def starts_stage(model: Model, initial: Any) -> bool:
    """True when ``initial`` is a Result of the model ``model`` was excavated from.

    Raises
    ------
    InputError
        ``model`` is a stage and ``initial`` a Result of neither its blocks nor
        those it was excavated from.
    """
    parent = model.stage_parent
    if parent is None or not isinstance(initial, Result):
        return False
    digest = initial.system_digest
    if digest == model.system.digest:
        return False  # a state of the stage itself: an ordinary staged solve
    if digest == parent.system.digest and len(initial.displacement) == parent.system.n_blocks:
        return True
    raise InputError(
        f"initial belongs to another block system: the stage has {model.system.n_blocks} "
        f"blocks and was excavated from a model of {parent.system.n_blocks}; initial has "
        f"{len(initial.displacement)} blocks and another geometry. Start a stage from a "
        "Result of the model it was excavated from (or of the stage itself)"
    )


@dataclass(frozen=True, eq=False)
class StageStart:
    """An earlier state carried onto a stage (the stage's numbering and layout).

    Attributes
    ----------
    dofs : (n, nd) float
        Block DOFs of the earlier state, in the stage's layout.
    tau : (q, 3) float, Pa
        Global traction at every contact point of the stage (on ``pairs[:, 0]``).
    history : History or None
        The earlier point history at the stage's points (None: an elastic result).
    was_open : (q,) bool
        Points that were open in the earlier state.
    loads : (n, nd) float
        External loads at λ = 0 in the stage's layout (F₀): the earlier loads
        of the remaining blocks plus the released tractions.
    applied : (n, 6) float, N and N·m
        Their forces and moments.
    dyads, couples : (n, 3, 3) float, N·m
        Their load dyads and traction couples (D₀, C₀).
    """

    dofs: FloatArray
    tau: FloatArray
    history: History | None
    was_open: np.ndarray
    loads: FloatArray
    applied: FloatArray
    dyads: FloatArray
    couples: FloatArray

    def increment(self, setup: Setup, dofs: EngineDofs) -> EngineDofs:
        """The engine arrays of the increment from this state: ``F − F₀``, ``q − q₀``.

        ``dofs`` are the stage's own (``engine_dofs``); with an in-situ state
        their loads are ``F − F_insitu`` (the internal force of that state), and
        the increment subtracts ``F₀ − F_insitu`` so that it is ``F − F₀`` on
        every layout. Prescribed values move by ``q − q₀`` (zero on free DOFs).
        """
        F0 = self.loads
        st = setup.model.initial_stress
        if st is not None:
            F0 = F0 - initial_forces(
                setup.model.system, st.tractions, st.block_stress, setup.model.deformable
            )
        q = np.where(dofs.constrained, dofs.prescribed - self.dofs, 0.0)
        return replace(dofs, loads=dofs.loads - F0, prescribed=q)

    def add_to(
        self, model: Model, layout: DofLayout, dq: FloatArray, dtau: FloatArray
    ) -> tuple[FloatArray, FloatArray, History]:
        """The state after an elastic increment: DOFs, tractions and their history.

        ``dq`` (n, nd) and ``dtau`` (q, 3) are the increment's DOFs and spring
        tractions ``D δ(Δq)``. The history returned is the one whose springs
        carry the total traction (:func:`~ffdem.laws.insitu.carrying_history`),
        so that a later stage, elastic or not, reads this state's tractions
        from the Result as it reads a nonlinear solve's.
        """
        q = self.dofs + dq
        tau = self.tau + dtau
        system = model.system
        R = face_rotations(system)
        delta = to_local(system, layout.relative_displacement(system, q), R)
        failed = None if self.history is None else self.history.failed
        hist = carrying_history(point_law(model), to_local(system, tau, R), delta, failed)
        return q, tau, hist


def _earlier_tractions(parent: Model, initial: Result) -> tuple[FloatArray, FloatArray]:
    """Block DOFs (N, nd) in the parent's layout and point tractions (Q, 3) of ``initial``."""
    layout = parent.layout()
    system = parent.system
    try:
        q = initial_dofs(layout, initial)
    except ValueError as exc:
        raise InputError(f"initial belongs to a model of other block kinds ({exc})") from None
    hist = initial.point_history
    if hist is not None and len(hist.failed) == len(system.contacts.qp_weights):
        R = face_rotations(system)
        return q, layout.joint_response(system, point_law(parent), q, hist, R).tau
    tau = layout.elastic_tractions(system, q, elastic_springs(parent))
    if parent.initial_stress is not None:  # an elastic solve from an in-situ state
        tau = tau + parent.initial_stress.tractions
    return q, tau


def _columns(src: DofLayout, dst: DofLayout, values: FloatArray) -> FloatArray:
    """Block DOFs in ``src``'s columns as ``dst``'s (columns it lacks are 0)."""
    out = np.zeros((len(values), dst.n_dofs))
    for j, name in enumerate(dst.names):
        if name in src.names:
            out[:, j] = values[:, src.names.index(name)]
    return out


def stage_start(model: Model, initial: Result) -> StageStart:
    """The state of ``initial`` (a Result on ``model.stage_parent``'s blocks) on the stage."""
    parent, sub = model.stage_parent, model.stage_subset
    assert parent is not None and sub is not None
    if initial.applied_loads is None:
        raise InputError("initial must be a Result of a solve (it has no applied loads)")
    q_parent, tau_parent = _earlier_tractions(parent, initial)
    layout = model.layout()
    kb, pts = sub.blocks, sub.points
    dofs = _columns(parent.layout(), layout, q_parent[kb])
    hist = initial.point_history
    history = None
    if hist is not None and len(hist.failed) == len(parent.system.contacts.qp_weights):
        history = History(failed=hist.failed[pts].copy(), plastic=hist.plastic[pts].copy())
    state = initial.point_state
    was_open = np.zeros(len(pts), dtype=bool) if state is None else np.asarray(state)[pts] == OPEN
    cut = severed_loads(parent.system, sub, tau_parent)
    n = len(kb)

    def earlier(arr: Any) -> FloatArray:
        return np.zeros((n, 3, 3)) if arr is None else np.asarray(arr, dtype=float)[kb]

    applied = np.asarray(initial.applied_loads, dtype=float)[kb] + cut.loads
    dyads = earlier(initial.applied_dyads) + cut.dyads
    couples = earlier(initial.applied_couples) + cut.couples
    return StageStart(
        dofs=dofs,
        tau=tau_parent[pts],
        history=history,
        was_open=was_open,
        loads=layout.load_vector(applied, dyads),
        applied=applied,
        dyads=dyads,
        couples=couples,
    )


def begin_stage(problem: Any, initial: Result) -> _State:
    """Set a Newton problem's λ = 0 to ``initial`` carried onto the stage; its state.

    ``problem`` is a :class:`~.step._Problem` of the stage: its F₀, q₀, D₀, C₀
    become the start's; the history is the earlier one at the remaining points,
    or for an earlier elastic result the one whose springs carry its
    tractions. A start that the stage's laws cannot hold (a traction outside
    a joint's strength, say after ``set_law`` on the stage) is refused.
    """
    start = stage_start(problem.setup.model, initial)
    system, law = problem.system, problem.law
    q = start.dofs.ravel().copy()
    delta = to_local(system, problem.relative(q), problem.R)
    history = start.history
    if history is None:
        history = carrying_history(law, to_local(system, start.tau, problem.R), delta)
    check_held(
        system, law, delta, history, start.was_open, "the earlier state carried onto the stage"
    )
    problem.F0 = start.loads.ravel().copy()
    problem.q0 = q.copy()
    problem.D0 = start.dyads
    problem.C0 = start.couples
    return _State(0.0, q, history)


def with_insitu(problem: Any, state: _State, fresh: bool) -> _State:
    """A Newton problem on a model with an in-situ stress, started from that state.

    The in-situ tractions τ₀ live in the history (g₀ = −τ₀/k at a fresh
    start; in the earlier history otherwise), so the joints' internal force
    includes them: the loads the Newton residual balances are the external
    ones less the blocks' constant in-situ force ``V σ₀`` on their strain DOFs.
    A fresh start ramps from the loads the state was set against (λ = 0) to
    the model's (λ = 1). No in-situ stress: ``state`` as it is.
    """
    model = problem.setup.model
    st = model.initial_stress
    if st is None:
        return state
    system, layout = problem.system, problem.layout
    joints = layout.gather_point_forces(system, st.tractions)
    total = initial_forces(system, st.tractions, st.block_stress, model.deformable)
    problem.F = problem.F + joints.ravel()  # engine loads are F − F₀(in-situ): add the joints'
    if fresh:
        problem.F0 = layout.load_vector(st.loads, st.load_dyads).ravel()
        problem.D0 = np.array(st.load_dyads)
        state = _State(state.lam, state.dofs, insitu_history(system, problem.law, st.tractions,
                                                             problem.R))  # fmt: skip
    problem.F0 = problem.F0 - (total - joints).ravel()
    return state


__all__ = ["StageStart", "begin_stage", "stage_start", "starts_stage", "with_insitu"]
