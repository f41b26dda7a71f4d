"""Dynamic relaxation on a distributed model: each rank steps its owned blocks.

``ffdem.solve(model, method="explicit")`` on a model built on a
:class:`~ffdem.parallel.distributed.DistributedBlockSystem` runs the one
explicit loop (:func:`ffdem.analyses.explicit.drive`) on a
:class:`DistributedRelaxation`, the serial run's state with the few things
that span the ranks done by communication (docs/petsc.md, "The explicit
solver on a distributed model"):

- **State.** A rank's DOFs and velocities cover its local blocks (owned plus
  the halo layer). The integrator updates every row, but the unbalanced force
  of a halo row is set to zero, so a halo block's velocity stays zero and its
  displacement is whatever its owner sent.
- **Halo exchange.** Before every evaluation of the internal force (each time
  step, and each check) the halo blocks' DOFs are fetched from their owners by
  one PETSc ghost scatter (the scatter of :mod:`.distributed`). Only the
  displacements travel: a block's update needs its own velocity and the
  displacements of its neighbours, never a neighbour's velocity.
- **Joints.** The internal force of an owned block is complete on its rank
  (one halo layer holds all its contacts). A contact that straddles two ranks
  is evaluated on both, from the same DOFs and the same point history (both
  ranks commit the same return mapping every step), so its two copies agree
  without communication, as in Newton (:mod:`.newton_distributed`).
- **Global quantities.** The stable time step (the Gershgorin bound of ω_max
  over the owned rows, then the largest over the ranks), the unbalanced-force
  ratios (the largest owned block's ratio; the quotient of sums over the
  owned blocks), finiteness and the step count are reduced over the ranks, so
  every rank takes the same ``dt`` and stops on the same step. Density-scaled
  masses are per DOF from the owned rows of K, which are complete, so they
  need no reduction.

Arithmetic against the serial solve: the owned rows of K and of the point
forces hold the same terms as the serial ones, summed in the piece's contact
order; every step is otherwise the same per-row arithmetic. Only the mean
ratio's sums are split differently. The two runs therefore take the same
number of steps and agree to rounding (tests/parallel/test_explicit_distributed.py).

Not distributed yet (refused with an :class:`~ffdem.errors.InputError` on
every rank): deformable blocks, rock bolts, an in-situ stress and floating
models (no supports).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from ...errors import InputError
from ...geometry.faces import FloatArray
from ...geometry.inertia import mass_properties
from ...model import Model
from ...parallel.distributed import DistributedBlockSystem
from ...solvers.explicit import BlockMass, Diverged, gershgorin_omega_max
from ..common import Setup, check_common_args
from ..explicit import (
    NONLINEAR_RAMP,
    Options,
    _Relaxation,
    block_ratio,
    drive,
    ratio_terms,
    solve_explicit,
)
from ..result import Result
from ..supports import SupportPlan
from .distributed import _Comm, _supports


class DistributedRelaxation(_Relaxation):
    """One rank's dynamic-relaxation run of a distributed model (see the module docstring).

    Parameters
    ----------
    setup : Setup
        Of the rank's piece: constraints and prescribed values of every local
        block taken from their owners, loads on the owned blocks only.
    opts : Options
        The same on every rank.
    tol : float
    steps : int
    t0 : float
        ``time.perf_counter()`` at the call.
    c : _Comm
        The communicator and ghost scatter of the piece (6 DOFs a block).
    elastic : bool
        True when the joints of every rank's piece are elastic.
    """

    def __init__(
        self, setup: Setup, opts: Options, tol: float, steps: int, t0: float, c: _Comm,
        elastic: bool,
    ) -> None:  # fmt: skip
        system = setup.model.system
        assert isinstance(system, DistributedBlockSystem)
        self.c, self.piece = c, system
        self.own = system.owned_blocks
        self.elastic = elastic
        super().__init__(setup, opts, tol, steps, t0)
        if system.rank != 0 and self.bar is not None:
            self.bar.close()
            self.bar = None

    # -- the reductions and the halo (hooks of _Relaxation) -----------------------------
    def _joints_elastic(self) -> bool:
        """Whether the joints of every rank are elastic: where another rank's are not,
        this rank's elastic joints go through the constitutive function too, as in the
        serial run of the whole model (the same arithmetic)."""
        return self.elastic

    def _inertia(self) -> FloatArray:
        """Inertia tensors (n, 3, 3) of the owned blocks, and of the halo from their owners.

        A halo block of a :func:`~ffdem.parallel.distribute_system` piece lacks the
        faces it shares with blocks beyond the halo; its owner's tensor is exact.
        The six entries of a symmetric tensor travel in one ghost scatter.
        """
        own = self.own
        inertia = mass_properties(self.piece, np.asarray(self.piece.owned)).inertia
        upper = ([0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2])
        six = self.c.ghost(inertia[own][:, upper[0], upper[1]])
        out = np.empty_like(inertia)
        out[:, upper[0], upper[1]] = six
        out[:, upper[1], upper[0]] = six
        return out

    def _omega_max(self, K: Any, mass: BlockMass) -> float:
        """The largest Gershgorin bound of the owned rows of every rank (rad/s)."""
        from mpi4py import MPI

        own = np.asarray(self.piece.owned)
        return float(self.c.mpi.allreduce(gershgorin_omega_max(K, mass, own), op=MPI.MAX))

    def _exchange(self, rows: FloatArray) -> None:
        """The halo blocks' DOFs of ``rows`` (in place) from their owners: one ghost scatter."""
        rows[:] = self.c.ghost(rows[self.own])

    def _finite(self, *arrays: FloatArray) -> bool:
        """True when every array is finite on every rank (a collective decision)."""
        from mpi4py import MPI

        return bool(self.c.mpi.allreduce(super()._finite(*arrays), op=MPI.LAND))

    def _advance(self, n: int) -> None:
        """``n`` time steps; a rank whose state went non-finite stops every rank."""
        from mpi4py import MPI

        try:
            super()._advance(n)
            bad = False
        except Diverged:
            bad = True
        if self.c.mpi.allreduce(bad, op=MPI.LOR):
            raise Diverged

    def unbalanced(self, q: FloatArray, step: int) -> FloatArray:
        """Unbalanced force of the owned rows; zero on the halo (their owners step them)."""
        F = super().unbalanced(q, step)
        F[~self.piece.owned] = 0.0
        return F

    def _ratios(
        self, F: FloatArray, tau: FloatArray, lam: float, scale: FloatArray
    ) -> tuple[float, float]:
        """The local and mean ratios of the whole model, by reductions over the owned blocks."""
        from mpi4py import MPI

        own = self.piece.owned
        uF, SF, uM, SM = (t[own] for t in ratio_terms(self.setup, F, tau, lam, scale))
        local = max(block_ratio(uF, SF).max(initial=0.0), block_ratio(uM, SM).max(initial=0.0))
        sums = self.c.sum(np.array([uF.sum(), SF.sum(), uM.sum(), SM.sum()]))
        nan = bool(np.isnan(local) or np.isnan(sums).any())
        if self.c.mpi.allreduce(nan, op=MPI.LOR):
            return float("nan"), float("nan")
        local = float(self.c.mpi.allreduce(float(local), op=MPI.MAX))
        mean = max(
            float(block_ratio(sums[:1], sums[1:2])[0]), float(block_ratio(sums[2:3], sums[3:])[0])
        )
        return local, mean

    def result(self, converged: bool, dofs: FloatArray, lam_now: float) -> Result:
        """The :class:`Result` over the local blocks; halo stresses and reactions are NaN.

        Collective: every rank calls it for the same state.
        """
        dofs = dofs.copy()
        self._exchange(dofs)
        res = super().result(converged, dofs, lam_now)
        system, c = self.piece, self.c
        halo = ~system.owned
        for field in (res.stress, res.recovered_stress, res.reactions):
            if field is not None:
                field[halo] = np.nan
        res.info.update(
            total_mass=float(c.sum(float(self.mass.translational[self.own, 0].sum()))),
            n_dofs=6 * system.n_global,
            n_free=int(c.sum(int(self.setup.plan.constrained[self.own].size
                                 - self.setup.plan.constrained[self.own].sum()))),
            ranks=system.size, rank=system.rank, distributed=True,
            partitioner=system.partitioner, local_blocks=system.n_blocks,
            halo_blocks=int(halo.sum()),
        )  # fmt: skip
        return res


