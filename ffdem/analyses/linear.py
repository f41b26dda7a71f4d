"""The linear static solve of an elastic model, for every block kind: ``K u = F``.

One driver for every layout (:mod:`ffdem.kinds`): assemble K in the
system's fixed block pattern (6 × 6 blocks for rigid blocks, the layout's
block size otherwise), condense the constrained DOFs (fixed, prescribed, the
pinned block of a floating model, the DOFs a block's kind lacks), pick the
solver (``method="auto"`` estimates the direct factor's cost for the layout's
block size, :mod:`ffdem.solvers.choice`), factor or build the AMG hierarchy,
solve with the residual checks of :mod:`.linear_checks`, and recover block
stresses and contact tractions from the same kinematics. The PETSc back end
(:mod:`.petsc_solve`) takes the same :class:`~ffdem.analyses.common.Setup`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..assembly import stiffness_pattern
from ..assembly.constraints import condensed_rhs, expand
from ..assembly.pattern import BlockReducedPattern
from ..geometry.faces import FloatArray, IntArray
from ..solvers.amg import AMGSolver
from ..solvers.amg_setup import DisposableModes
from ..solvers.registry import SolverSpec
from .common import Setup, elastic_springs, finish
from .dofs import EngineDofs, engine_dofs, with_kind_fields
from .linear_checks import checked_solve
from .result import Result
from .stages import StageStart

log = logging.getLogger("ffdem.analyses.static")  # the solve's logger, as before the split


def block_near_nullspace(setup: Setup, reduced: BlockReducedPattern) -> np.ndarray:
    """Rigid-body modes (b k, 6) of the active blocks, zero on their constrained DOFs."""
    return setup.model.layout().near_nullspace(setup.model.system, reduced.blocks, reduced.keep)


@dataclass(frozen=True)
class _LinearSystem:
    """The condensed elastic system of one solve (see :func:`_assemble`)."""

    K_ff: Any  # the matrix the solver gets: scalar CSR, or block-reduced BSR
    rhs: FloatArray  # F_f − K_fc u_c on the rows (0 on identity rows)
    rows: IntArray  # global DOF numbers of the rows of K_ff
    keep: np.ndarray | None  # (len(rows),) False on identity rows (block-reduced only)


def _assemble(setup: Setup, dofs: EngineDofs, block_rows: bool) -> _LinearSystem:
    """K in the system's fixed pattern, condensed (direct) or block-reduced (AMG).

    Only one matrix of the size of K outlives this: the full K serves the
    right-hand side ``F − K_fc u_c`` and is then dropped (block rows: its
    storage becomes K_ff's, :meth:`BlockReducedPattern.matrix` with
    ``overwrite``), so the solver's set-up starts with K held once. The
    spring matrices D (M × 3 × 3) are dropped too: the tractions form them
    again after the solve (at 10⁶ blocks they are 0.2 GiB of the set-up's
    peak, and cost a fraction of a second to form).
    """
    system = setup.model.system
    pattern = stiffness_pattern(system)
    D = elastic_springs(setup.model)
    if dofs.layout.rigid:
        K_bsr = pattern.assemble_elastic(system, D)
    else:
        K_bsr = dofs.layout.assemble(system, D)
    del D
    q = dofs.prescribed.ravel()
    free_mask = dofs.free_mask
    if block_rows:
        red = pattern.reduced_blocks(free_mask)
        rows, keep = red.dofs, red.keep.ravel()
        rhs = condensed_rhs(K_bsr, dofs.loads.ravel(), q, rows)
        rhs[~keep] = 0.0  # identity rows: their value is put back from q after the solve
        return _LinearSystem(red.matrix(K_bsr, overwrite=True), rhs, rows, keep)
    reduced = pattern.reduced(free_mask)
    K_full = pattern.to_csr(K_bsr)
    del K_bsr
    rhs = condensed_rhs(K_full, dofs.loads.ravel(), q, reduced.free)
    return _LinearSystem(reduced.matrix(K_full), rhs, reduced.free, None)


def solve_linear(
    setup: Setup, spec: SolverSpec, tol: float, t0: float, start: StageStart | None = None
) -> Result:
    """One linear solve of the condensed elastic system, direct or AMG, any layout.

    ``start``: an excavation stage's earlier state (:mod:`.stages`); the solve is
    then the increment from it, ``K Δq = F − F₀``, added to that state.
    """
    model = setup.model
    dofs = engine_dofs(setup)
    if start is not None:
        dofs = start.increment(setup, dofs)
    layout, nd = dofs.layout, dofs.nd
    timings: dict[str, float] = {}
    pattern = stiffness_pattern(model.system)
    blocks_red = pattern.reduced_blocks(dofs.free_mask)
    t = time.perf_counter()
    chosen = spec.choose(blocks_red)
    info: dict[str, Any] = {}
    if chosen.choice is not None:
        info["auto"] = chosen.describe()
        timings["choose"] = time.perf_counter() - t
    if not chosen.block_rows:
        pattern.reduced(dofs.free_mask)  # built here: "build" time
    timings["build"] = time.perf_counter() - t0

    t = time.perf_counter()
    ls = _assemble(setup, dofs, chosen.block_rows)
    timings["assemble"] = time.perf_counter() - t
    q = dofs.prescribed.ravel()
    rhs = ls.rhs

    solver = chosen.make(tol, model.system, cache=model.solver_cache)
    B: Any = block_near_nullspace(setup, blocks_red) if chosen.block_rows else None
    if isinstance(solver, AMGSolver) and chosen.instance is None:
        B = DisposableModes(B)  # ffdem's own AMG may drop them after the fine level
    # Factor, solve and residual check against the attainable floor (linear_checks.py).
    solved = checked_solve(solver, ls.K_ff, rhs, tol, B, chosen.block_rows)
    del B
    timings["factor"], timings["solve"] = solved.factor_time, solved.solve_time
    info.update(solver.info)
    if chosen.instance is None:
        # ffdem made this solver (the model's cache keeps it for its aggregates or
        # symbolic factor): its hierarchy goes before the post-processing, and K with it.
        solver.release()
    x, rel_res = solved.x, solved.residual
    info.update(residual_floor=solved.floor, pivot_shift=solved.shifted, refined=solved.refined)
    rows, keep = ls.rows, ls.keep
    del ls, rhs, solved
    if keep is not None:
        x = np.where(keep, x, q[rows])
    full = expand(x, rows, q).reshape(-1, nd)
    tau = layout.elastic_tractions(model.system, full, elastic_springs(model))
    history = None
    if start is not None:  # the earlier state plus the increment (stages.py)
        full, tau, history = start.add_to(model, layout, full, tau)
    elif model.initial_stress is not None:  # the state the solve started from
        tau = tau + model.initial_stress.tractions

    info.update(method=chosen.name, backend=solver.name, residual=rel_res)
    if not layout.rigid:
        info.update(n_dofs=nd * model.system.n_blocks, n_free=int(dofs.free_mask.sum()))
    iterations = int(solver.info.get("iterations", 1))
    log.info(
        "solved %d free DOFs with %s: assemble %.3fs, factor/setup %.3fs, solve %.3fs%s",
        int(dofs.free_mask.sum()),
        solver.name,
        timings["assemble"],
        timings["factor"],
        timings["solve"],
        f", {iterations} iterations" if chosen.block_rows else "",
    )
    step: dict[str, Any] = {"step": 1, "load_factor": 1.0, "iterations": iterations}
    step["residual"] = rel_res
    if chosen.block_rows:
        step["residuals"] = list(solver.info.get("residuals", []))
    rigid, _ = layout.split(full)
    res = finish(
        setup, rigid, tau, iterations=iterations, history=[step], timings=timings, info=info,
        t_start=t0, point_history=history,
    )  # fmt: skip
    return with_kind_fields(model, res, full)


__all__ = ["block_near_nullspace", "solve_linear"]
