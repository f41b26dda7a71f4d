"""One Newton load step: the problem on the free DOFs, its state and the iterations.

:class:`_Problem` is the residual and tangent of a model on its block-reduced
free DOFs, for every block kind (the model's :class:`~ffdem.kinds.DofLayout`);
:func:`_newton_step` iterates from a converged :class:`_State` to a load
factor, with the corrections of :mod:`.corrector` and the merit of
:mod:`.potential`, and raises :class:`_StepFailed` with where its iterates went
(the collapse certificate's directions). The incremental driver
(:mod:`.newton`) and the non-associative schemes (:mod:`.nonassociative`)
both run steps through here, so neither imports the other's internals.
"""

from __future__ import annotations

import logging
import weakref
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components

from ..assembly import stiffness_pattern
from ..assembly.constraints import identity_rows
from ..assembly.joints import JointResponse, elastic_face_D, tangent_stiffness, tangent_update
from ..laws.bolt_law import AXIAL_YIELD
from ..laws.constitutive import OPEN, SLIP, History, face_rotations, tangent_to_global
from ..laws.pool import ArrayPool
from ..solvers.base import LinearSolver
from ..solvers.krylov import mark_changed
from ..solvers.registry import Chosen, SolverSpec
from . import checkpoint, potential
from . import step_stops as stops
from .bolts import bolting_of
from .common import Setup, elastic_springs, point_law
from .corrector import _Corrector, _StepFailed
from .dofs import engine_dofs
from .options import NewtonOptions

log = logging.getLogger("ffdem.analyses.newton")  # one logger for the Newton solve


#: Largest number of free DOFs for which a failed step factors the regularised
#: tangent (twice) to look for a collapse mechanism; above it only the step's
#: own directions are tested (docs/nonlinear.md, "Known limits").
MAX_CANDIDATE_DOFS = 60_000
#: Internal forces kept by :meth:`_Problem.residual` (the latest responses').
FORCES_KEPT = 3


@dataclass
class _KeptTangent:
    """The values (nnzb, 6, 6) of the last tangent formed from K_e, and the reduced
    blocks it changed from K_e's (:meth:`_Problem._updated`).

    One object, shared by a problem and its shallow copies (the frozen-bound
    problems of :mod:`.nonassociative`): whichever forms the next tangent puts
    back the blocks the last one changed, whoever formed it. With the buffer
    shared but the changed blocks recorded per copy, a true-law tangent kept
    the frozen problem's changes (the ψ = 0 window wall of the hard set then
    stopped at λ = 0.603 instead of 0.636).
    """

    data: np.ndarray
    touched: np.ndarray


@dataclass
class _State:
    lam: float
    dofs: np.ndarray
    history: History
    #: Predicted DOFs (6N,) at the step's λ to start Newton from, or None: the
    #: start is ``dofs`` with the prescribed DOFs moved (see :func:`_secant`).
    guess: np.ndarray | None = None
    #: (problem, response): the joint response at ``dofs`` that gave ``history``
    #: (the converged step's), and the problem it belongs to; None where unknown.
    response: tuple[Any, JointResponse] | None = None