def solve_explicit_distributed(
    model: Model, steps: int = 1, tol: float = 1e-8, **options: Any
) -> Result:
    """Dynamic relaxation of a distributed model (collective); a Result over the local blocks.

    Called by ``ffdem.solve(model, method="explicit", ...)`` when ``model`` is
    built on a :class:`~ffdem.parallel.distributed.DistributedBlockSystem`; the
    arguments and options are those of
    :func:`~ffdem.analyses.explicit.solve_explicit`, given alike on every rank.
    ``density`` (an array) is per local block; ``callback`` runs on every rank
    with this rank's local ``dofs``; the progress bar shows on rank 0 only.

    A piece cut for one rank is the whole model: without petsc4py it is
    relaxed by the serial driver (the same arithmetic).

    Returns
    -------
    Result
        Over ``model.system``'s local blocks and contacts, as the serial one;
        the stress and reactions of halo blocks are NaN (their contacts are not
        all local). ``info`` adds ``ranks``, ``rank``, ``distributed``,
        ``partitioner``, ``local_blocks``, ``halo_blocks``; ``total_mass``,
        ``n_dofs`` and ``n_free`` are the whole model's.

    Raises
    ------
    InputError
        On every rank alike: bad options, a non-finite load, deformable
        blocks, rock bolts, an in-situ stress or a floating model (not
        distributed yet), a piece run on other ranks than it was cut for, or
        a piece cut for several ranks without petsc4py.
    MechanismError
        The whole model's supports leave a rigid-body mode free.
    ConvergenceError, SolverError
        As the serial solve, raised on every rank on the same step; ``.result``
        is this rank's.
    """
    from ...solvers.petsc import petsc_available

    system = model.system
    assert isinstance(system, DistributedBlockSystem)
    check_common_args(steps, tol)
    if not petsc_available():
        if system.size == 1:
            return solve_explicit(model, steps=steps, tol=tol, **options)
        raise InputError(
            f"this model is cut for {system.size} ranks: method='explicit' on it exchanges the "
            "halo by PETSc and needs petsc4py and mpi4py (docs/petsc.md, Install)"
        )
    t0 = time.perf_counter()
    c = _Comm(system, 6)  # refuses a piece run on other ranks than it was cut for
    try:
        elastic = _check(model, c)
        opts = _options(model, options, c)
        if "ramp_steps" not in options:  # the default follows the whole model's joints
            opts = dataclasses.replace(opts, ramp_steps=0 if elastic else NONLINEAR_RAMP)
        setup = _setup(model, system, c)
        return drive(DistributedRelaxation(setup, opts, tol, steps, t0, c, elastic), steps)
    finally:
        c.destroy()


def _check(model: Model, c: _Comm) -> bool:
    """Refuse, alike on every rank, what is not distributed; True when all joints are elastic."""
    from mpi4py import MPI

    flags = [
        (bool(model.has_deformable), "deformable blocks"),
        (bool(getattr(model, "bolts", None)), "rock bolts"),
        (bool(model.has_initial_stress), "an in-situ stress (set_initial_stress)"),
    ]
    for flag, what in flags:
        if c.mpi.allreduce(flag, op=MPI.LOR):
            raise InputError(
                f"method='explicit' on a distributed model does not support {what} yet: "
                "build the model whole (ffdem.box_grid) for it"
            )
    return bool(c.mpi.allreduce(bool(model.is_elastic), op=MPI.LAND))


def _options(model: Model, options: dict[str, Any], c: _Comm) -> Options:
    """The checked options; an option one rank refuses (a density of its blocks) stops all."""
    try:
        opts, why = Options.from_keywords(model, options), ""
    except InputError as exc:
        opts, why = None, str(exc)
    refused = [w for w in c.mpi.allgather(why) if w]
    if refused:
        raise InputError(why or refused[0])
    assert opts is not None
    return opts


def _setup(model: Model, system: DistributedBlockSystem, c: _Comm) -> Setup:
    """The :class:`Setup` of the piece: the owners' constraints, the owned blocks' loads.

    What the user gave a halo block is ignored; its owner applies it.
    """
    from mpi4py import MPI

    own = system.owned_blocks
    loads_own = np.asarray(model.loads[own], dtype=float)
    bad_rows = np.flatnonzero(~np.isfinite(loads_own).all(axis=1))
    mine = int(system.serial_ids[own][bad_rows[0]]) if len(bad_rows) else -1
    bad = int(c.mpi.allreduce(mine, op=MPI.MAX))
    if bad >= 0:
        raise InputError(f"the load on block {bad} (serial index) is not finite")
    if _supports(system, own, model.constrained, c):  # MechanismError on every rank
        raise InputError(
            "method='explicit' on a distributed model with no supports (floating) is not "
            "supported yet: fix or prescribe some DOFs"
        )
    cons = c.ghost(model.constrained[own].astype(float)) > 0.5  # the owners' flags
    pres = c.ghost(np.where(model.prescribed[own], model.prescribed_values[own], 0.0))
    loads = np.zeros((system.n_blocks, 6))
    loads[own] = loads_own  # a halo block's loads are its owner's to apply
    return Setup(model, SupportPlan(cons, False, -1), loads, pres, ~cons.ravel())