class _Problem:
    """Residual and tangent of one model on its block-reduced free DOFs.

    The Newton driver sees the vectors only through this object: the residual
    and corrections are arrays over ``rows`` (the reduced free rows), the
    states are arrays over every DOF of ``system``, and every reduction of
    them (norms, dot products, sums over the contact points, any/all) goes
    through :meth:`norm`, :meth:`dot`, :meth:`sum`, :meth:`max`,
    :meth:`any`, :meth:`all` and :meth:`count_points`. Here these are the
    plain NumPy reductions; a distributed problem
    (:mod:`ffdem.analyses.petsc.newton_distributed`) holds one rank's rows and
    reduces them over the ranks, so the same driver runs on both.
    """

    #: Why the limit-analysis bound on the collapse cannot be used with this
    #: problem (None: it can; :mod:`.collapse_bound`).
    bound_why: str | None = None
    # Defaults for a subclass that sets its own attributes (the distributed problem):
    # no pool (fresh arrays), no kept tangent buffer, no kept internal forces.
    _pool: ArrayPool | None = None
    _kept: _KeptTangent | None = None
    _forces: list[tuple[weakref.ref[Any], np.ndarray]] = []  # replaced, never appended to

    def __init__(self, setup: Setup) -> None:
        model = setup.model
        self.setup = setup
        self.system = model.system
        self.law = point_law(model)
        self.R = face_rotations(self.system)
        self.pattern = stiffness_pattern(self.system)
        #: The DOF arrays on the model's layout (:mod:`.dofs`): 6 DOFs a block for
        #: rigid blocks, more for other kinds; the driver never asks which.
        self.dofs = engine_dofs(setup)
        self.layout = self.dofs.layout
        #: Rock bolts (:mod:`.bolts`), or None; their pattern holds the anchor pairs.
        self.bolts = bolting_of(model, self.layout)
        if self.bolts is not None:
            self.pattern = self.bolts.pattern
        self.nd = self.dofs.nd
        self.free_mask = self.dofs.free_mask
        self.red = self.pattern.reduced_blocks(self.free_mask)
        self.rows = self.red.dofs
        self.keep = self.red.keep.ravel()
        self.F = self.dofs.loads.ravel()
        self.q = self.dofs.prescribed.ravel()
        # A staged solve starts from an earlier state whose loads stay applied:
        # F(λ) = F0 + λ (F − F0), and prescribed DOFs move from their values there.
        self.F0 = np.zeros_like(self.F)
        self.q0 = np.zeros_like(self.q)
        # ... and so do its load dyads and traction couples (the stress read-outs).
        self.D = model.load_dyads
        self.C = model.load_couples
        self.D0 = np.zeros_like(self.D)
        self.C0 = np.zeros_like(self.C)
        # ψ = φ everywhere: the step has a convex potential to search on.
        self.associative = potential.is_associative(self.law)
        # No-tension points: unlimited friction while closed, none once open.
        self.shear_restarts = self.law.tension_limited & ~self.law.shear_limited
        self._D: np.ndarray | None = None
        #: The reduced elastic K of the linear solvers (set by :func:`_linear_solvers`):
        #: tangents are formed from it (:meth:`_updated`); None: assembled in full.
        self.K_e: sp.bsr_matrix | None = None
        self._slot_map: np.ndarray | None = None
        # The values of the latest tangent (:meth:`_updated`) and the reduced blocks
        # in which they differ from K_e's.
        self._kept = None
        # (response, its F_int) of the latest responses (:meth:`_internal_force`).
        self._forces = []
        # The point-sized arrays of the joints' responses, reused once dropped.
        self._pool = ArrayPool()
        #: Non-associative joints (``non_associative="auto"``): the last step needed
        #: the frozen-bound sequence, so the next one starts with it.
        self.prefer_frozen = False

    # -- reductions (a distributed problem sums them over its ranks) --------------
    def norm(self, x: np.ndarray) -> float:
        """Euclidean norm of a vector over the rows (or DOFs) of this problem."""
        return float(np.linalg.norm(x))

    def dot(self, a: np.ndarray, b: np.ndarray) -> float:
        """Dot product of two vectors over the rows (or DOFs) of this problem."""
        return float(a @ b)

    def sum(self, value: float) -> float:
        """A sum over this problem's points or blocks, completed (here: itself)."""
        return value

    def max(self, x: np.ndarray) -> float:
        """Largest entry of ``x`` (−inf when empty)."""
        return float(np.max(x)) if x.size else -np.inf

    def any(self, x: np.ndarray) -> bool:
        return bool(np.any(x))

    def all(self, x: np.ndarray) -> bool:
        return bool(np.all(x))

    def count_points(self, mask: np.ndarray) -> int:
        """How many contact points (Q,) ``mask`` selects."""
        return int(np.sum(mask))

    @property
    def point_weights(self) -> np.ndarray:
        """(Q,) quadrature weights (m²) of the points whose energy this problem sums."""
        return self.system.contacts.qp_weights

    def point_lstsq(self, A: np.ndarray, b: np.ndarray, subset: np.ndarray) -> np.ndarray:
        """γ (m,) minimising ‖A γ − b‖ over the points: ``A`` (k, m) and ``b`` (k,) hold
        the values of the k points that the (Q,) mask ``subset`` selects (each point
        counted once over the whole model)."""
        return np.asarray(np.linalg.lstsq(A, b, rcond=None)[0])

    # -- checkpoints (a distributed problem gathers them on its rank 0) -----------
    def checkpoint_path(self, path: Any) -> Path:
        """The ``checkpoint=`` path, checked before any step (:func:`.checkpoint.check_path`)."""
        return checkpoint.check_path(path)

    def fingerprint(self) -> dict[str, str]:
        """What a checkpoint of this solve belongs to (:func:`.checkpoint.fingerprint`)."""
        return checkpoint.fingerprint(self.setup.model, self.dofs.loads, (self.F0, self.start_q0))

    @property
    def start_q0(self) -> np.ndarray:
        """The starting DOFs of a staged solve on its constrained DOFs (zero elsewhere).

        Only these are read from ``q0`` (prescribed DOFs move from them); the free
        ones are a solver's output, equal between partitions only to rounding, and
        the checkpoint holds the state itself. So a checkpoint fingerprints them alone.
        """
        return np.where(self.free_mask, 0.0, self.q0)

    def save_checkpoint(self, path: Path, cp: checkpoint.Checkpoint, fp: dict[str, str]) -> None:
        """Write the converged state ``cp`` (arrays over this problem's DOFs and points)."""
        checkpoint.save(path, cp, fp)

    def load_checkpoint(
        self, path: Any, fp: dict[str, str], n_springs: int
    ) -> checkpoint.Checkpoint:
        """The checkpoint at ``path``, validated against ``fp`` and this problem's sizes."""
        n_dofs = self.nd * self.system.n_blocks
        return checkpoint.load(path, fp, n_dofs, self.law.n_points, n_springs)

    def linear_solvers(
        self, spec: SolverSpec, krylov_tol: float
    ) -> tuple[Chosen, LinearSolver, spla.LinearOperator, LinearSolver | None]:
        """(choice, elastic solver, its preconditioner, the back end's tangent solver or None)."""
        chosen = spec.choose(self.red)
        elastic, M = _linear_solvers(self, chosen, krylov_tol)
        # A solver of its own for the nonsymmetric tangent, where the back end has
        # one (PETSc: GMRES + GAMG whose interpolation is reused); else SciPy's.
        tangent_solver = (
            chosen.make_tangent(krylov_tol, self.system, self.rows, elastic=elastic)
            if self.layout.rigid
            else None  # SciPy's GMRES on the elastic preconditioner, LU as the fall-back
        )
        return chosen, elastic, M, tangent_solver

    def loads(self, lam: float) -> np.ndarray:
        return self.F0 + lam * (self.F - self.F0)

    def respond(self, dofs: np.ndarray, history: History) -> JointResponse:
        q = dofs.reshape(-1, self.nd)
        resp = self.layout.joint_response(self.system, self.law, q, history, self.R, self._pool)
        return resp if self.bolts is None else self.bolts.respond(resp, q, history)

    def relative(self, dofs: np.ndarray) -> np.ndarray:
        """Relative displacement (Q, 3) at the contact points for DOFs (nd N,)."""
        return self.layout.relative_displacement(self.system, dofs.reshape(-1, self.nd))

    def block_energy(self, dofs: np.ndarray) -> float:
        """The blocks' own strain energy ½ qᵀ K_b q, J (0 for rigid blocks)."""
        if self.layout.rigid:
            return 0.0
        q = dofs.reshape(-1, self.nd)
        return 0.5 * float(np.sum(q * self.layout.block_force(self.system, q)))

    def residual(self, lam: float, resp: JointResponse) -> tuple[np.ndarray, float]:
        """Free residual (rows of the reduced system) and its force reference.

        The internal force of the last few responses is kept (a load step's plain
        start takes the converged response's again, at the new load factor).
        """
        f_int = self._internal_force(resp)
        f_ext = self.loads(lam)
        r = (f_ext - f_int)[self.rows]
        r[~self.keep] = 0.0
        ref = max(float(np.linalg.norm(f_ext)), float(np.linalg.norm(f_int)), 1e-300)
        return r, ref

    def _internal_force(self, resp: JointResponse) -> np.ndarray:
        """F_int (nd N,) of ``resp``, the joints' and bolts', from the kept ones where known."""
        for ref, f in self._forces:
            if ref() is resp:
                return f
        f_int = self.layout.internal_force(self.system, resp).ravel()
        if self.bolts is not None:
            f_int = f_int + self.bolts.internal_force(resp).ravel()
        f_int.flags.writeable = False  # shared by the calls that find it here
        self._forces = [*self._forces[-(FORCES_KEPT - 1) :], (weakref.ref(resp), f_int)]
        return f_int

    def tangent(
        self, resp: JointResponse, mu: float = 0.0, regularise: float = 0.0
    ) -> sp.bsr_matrix:
        """Consistent tangent, optionally with elastic stiffness put back.

        Parameters
        ----------
        resp : JointResponse
        mu : float
            Share of their elastic stiffness given to the open points, which
            have none in the consistent tangent (``0``: the consistent tangent;
            see :class:`~.corrector._Corrector`).
        regularise : float
            When positive, every point gets this share of its elastic stiffness
            added instead (for :meth:`mechanism_candidate`).

        Only the tangent changes; the residual stays the true one, so the
        converged state does not depend on these choices.
        """
        local = resp.local
        diag = (slice(None), [0, 1, 2], [0, 1, 2])
        if regularise > 0.0:
            C = local.tangent.copy()
            C[diag] += regularise * self._springs()
            local = replace(local, tangent=C)
        elif mu > 0.0 and np.any(local.state == OPEN):
            o = local.state == OPEN
            D = np.zeros((int(o.sum()), 3, 3))
            D[diag] = mu * self._springs()[o]
            C = local.tangent.copy()
            C[o] = D
            local = replace(local, tangent=C)
        if not self.layout.rigid:  # the layout's kernels, per-point tangents
            Ct = tangent_to_global(self.system, local.tangent, self.R)
            K = self.layout.assemble(self.system, Ct, per_point=True)
            return self.red.matrix(self._bolted(K, resp, regularise))
        if self._D is None:  # the elastic springs, kept across tangents
            self._D = elastic_face_D(self.system, self.law)
        if self.K_e is not None:  # K_e plus the change at the inelastic contacts
            idx, dK = tangent_update(self.system, self.law, local, self.R, self._D)
            return self._updated(idx, dK, self._bolt_change(resp, regularise))
        K = tangent_stiffness(self.system, self.law, local, self.R, D=self._D)
        return self.red.matrix(self._bolted(K, resp, regularise))

    def _springs(self) -> np.ndarray:
        """(Q, 3) elastic springs ``(k_n, k_s, k_s)`` of every point, Pa/m."""
        return np.stack([self.law.kn, self.law.ks, self.law.ks], axis=1)

    def with_bolts(self, K: sp.bsr_matrix) -> sp.bsr_matrix:
        """An elastic K (the system's or this problem's pattern) with the bolts' elastic
        springs added; K itself without bolts."""
        return K if self.bolts is None else self.bolts.add(K, self.bolts.K_elastic)

    def _bolted(self, K: sp.bsr_matrix, resp: JointResponse, regularise: float) -> sp.bsr_matrix:
        """K (the system's pattern) with the bolts' tangent added (:mod:`.bolts`)."""
        if self.bolts is None:
            return K
        blocks = self.bolts.tangent_blocks(resp) + regularise * self.bolts.K_elastic
        return self.bolts.add(K, blocks)

    def _bolt_change(
        self, resp: JointResponse, regularise: float
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """(slots, pair matrices) the bolts' tangent adds to K_e, or None without bolts."""
        if self.bolts is None:
            return None
        return self.bolts.slots, self.bolts.change(resp) + regularise * self.bolts.K_elastic

    def _updated(
        self, idx: np.ndarray, dK: np.ndarray, extra: tuple[np.ndarray, np.ndarray] | None = None
    ) -> sp.bsr_matrix:
        """The reduced elastic K with the contact matrices ``dK`` (k, 12, 12) added.

        ``extra``: further (slots (e, 4), matrices (e, 12, 12)) to add, the bolts'.

        Equals ``red.matrix`` of the assembled tangent to rounding: the sticking
        contacts' blocks are K_e's, and the rows and columns of constrained DOFs
        are made identity rows again, as ``red.matrix`` does. Assembling every
        contact again cost about a V-cycle per tangent on the seed cube at 35³.

        The values live in one buffer kept across tangents: the blocks the last
        tangent changed are put back to K_e's and this one's are added, instead of
        copying K_e whole (86 MB at 35³, to fresh pages at every tangent). So the
        matrix returned is valid until the next call; every caller uses it (solves,
        factors, copies it) before asking for another tangent. The blocks changed
        are recorded on it (:func:`~ffdem.solvers.krylov.mark_changed`), so the AMG
        tangent compares only those with K_e.
        """
        assert self.K_e is not None
        base = self.K_e.data
        if self._kept is None:
            self._kept = _KeptTangent(base.copy(), np.zeros(0, dtype=np.int64))
        kept = self._kept
        data = kept.data
        data[kept.touched] = base[kept.touched]  # the last tangent's blocks back to K_e's
        kept.touched = np.zeros(0, dtype=np.int64)
        slots = self.pattern.slots[idx]
        if extra is not None:
            slots, dK = np.concatenate([slots, extra[0]]), np.concatenate([dK, extra[1]])
        if len(slots):
            red = self.red
            if self._slot_map is None:  # full-pattern block → reduced block (−1: dropped)
                self._slot_map = np.full(self.pattern.nnzb, -1, dtype=np.int64)
                self._slot_map[red.take] = np.arange(len(red.take))
            touched = []
            for x in range(2):
                for y in range(2):
                    at = self._slot_map[slots[:, 2 * x + y]]
                    ok = at >= 0
                    np.add.at(data, at[ok], dK[ok, 6 * x : 6 * x + 6, 6 * y : 6 * y + 6])
                    touched.append(at[ok])
            kept.touched = np.unique(np.concatenate(touched))
            if not red.keep.all():  # constrained DOFs: identity rows, as red.matrix makes
                # (idempotent on the blocks left as K_e's, which has them already)
                data = identity_rows(data, red.indptr, red.indices, red.diag, red.keep,
                                     overwrite=True)  # fmt: skip
        return mark_changed(self.red.with_data(data), self.K_e, kept.touched)

    def detached(self, resp: JointResponse) -> np.ndarray:
        """Blocks of groups held by no closed point, no bolt below its axial capacity and no
        support (fully open)."""
        c = self.system.contacts
        n = self.system.n_blocks
        closed = np.bincount(c.qp_face, resp.local.state != OPEN, c.n_contacts) > 0
        pairs = c.pairs[closed]
        bolts = getattr(resp, "bolts", None)
        if self.bolts is not None and bolts is not None:  # a bolt below capacity holds too
            held = (bolts.state & AXIAL_YIELD) == 0
            sp_ = self.bolts.springs
            pairs = np.concatenate([pairs, np.stack([sp_.a, sp_.b], axis=1)[held]])
        g = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        n_comp, labels = connected_components(g, directed=False)
        held = np.zeros(n_comp, dtype=bool)
        held[labels[self.setup.plan.constrained.any(axis=1)]] = True
        if not held.any():  # a floating model: its largest group is the reference
            held[np.bincount(labels).argmax()] = True
        return np.flatnonzero(~held[labels])

    def moving_blocks(self, d: np.ndarray, share: float = 0.1) -> np.ndarray:
        """Blocks whose motion along the direction d (free rows) is at least ``share`` of the
        largest: ``|u| + |ω| V^⅓`` of the rigid DOFs (a certified mechanism's blocks)."""
        full = np.zeros(self.nd * self.system.n_blocks)
        full[self.rows] = d
        q = full.reshape(-1, self.nd)
        size = np.cbrt(self.system.volumes)
        motion = np.linalg.norm(q[:, :3], axis=1) + np.linalg.norm(q[:, 3:6], axis=1) * size
        top = float(motion.max(initial=0.0))
        return np.flatnonzero(motion >= share * top) if top > 0 else np.zeros(0, dtype=np.int64)

    def mechanism_candidate(self, resp: JointResponse, r: np.ndarray) -> np.ndarray | None:
        """A direction dominated by the null space of the consistent tangent.

        Every point gets 10⁻⁸ of its elastic stiffness added, so the correction
        ``(K_t + ε K_e)⁻¹ r`` is large along any motion the closed and sliding
        points do not resist (a hinge rotation, a dilating slip): the collapse
        mechanism, when the step failed because the load exceeds collapse.
        """
        try:
            lu = spla.splu(self.tangent(resp, regularise=1e-8).tocsc(), permc_spec="MMD_AT_PLUS_A")
            with np.errstate(all="ignore"):
                d = lu.solve(r)
        except RuntimeError:
            return None
        return d if np.all(np.isfinite(d)) else None


def _linear_solvers(
    problem: _Problem, chosen: Chosen, krylov_tol: float
) -> tuple[LinearSolver, spla.LinearOperator]:
    """The elastic solver (factored once) and the preconditioner built from it.

    While every point sticks the tangent *is* the elastic stiffness, and the
    elastic solver gives the Newton correction directly.
    """
    model = problem.setup.model
    D = elastic_springs(model)
    if problem.layout.rigid:
        K = problem.with_bolts(problem.pattern.assemble_elastic(problem.system, D))
        K_e = problem.red.matrix(K)
        problem.K_e = K_e  # the tangents start from it (an AMG solver keeps it anyway)
    else:
        K_e = problem.red.matrix(problem.with_bolts(problem.layout.assemble(problem.system, D)))
    solver = chosen.make(krylov_tol, problem.system, problem.rows)
    if chosen.block_rows:
        B = problem.layout.near_nullspace(problem.system, problem.red.blocks, problem.red.keep)
        solver.factorize(K_e, near_nullspace=B)
    else:
        solver.factorize(K_e.tocsr())
    return solver, solver.preconditioner(K_e.shape[0])


def _start(
    problem: _Problem, state: _State, lam: float, tol: float
) -> tuple[potential.Trial, potential.Trial]:
    """(plain start, start): the committed DOFs with the prescribed ones at ``lam``,
    and the secant prediction ``state.guess`` instead where its merit is lower.

    A prediction whose force ratio is already within ``tol`` ends the step at
    once (no iterate could improve on it), and the plain start is not evaluated.
    Where the plain start is the converged state itself (no prescribed DOF
    moves) and its response is known (``state.response``), the merit it is
    compared with comes from that response, without a law evaluation; a
    refused prediction then starts from a fresh evaluation, as before.
    """
    u = state.dofs.copy()
    pres = ~problem.free_mask
    u[pres] = problem.q0[pres] + lam * (problem.q[pres] - problem.q0[pres])
    use_pot = problem.associative
    pred = None
    if state.guess is not None:
        g = state.guess.copy()
        g[pres] = u[pres]
        pred = potential.evaluate(problem, g, state.history, lam, 1.0, use_pot)
        if problem.norm(pred.r) <= tol * pred.ref:
            log.debug("  secant predictor taken (force ratio within tol)")
            return pred, pred
    known = None if pred is None else _known_start(problem, state, u, lam)
    plain = potential.evaluate(problem, u, state.history, lam, 1.0, use_pot) if known is None else (
        known)  # fmt: skip
    if pred is None:
        return plain, plain
    better = np.isfinite(pred.merit) and pred.merit < plain.merit
    log.debug("  secant predictor %s (merit %.3e vs %.3e)", "taken" if better else "refused",
              pred.merit, plain.merit)  # fmt: skip
    if not better and known is not None:
        plain = potential.evaluate(problem, u, state.history, lam, 1.0, use_pot)
    return plain, (pred if better else plain)


def _known_start(
    problem: _Problem, state: _State, u: np.ndarray, lam: float
) -> potential.Trial | None:
    """The plain start ``u`` at ``lam`` from the converged response, or None.

    Where ``u`` is the converged state's DOFs (no prescribed DOF moved), the
    law at ``u`` from the committed history gives back the converged
    tractions (each returned traction lies on its yield surface, so the
    trial from the new plastic displacement returns to it), and only the load
    changed: the residual and merit follow from ``state.response`` without
    evaluating the law (a point exactly at its threshold may be told
    otherwise by a new evaluation; the start is only compared by its merit).
    """
    if state.response is None:
        return None
    owner, resp = state.response
    if owner is not problem or resp.local.history is not state.history:
        return None
    # Decided over all ranks: a rank that evaluated the law while another did not
    # would wait forever in the halo exchange of a distributed problem.
    if not problem.all(np.array([np.array_equal(u, state.dofs)])):
        return None
    with np.errstate(all="ignore"):
        r, ref = problem.residual(lam, resp)
        if problem.associative:
            merit, scale = potential.potential(problem, u, resp, state.history, lam)
        else:
            merit = scale = 0.5 * problem.dot(r, r)
    return potential.Trial(1.0, u, resp, r, ref, merit, scale)


def _newton_step(
    problem: _Problem,
    state: _State,
    lam: float,
    tol: float,
    energy_tol: float,
    opts: NewtonOptions,
    M: spla.LinearOperator,
    elastic: LinearSolver,
    tangent_solver: LinearSolver | None = None,
) -> tuple[np.ndarray, JointResponse, dict[str, Any]]:
    """Newton iterations from ``state`` to load factor ``lam`` (see the module docstring)."""
    use_pot = problem.associative
    start, cur = _start(problem, state, lam, tol)
    residuals = [problem.norm(cur.r) / cur.ref]
    # The divergence test below measures from the plain start (a predicted start's
    # residual may be orders of magnitude lower than what the step has to remove).
    r_plain = problem.norm(start.r) / start.ref
    energies: list[float] = []
    e0 = None
    corr = _Corrector(problem, state.history, lam, opts, M, elastic, tangent_solver)
    if cur is not start:
        corr.reopen(cur)  # the predicted start is an accepted iterate too

    def record(it: int) -> dict[str, Any]:
        st = cur.resp.local.state
        return {
            "iterations": it,
            "residuals": residuals,
            "energies": energies,
            "tangent": corr.mode,
            "krylov_iterations": corr.krylov_iterations,
            "n_slip": problem.count_points(st == SLIP),
            "n_open": problem.count_points(st == OPEN),
            "stabilised": corr.rescued,
        }

    def failure(why: str, du: np.ndarray | None = None) -> _StepFailed:
        # Where the step went, for the collapse certificate: the last correction
        # and the step's whole motion (iterates running away along a mechanism
        # are dominated by it), and the regularised-tangent directions at the
        # last iterate and at the step's start (see mechanism_candidate).
        # Non-associative joints have no potential to certify with, and on large
        # models two sparse LUs per failed step cost more than the solve: skip them.
        tests = problem.associative and problem.sum(len(problem.rows)) <= MAX_CANDIDATE_DOFS
        return _StepFailed(
            why,
            blocks=problem.detached(cur.resp),
            directions=(
                du,
                cur.dofs[problem.rows] - start.dofs[problem.rows],
                problem.mechanism_candidate(cur.resp, cur.r) if tests else None,
                problem.mechanism_candidate(start.resp, start.r) if tests else None,
            ),
        )

    if residuals[0] <= tol:  # the increment changes nothing the free DOFs feel
        return cur.dofs, cur.resp, record(0)
    du: np.ndarray | None = None
    for it in range(1, opts.maxiter + 1):
        corr.tolerance(residuals, tol)
        du, nxt, why = corr.next(cur)
        if nxt is None:
            raise failure(why, du)
        assert du is not None  # a trial always comes with its correction
        with np.errstate(all="ignore"):  # a near-singular tangent's correction may be huge
            if e0 is None:
                # Floor: the energy of this correction against a residual at tol.
                e0 = max(abs(problem.dot(du, cur.r)), tol * cur.ref * problem.norm(du))
            # Out-of-balance work left along the correction just taken.
            energies.append(abs(problem.dot(nxt.eta * du, nxt.r)) / max(e0, 1e-300))
        cur = nxt
        corr.reopen(cur)
        with np.errstate(over="ignore", invalid="ignore"):  # a runaway iterate: inf, not a warning
            residuals.append(problem.norm(cur.r) / cur.ref)
        if not np.isfinite(residuals[-1]):
            raise _StepFailed("non-finite residual")
        log.debug("  iteration %d: force ratio %.3e, energy ratio %.3e, η = %.3g",
                  it, residuals[-1], energies[-1], cur.eta)  # fmt: skip
        if residuals[-1] <= tol and energies[-1] <= energy_tol:
            return cur.dofs, cur.resp, record(it)
        hopeless = stops.hopeless(residuals, r_plain, use_pot) or (
            stops.unbounded_so_far(problem, state.history, lam, start.dofs, cur.dofs, it,
                                   residuals[-1]) if use_pot else None)  # fmt: skip
        if hopeless is not None:
            raise failure(hopeless, du)
    raise failure(
        f"no convergence in {opts.maxiter} iterations (force ratio {residuals[-1]:.2e})",
        du,
    )


__all__ = [
    "MAX_CANDIDATE_DOFS",
    "_Problem",
    "_linear_solvers",
    "_State",
    "_StepFailed",
    "_newton_step",
    "_known_start",
    "_start",
]
